"""The explorer expert selected by name wherever the privileged one is: record(), `rirl demos --expert`,
an algorithm's own recording (`demo_expert`) and DAgger's labels (`dagger={"expert": ...}`)."""

from __future__ import annotations

import pytest
from adversarial_fixtures import TINY_POLICY, TINY_RECURRENT_D
from stable_baselines3.common.env_util import make_vec_env

from sb3_rirl import demos
from sb3_rirl.experiments import demos_cli
from sb3_rirl.rirl import RIRL

ENV = "RFIDStoreSmall-v0"


def test_record_with_a_named_expert_uses_it_and_says_so():
    d = demos.record(ENV, expert="explorer", n_episodes=1, seed=0)
    assert d.metadata["expert"].startswith("registered:sb3_rirl.experts.explorer")
    assert d.infos["success"].all()  # the explorer scans the whole small store on this seed
    with pytest.raises(
        ValueError, match=r"no expert 'nope' registered .* experts of this id: \['scripted', 'explorer'\]"
    ):
        demos.record(ENV, expert="nope", n_episodes=1)


def test_demos_cli_expert_flag(tmp_path, capsys):
    out = tmp_path / "e.npz"
    assert demos_cli.main(["--env", ENV, "--episodes", "1", "--expert", "explorer", "--out", str(out)]) == 0
    assert "explorer" in demos.Demonstrations.load(out).metadata["expert"]
    with pytest.raises(SystemExit):
        demos_cli.main(["--env", ENV, "--episodes", "1", "--expert", "nope"])
    assert "no expert 'nope' registered for 'RFIDStoreSmall-v0'" in capsys.readouterr().err


def _rirl(**kwargs):
    env = make_vec_env(ENV, n_envs=1, seed=0)
    return RIRL("MlpLstmPolicy", env, n_steps=16, batch_size=16, n_epochs=1, policy_kwargs=TINY_POLICY,
                discriminator_kwargs=TINY_RECURRENT_D, seed=0, **kwargs)  # fmt: skip


def test_an_algorithm_records_its_demonstrations_with_the_named_expert():
    model = _rirl(demonstrations=None, n_demo_episodes=1, demo_expert="explorer")
    model.learn(16)
    assert "explorer" in model.expert_demonstrations.metadata["expert"]
    with pytest.raises(ValueError, match="no registered 'nope' expert"):
        _rirl(demonstrations=None, n_demo_episodes=1, demo_expert="nope").learn(16)


def test_dagger_labels_come_from_the_named_expert():
    demo = demos.record(ENV, n_episodes=1, seed=0)
    model = _rirl(demonstrations=demo, bc_coef=1.0, bc_window_length=4, bc_batch_size=4,
                  dagger={"expert": "explorer", "n_rollouts": 1})  # fmt: skip
    model.learn(32)
    assert type(model._dagger_expert).__name__ == "ExplorerExpert" and len(model._dagger_memory) == 1
    with pytest.raises(ValueError, match="dagger needs the env's registered nope expert"):
        _rirl(demonstrations=demo, bc_coef=1.0, dagger={"expert": "nope"})
    with pytest.raises(ValueError, match=r"dagger\['expert'\] must be the name"):
        _rirl(demonstrations=demo, bc_coef=1.0, dagger={"expert": 3})


def test_render_the_explorer(tmp_path, capsys):
    from sb3_rirl.experiments import cli

    out = tmp_path / "explorer.gif"
    assert cli.main(["render", "explorer", "--env", ENV, "--out", str(out), "--max-steps", "5"]) == 0
    assert out.stat().st_size > 0 and "5 steps" in capsys.readouterr().out

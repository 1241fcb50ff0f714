"""Bad command-line values are refused before anything trains or is written, with a message naming them."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_rirl.experiments import cli
from sb3_rirl.experiments.zoo import check_budget

COMPARE = ["compare", "--env", "CartPole-v1", "--algos", "ppo", "-q"]


@pytest.mark.parametrize(
    ("flag", "value", "message"),
    [
        ("--timesteps", "0", "must be >= 1, got 0"),
        ("--timesteps", "-5", "must be >= 1, got -5"),
        ("--eval-episodes", "0", "must be >= 1, got 0"),
        ("--n-eval-envs", "0", "must be >= 1, got 0"),
        ("--seeds", "0", "must be >= 1, got 0"),
        ("--jobs", "0", "must be >= 1, got 0"),
        ("--curve-episodes", "0", "must be >= 1, got 0"),
        ("--eval-freq", "-1", "must be >= 0, got -1"),
        ("--timesteps", "1e5", "expected an integer, got '1e5'"),
    ],
)
def test_compare_refuses_non_positive_counts(tmp_path, capsys, flag, value, message):
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exc:
        cli.main([*COMPARE, flag, value, "--out", str(out)])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert flag in err and message in err
    assert not out.exists()


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--algos", "ppo", "ppo"], "algorithm(s) ppo given more than once"),
        (["--seed-list", "0", "1", "0"], "seed(s) 0 given more than once"),
    ],
)
def test_compare_refuses_repeated_algorithms_and_seeds(tmp_path, capsys, extra, message):
    out = tmp_path / "out"
    assert cli.main([*COMPARE, *extra, "--out", str(out)]) == 2
    assert message in capsys.readouterr().err
    assert not (out / "runs").exists()


def test_compare_refuses_frame_stack(tmp_path, capsys):
    """Its test episodes run on unstacked envs: a frame-stacked policy could not be tested."""
    out = tmp_path / "out"
    assert cli.main([*COMPARE, "-params", "frame_stack:4", "--out", str(out)]) == 2
    assert "frame_stack is not supported by rirl compare" in capsys.readouterr().err
    assert not (out / "runs").exists()


@pytest.mark.parametrize(("flag", "value"), [("--episodes", "0"), ("--n-envs", "0")])
def test_evaluate_refuses_non_positive_counts(capsys, flag, value):
    with pytest.raises(SystemExit):
        cli.main(["evaluate", "expert", "--env", "RFIDStoreSmall-v0", flag, value])
    assert f"{flag}: must be >= 1" in capsys.readouterr().err.replace("argument ", "")


@pytest.mark.parametrize("argv", [["-n", "0"], ["--n-timesteps", "-1"], ["--algo", "ppo", "-n=-3"]])
def test_train_refuses_a_non_positive_budget(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        check_budget(argv)
    assert exc.value.code == 2
    assert "omit it to train the YAML's n_timesteps" in capsys.readouterr().err


def test_train_budget_check_leaves_other_flags_alone():
    check_budget(["--algo", "rirl", "-n", "100", "--n-jobs", "0", "--n-trials", "0"])
    check_budget(["--algo", "rirl"])


@pytest.mark.parametrize(("param", "message"), [("gamma:1e3", "gamma must be in [0, 1], got 1000.0"),
                                              ("gae_lambda:-0.5", "gae_lambda must be in [0, 1], got -0.5")])  # fmt: skip
def test_train_refuses_a_discount_outside_0_1_before_training(tmp_path, capsys, param, message):
    logs = tmp_path / "logs"
    code = cli.main(["train", "--algo", "ppo", "--env", "CartPole-v1", "-f", str(logs), "-n", "64",
                     "-params", param, "n_envs:1"])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not logs.exists() or not any(p.is_dir() for p in logs.rglob("*"))


def test_errors_are_printed_on_one_line():
    tensor_error = ValueError(
        "Expected parameter logits to satisfy the constraint:\n  tensor([[nan, nan],\n [nan, nan]])"
    )
    assert cli.one_line(tensor_error) == "Expected parameter logits to satisfy the constraint: [...]"
    assert cli.one_line(ValueError("gamma must be in [0, 1]")) == "gamma must be in [0, 1]"
    assert cli.one_line(KeyError()) == "KeyError"


def test_demos_knows_the_novel_twin_experts_and_refuses_to_overwrite(tmp_path, monkeypatch, capsys):
    from sb3_rirl.experiments import demos_cli
    from sb3_rirl.experts import twin

    class Pusher:  # stands in for the twin's trained model
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return np.ones(len(obs), dtype=np.int64), state

    monkeypatch.setattr(twin, "_load_twin", lambda twin_id, seed: Pusher())
    out = tmp_path / "d.npz"
    args = ["--env", "CartPoleNoVel-v1", "--episodes", "1", "--out", str(out)]
    assert demos_cli.main(args) == 0 and out.is_file()
    with pytest.raises(SystemExit):
        demos_cli.main(args)
    assert "exists; pass --force to overwrite it" in capsys.readouterr().err
    assert demos_cli.main([*args, "--force", "--env-kwargs", "max_episode_steps:5"]) == 0
    assert demos_cli.main([*args, "--force", "--env-kwargs", '{"max_episode_steps": 5}']) == 0


@pytest.mark.parametrize(
    ("values", "expected"),
    [
        (["max_steps:300", "n_racks:4"], {"max_steps": 300, "n_racks": 4}),
        (['{"max_steps": 300}'], {"max_steps": 300}),
    ],
)
def test_env_kwargs_take_pairs_or_json_everywhere(values, expected):
    for command in (["evaluate", "expert", "--env", "X"], ["render", "expert", "--env", "X"]):
        args = cli.build_parser().parse_args([*command, "--env-kwargs", *values])
        assert args.env_kwargs == expected


def test_max_steps_above_the_registered_limit_holds_in_evaluate_render_and_demos():
    """Training honours max_steps=1000 on Small (registered limit 450): testing and recording must too."""
    from sb3_rirl import demos
    from sb3_rirl.experiments import evaluation

    env = evaluation.make_env_fn("RFIDStoreSmall-v0", {"max_steps": 1000})()
    assert env.spec.max_episode_steps == 1000
    still = lambda obs: np.zeros(2, dtype=np.float32)  # noqa: E731  never finishes: runs to the limit
    recorded = demos.record("RFIDStoreSmall-v0", expert=still, n_episodes=1, env_kwargs={"max_steps": 1000})
    assert recorded.episode_lengths.tolist() == [1000]


def test_racetrack_render_draws_every_frame(tmp_path):
    """Under SDL's "dummy" driver highway-env's viewer disables itself: one black frame. Every step must show."""
    import os
    import subprocess
    import sys

    from PIL import Image, ImageSequence

    out = tmp_path / "race.gif"
    cmd = [sys.executable, "-m", "sb3_rirl.experiments.cli", "render", "expert", "--env", "RacetrackNoVel-v0", "--max-steps", "8",
           "--out", str(out)]  # fmt: skip
    proc = subprocess.run(
        cmd, env={**os.environ, "SDL_VIDEODRIVER": "dummy"}, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    frames = [np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(Image.open(out))]
    assert len(frames) == 9  # the reset frame and one per step
    assert len({f.tobytes() for f in frames}) == len(frames) and min(f.mean() for f in frames) > 10


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n_steps": 0}, "n_steps must be an integer >= 1, got 0"),
        ({"batch_size": 1}, "batch_size must be an integer >= 2, got 1"),
        ({"discriminator_kwargs": {"n_updates": 2.5}}, r"'n_updates'\] must be an integer >= 0, got 2.5$"),
    ],
)
def test_constructor_errors_name_the_real_cause(kwargs, message):
    from adversarial_fixtures import cartpole_env

    from sb3_rirl.rirl import RIRL

    with pytest.raises(ValueError, match=message):
        RIRL("MlpLstmPolicy", cartpole_env(), **{"n_steps": 16, "batch_size": 16, **kwargs})


def test_loading_errors_name_the_real_cause(tmp_path):
    from adversarial_fixtures import TINY_POLICY, TINY_RECURRENT_D, cartpole_demos, cartpole_env

    from sb3_rirl.experiments import evaluation
    from sb3_rirl.rirl import RIRL

    demos = cartpole_demos()
    model = RIRL("MlpLstmPolicy", cartpole_env(), demonstrations=demos, n_steps=16, batch_size=16,
                 policy_kwargs=TINY_POLICY, discriminator_kwargs=TINY_RECURRENT_D)  # fmt: skip
    model.save(tmp_path / "m.zip")
    with pytest.raises(ValueError, match=r"saved by an adversarial algorithm .* but --algo ppo was given"):
        evaluation.load_model(tmp_path / "m.zip", "CartPoleNoVel-v1", "ppo")
    demos.save(tmp_path / "d.npz")
    with pytest.raises(
        ValueError, match="not a model saved by Stable-Baselines3 .it looks like a demonstrations file"
    ):
        evaluation.load_model(tmp_path / "d.npz", "CartPoleNoVel-v1", "rirl")
    (tmp_path / "junk.zip").write_text("not a zip")
    with pytest.raises(ValueError, match="not a zip archive"):
        evaluation.load_model(tmp_path / "junk.zip", "CartPoleNoVel-v1", "rirl")


def test_a_short_read_range_is_named_as_the_cause():
    import gymnasium as gym

    with pytest.raises(ValueError, match=r"no tag within read_range \(0.05 m\).*increase read_range"):
        gym.make("RFIDStoreSmall-v0", read_range=0.05).reset(seed=0)


def test_out_under_a_file_is_refused_before_the_episode_runs(tmp_path, capsys):
    (tmp_path / "file").write_text("x")
    out = str(tmp_path / "file" / "episode.gif")
    assert cli.main(["render", "expert", "--env", "RFIDStoreSmall-v0", "--out", out]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err
    assert cli.main(["evaluate", "expert", "--env", "RFIDStoreSmall-v0", "--out", out]) == 2


def test_a_failed_train_leaves_no_empty_log_folders(tmp_path):
    from sb3_rirl.experiments.zoo import run_zoo

    logs = tmp_path / "logs"
    with pytest.raises(BaseException):  # noqa: B017  (rl-zoo3 raises whatever the bad value causes)
        run_zoo("train", ["--algo", "ppo", "--env", "CartPole-v1", "-f", str(logs), "-n", "64",
                          "-params", "n_steps:'oops'"])  # fmt: skip
    assert not logs.exists() or not any(p.is_dir() for p in logs.rglob("*"))


def test_monitor_header_names_the_store_env(tmp_path):
    import json

    from stable_baselines3.common.vec_env import VecMonitor

    from sb3_rirl.envs import make_store_vec_env

    env = VecMonitor(make_store_vec_env("RFIDStoreSmall-v0", n_envs=2, seed=0), str(tmp_path / "m"))
    env.close()
    header = json.loads((tmp_path / "m.monitor.csv").read_text().splitlines()[0][1:])
    assert header["env_id"] == "RFIDStoreSmall-v0"


def test_demonstrations_from_another_env_id_warn(recwarn):
    from sb3_rirl import demos
    from sb3_rirl.envs import make_store_vec_env

    small = demos.record("RFIDStoreSmall-v0", n_episodes=1, seed=0)
    small.check_compatible(make_store_vec_env("RFIDStoreSmall-v0", n_envs=1))
    assert not [w for w in recwarn if "are used on" in str(w.message)]
    with pytest.warns(UserWarning, match="recorded on 'RFIDStoreSmall-v0' are used on 'RFIDStoreMedium-v0'"):
        small.check_compatible(make_store_vec_env("RFIDStoreMedium-v0", n_envs=1))

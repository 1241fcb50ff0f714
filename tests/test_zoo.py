"""Hyperparameter files and the rl-zoo3 wrappers (sb3_rirl.experiments.zoo, sb3_rirl.train, sb3_rirl.enjoy)."""

from __future__ import annotations

import argparse
import contextlib
import io
from pathlib import Path

import gymnasium as gym
import numpy as np
import optuna
import pytest

from sb3_rirl import enjoy, train
from sb3_rirl.envs import ENV_IDS, get_config
from sb3_rirl.envs.world import ObservationLayout
from sb3_rirl.experiments import zoo

ALGOS = ("ppo", "ppo_lstm", "rirl", "rirl_tuned", "iadrl", "iadrl_tuned", "gail")
STORE_IDS = tuple(ENV_IDS)
MEDIUM_IDS = ("RFIDStoreMedium-v0", "RFIDStoreMediumCoverage-v0")
NOVEL_IDS = ("CartPoleNoVel-v1", "PendulumNoVel-v1")
# settings that must agree across algorithms for the comparison to be fair
BASIC_KEYS = (
    "n_envs",
    "n_timesteps",
    "n_steps",
    "batch_size",
    "n_epochs",
    "learning_rate",
    "gamma",
    "gae_lambda",
    "ent_coef",
    "normalize",
)


@pytest.fixture(scope="module", autouse=True)
def registered():
    zoo.register()


def _entries():
    for algo in ALGOS:
        for env_id in zoo.read_hyperparams_file(zoo.hyperparams_path(algo)):
            yield algo, env_id


def _build(algo: str, env_id: str, params: dict | None = None):
    """Construct the model exactly as rl-zoo3's train would (our ExperimentManager), without training."""
    manager = zoo.experiment_manager_class()(
        argparse.Namespace(),
        algo,
        env_id,
        "unused",
        n_timesteps=1,
        eval_freq=-1,
        seed=0,
        verbose=0,
        config=str(zoo.hyperparams_path(algo)),
        hyperparams={"n_envs": 1, **(params or {})},
    )
    with contextlib.redirect_stdout(io.StringIO()):
        hyperparams, _ = manager.read_hyperparameters()
        hyperparams, *_ = manager._preprocess_hyperparams(hyperparams)
        env = manager.create_envs(1, no_log=True)
        return zoo.get_algo(algo)(env=env, seed=0, verbose=0, device="cpu", **hyperparams)


def test_every_file_has_the_required_entries():
    for algo in ALGOS:
        entries = zoo.read_hyperparams_file(zoo.hyperparams_path(algo))
        missing = [e for e in (*STORE_IDS, *NOVEL_IDS) if e not in entries]
        assert not missing, f"{algo}.yml lacks {missing}"


@pytest.mark.parametrize(("algo", "env_id"), list(_entries()))
def test_every_entry_constructs_its_model(algo, env_id):
    model = _build(algo, env_id)
    assert isinstance(model, zoo.get_algo(algo))
    assert model.env.num_envs == 1
    if env_id in STORE_IDS:  # the batched store env, monitored
        from stable_baselines3.common.vec_env import VecMonitor

        from sb3_rirl.common.checks import VecCheckFinite
        from sb3_rirl.envs import StoreVecEnv

        assert isinstance(model.env, VecCheckFinite)  # the non-finite check, then the monitor
        assert isinstance(model.env.venv, VecMonitor) and isinstance(model.env.venv.venv, StoreVecEnv)
    if env_id in MEDIUM_IDS:  # rl-zoo3's linear schedule: 3e-4 at the start, 0 at the budget
        assert model.lr_schedule(1.0) == pytest.approx(3e-4) and model.lr_schedule(0.0) == 0.0
    elif env_id in STORE_IDS:  # the other presets keep the constant rate
        assert model.lr_schedule(1.0) == model.lr_schedule(0.0) == pytest.approx(3e-4)
    entry = zoo.load_hyperparams(algo, env_id)
    if "mu" in entry:
        assert model.mu == pytest.approx(entry["mu"])
    if isinstance(entry.get("demonstrations"), dict):  # translated: recorded from the expert at learn()
        assert model.demonstrations is None
        assert model.n_demo_episodes == entry["demonstrations"]["episodes"]


@pytest.mark.parametrize("env_id", STORE_IDS + NOVEL_IDS)
def test_fair_comparison_basic_settings_agree(env_id):
    entries = {algo: zoo.load_hyperparams(algo, env_id) for algo in ALGOS}
    for key in BASIC_KEYS:
        values = {algo: entries[algo].get(key) for algo in ALGOS}
        assert len({repr(v) for v in values.values()}) == 1, f"{env_id}: {key} differs: {values}"
    # the recurrent pair and the memoryless trio share their network sizes too
    if env_id in STORE_IDS:
        assert (
            entries["rirl"]["policy_kwargs"]
            == entries["rirl_tuned"]["policy_kwargs"]
            == entries["ppo_lstm"]["policy_kwargs"]
        )
        assert (
            entries["iadrl"]["policy_kwargs"]
            == entries["iadrl_tuned"]["policy_kwargs"]
            == entries["gail"]["policy_kwargs"]
            == entries["ppo"]["policy_kwargs"]
        )


@pytest.mark.parametrize("algo", ALGOS)
def test_the_coverage_id_is_medium_with_the_sensor_and_a_d_blind_to_it(algo):
    """RFIDStoreMediumCoverage-v0's entries are Medium's; the adversarial ones keep D off the sensor block."""
    medium, coverage = (zoo.load_hyperparams(algo, env_id) for env_id in MEDIUM_IDS)
    config = get_config("RFIDStoreMediumCoverage-v0")
    assert config == get_config(
        "RFIDStoreMedium-v0", coverage_sectors=8, coverage_far=True, name="medium_coverage"
    )
    assert {k: v for k, v in coverage.items() if k != "discriminator_kwargs"} == {
        k: v for k, v in medium.items() if k != "discriminator_kwargs"
    }
    if "discriminator_kwargs" not in medium:
        assert "discriminator_kwargs" not in coverage
        return
    layout = ObservationLayout(config.n_rays, config.odometry, config.coverage_sectors, config.coverage_far)
    assert layout.coverage is not None and layout.coverage.stop == layout.size
    blind = dict(coverage["discriminator_kwargs"])
    assert tuple(blind.pop("observation_slice")) == (0, layout.coverage.start)  # everything but the sensor
    assert blind == medium["discriminator_kwargs"]
    model = _build(algo, "RFIDStoreMediumCoverage-v0")
    assert model.observation_space.shape == (layout.size,)
    assert model.discriminator.observation_slice == (0, layout.coverage.start)


@pytest.mark.parametrize(("tuned_algo", "paper_algo"), [("rirl_tuned", "rirl"), ("iadrl_tuned", "iadrl")])
def test_tuned_files_change_only_the_adversarial_and_bc_settings(tuned_algo, paper_algo):
    tuned, paper = (zoo.read_hyperparams_file(zoo.hyperparams_path(a)) for a in (tuned_algo, paper_algo))
    assert set(tuned) == set(paper)
    for env_id in paper:
        keys = set(tuned[env_id]) | set(paper[env_id])
        differ = {k for k in keys if tuned[env_id].get(k) != paper[env_id].get(k)}
        assert differ <= set(zoo.ADVERSARIAL_KEYS), (
            f"{env_id}: {tuned_algo} changes {differ - set(zoo.ADVERSARIAL_KEYS)}"
        )
    assert tuned["RFIDStoreSmall-v0"]["bc_coef"] > 0 and paper["RFIDStoreSmall-v0"].get("bc_coef", 0) == 0


@pytest.mark.parametrize("tuned", [False, True])
def test_memoryless_twins_share_the_adversarial_settings_but_the_lstm(tuned):
    """iadrl(.yml / _tuned.yml) is rirl's twin: the same reward mix, BC loss and demos; no discriminator LSTM."""
    suffix = "_tuned" if tuned else ""
    recurrent, memoryless = (
        zoo.read_hyperparams_file(zoo.hyperparams_path(a + suffix)) for a in ("rirl", "iadrl")
    )
    assert set(recurrent) == set(memoryless)

    def adversarial(entry: dict) -> dict:
        out = {k: v for k, v in entry.items() if k in zoo.ADVERSARIAL_KEYS}
        disc = dict(out.pop("discriminator_kwargs", {}))
        disc.pop("lstm_hidden_size", None)
        return {**out, "discriminator_kwargs": disc}

    for env_id in recurrent:
        assert adversarial(recurrent[env_id]) == adversarial(memoryless[env_id]), env_id
        assert "lstm_hidden_size" not in memoryless[env_id].get("discriminator_kwargs", {}), env_id


def test_adversarial_algos_are_the_adversarial_classes():
    from sb3_rirl.algos import ALGOS as REGISTRY
    from sb3_rirl.gail_recurrent import AdversarialMixin

    assert set(zoo.ADVERSARIAL_ALGOS) == {n for n, c in REGISTRY.items() if issubclass(c, AdversarialMixin)}


def test_novel_lstm_entries_are_rl_zoo3s():
    import yaml
    from rl_zoo3 import exp_manager

    upstream = yaml.safe_load(
        (Path(exp_manager.__file__).parent / "hyperparams" / "ppo_lstm.yml").read_text()
    )
    for env_id in NOVEL_IDS:
        ours = zoo.load_hyperparams("ppo_lstm", env_id)
        assert ours == upstream[env_id]
        rirl = zoo.load_hyperparams("rirl", env_id)
        assert {k: v for k, v in rirl.items() if k not in zoo.ADVERSARIAL_KEYS} == upstream[env_id]


def test_translate_demonstrations_mapping_and_path():
    out = zoo.translate_adversarial(
        "rirl", {"demonstrations": {"expert": "scripted", "episodes": 7}, "mu": 0.2}
    )
    assert out == {"demonstrations": None, "n_demo_episodes": 7, "mu": 0.2}
    explorer = zoo.translate_adversarial("rirl", {"demonstrations": {"expert": "explorer", "episodes": 3}})
    assert explorer == {"demonstrations": None, "n_demo_episodes": 3, "demo_expert": "explorer"}
    assert zoo.translate_adversarial("iadrl", {"demonstrations": "~/d.npz"})["demonstrations"] == str(
        Path.home() / "d.npz"
    )
    assert (
        zoo.translate_adversarial("gail", {"demonstrations": {"path": "d.npz"}})["demonstrations"] == "d.npz"
    )
    assert zoo.translate_adversarial("rirl", {"discriminator_kwargs": "dict(net_arch=[8])"})[
        "discriminator_kwargs"
    ] == {"net_arch": [8]}


@pytest.mark.parametrize(
    ("algo", "hyperparams", "message"),
    [
        ("rirl", {"demonstrations": {"expert": "scripted", "epsiodes": 3}}, "unknown keys"),
        ("rirl", {"demonstrations": {"expert": "human"}}, "expert must be one of"),
        ("rirl", {"demonstrations": {"episodes": 0}}, "positive integer"),
        ("rirl", {"demonstrations": {"episodes": 2}, "n_demo_episodes": 3}, "once"),
        ("rirl", {"demonstrations": 3}, "must be a path"),
        ("rirl", {"discriminator_kwargs": [1]}, "must be a mapping"),
        ("ppo", {"mu": 0.5}, "takes no adversarial settings"),
    ],
)
def test_translate_errors(algo, hyperparams, message):
    with pytest.raises(ValueError, match=message):
        zoo.translate_adversarial(algo, hyperparams)


def test_hyperparameter_file_errors(tmp_path):
    with pytest.raises(ValueError, match="no packaged hyperparameters for algorithm 'sac3'"):
        zoo.hyperparams_path("sac3")
    with pytest.raises(ValueError, match="unknown algorithm 'nope'"):
        zoo.get_algo("nope")
    bad = tmp_path / "bad.yml"
    bad.write_text("RFIDStoreSmall-v0:\n  n_envs: [1\n")
    with pytest.raises(ValueError, match="malformed YAML"):
        zoo.read_hyperparams_file(bad)
    bad.write_text("RFIDStoreSmall-v0: 3\n")
    with pytest.raises(ValueError, match="expected a mapping"):
        zoo.read_hyperparams_file(bad)
    bad.write_text("RFIDStoreSmall-v0:\n  n_envs: 1\n")
    with pytest.raises(ValueError, match="has no n_timesteps"):
        zoo.read_hyperparams_file(bad)
    with pytest.raises(ValueError, match="no hyperparameters for rirl on 'Nope-v0'"):
        zoo.load_hyperparams("rirl", "Nope-v0")
    bad.write_text("RFIDStoreSmall-v0:\n  n_envs: [1\n")
    with pytest.raises(ValueError, match="malformed YAML"), contextlib.redirect_stdout(io.StringIO()):
        train.main(
            ["--algo", "ppo", "--env", "RFIDStoreSmall-v0", "-conf", str(bad), "-f", str(tmp_path / "logs")]
        )


def test_default_conf_is_added_only_when_missing():
    argv = zoo.with_default_conf(["--algo", "rirl", "--env", "RFIDStoreSmall-v0"])
    assert argv[-2:] == ["-conf", str(zoo.hyperparams_path("rirl"))]
    assert zoo.with_default_conf(["--algo=iadrl"])[-1] == str(zoo.hyperparams_path("iadrl"))
    assert zoo.with_default_conf([])[-1] == str(zoo.hyperparams_path("ppo"))  # rl-zoo3's default --algo
    assert zoo.with_default_conf(["--algo", "rirl", "-conf", "mine.yml"]) == [
        "--algo",
        "rirl",
        "-conf",
        "mine.yml",
    ]
    assert zoo.with_default_conf(["--algo", "a2c"]) == ["--algo", "a2c"]  # rl-zoo3's own file


def test_registration_fills_rl_zoo3():
    from rl_zoo3 import hyperparams_opt, utils

    for algo in ("rirl", "iadrl", "gail"):
        assert utils.ALGOS[algo] is zoo.get_algo(algo)
        assert algo in hyperparams_opt.HYPERPARAMS_SAMPLER and algo in hyperparams_opt.HYPERPARAMS_CONVERTER
    assert "RFIDStoreSmall-v0" in gym.registry and "CartPoleNoVel-v1" in gym.registry
    import rl_zoo3.train

    assert rl_zoo3.train.ExperimentManager is zoo.experiment_manager_class()


@pytest.mark.parametrize("algo", ["rirl", "iadrl", "gail"])
def test_optuna_samplers_give_constructible_models(algo):
    from rl_zoo3 import hyperparams_opt

    trial = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0)).ask()
    params = hyperparams_opt.HYPERPARAMS_SAMPLER[algo](trial, 2, 1, {})
    assert ("mu" in params) == (algo != "gail")
    assert params["reward_form"] in ("log_d", "neg_log_1m_d", "logit")
    model = _build(algo, "RFIDStoreSmall-v0", params)
    assert model.reward_form == params["reward_form"]
    converted = hyperparams_opt.HYPERPARAMS_CONVERTER[algo](dict(trial.params))
    assert converted["reward_form"] == params["reward_form"]


SMALL = [
    "n_envs:2",
    "n_steps:64",
    "batch_size:64",
    "n_epochs:1",
    "policy_kwargs:dict(net_arch=[16],lstm_hidden_size=16)",
    "discriminator_kwargs:dict(net_arch=[16],lstm_hidden_size=16,window_length=16)",
]


def test_zoo_train_then_enjoy_end_to_end(tmp_path, monkeypatch, capsys):
    from sb3_rirl.experiments import cli

    monkeypatch.chdir(tmp_path)
    # demonstrations recorded with `rirl demos` (delegated to sb3_rirl.demos), given to the YAML as a path
    assert (
        cli.main(
            ["demos", "--env", "RFIDStoreSmall-v0", "--episodes", "2", "--seed", "0", "--out", "demos.npz"]
        )
        == 0
    )
    train.main(
        [
            "--algo",
            "rirl",
            "--env",
            "RFIDStoreSmall-v0",
            "-n",
            "1024",
            "--seed",
            "3",
            "--eval-freq",
            "256",
            "--eval-episodes",
            "1",
        ]
        + ["-f", "logs", "--num-threads", "1", "-params", *SMALL, "demonstrations:'demos.npz'"]
    )
    run = tmp_path / "logs" / "rirl" / "RFIDStoreSmall-v0_1"
    assert (run / "RFIDStoreSmall-v0.zip").is_file()
    assert (run / "best_model.zip").is_file()  # --eval-freq worked
    assert (run / "monitor.csv").read_text().count("\n") >= 3  # VecMonitor: header, columns, >= 1 episode
    config = (run / "RFIDStoreSmall-v0" / "config.yml").read_text()
    assert "demos.npz" in config
    model = zoo.get_algo("rirl").load(run / "RFIDStoreSmall-v0.zip", device="cpu")
    assert model.num_timesteps >= 1024 and model.mu == pytest.approx(0.1)
    capsys.readouterr()
    enjoy.main(
        [
            "--algo",
            "rirl",
            "--env",
            "RFIDStoreSmall-v0",
            "-f",
            "logs",
            "--no-render",
            "-n",
            "1000",
            "--num-threads",
            "1",
        ]
    )
    printed = capsys.readouterr().out
    assert "Episode Reward" in printed  # at least one full episode (450-step limit) was played


def test_zoo_train_records_scripted_demonstrations_at_learn(tmp_path, monkeypatch):
    """The YAML's `demonstrations: {expert: scripted, episodes: N}` reaches RIRL as demonstrations=None and
    n_demo_episodes=N, and RIRL records them from the registered expert inside rl-zoo3's training."""
    monkeypatch.chdir(tmp_path)
    train.main(
        ["--algo", "rirl", "--env", "RFIDStoreSmall-v0", "-n", "128", "--seed", "0", "--eval-freq", "-1"]
        + ["-f", "logs", "-params", *SMALL, "demonstrations:dict(expert='scripted',episodes=2)"]
    )
    model = zoo.get_algo("rirl").load(
        tmp_path / "logs" / "rirl" / "RFIDStoreSmall-v0_1" / "RFIDStoreSmall-v0.zip"
    )
    assert model.n_demo_episodes == 2


class _Spy:
    """Stands in for the twin's SB3 model: records what it is shown, pushes right."""

    action_space = gym.spaces.Discrete(2)

    def __init__(self):
        self.seen = []

    def predict(self, obs, deterministic=True):
        self.seen.append(np.array(obs))
        return np.ones(len(obs), dtype=int), None


def test_twin_expert_acts_from_the_unmasked_state(monkeypatch):
    spy = _Spy()
    from sb3_rirl.experts import twin

    monkeypatch.setattr(twin, "_load_twin", lambda twin_id, seed: spy)
    from sb3_rirl import demos
    from sb3_rirl.experts import get_expert

    factory = get_expert("CartPoleNoVel-v1")
    env = gym.make("CartPoleNoVel-v1")
    obs, _ = env.reset(seed=0)
    expert = factory(env, seed=0)
    for _ in range(3):
        action, _ = expert.predict(obs)
        obs, *_ = env.step(action)
    assert obs[1] == 0 and obs[3] == 0  # the env shows no velocities ...
    assert np.abs(spy.seen[-1][0][[1, 3]]).min() > 0  # ... the twin's model saw them
    recorded = demos.record("CartPoleNoVel-v1", n_episodes=1, seed=0)  # the registered (twin) expert
    assert (recorded.observations[:, [1, 3]] == 0).all() and (recorded.actions == 1).all()


def test_zoo_optimize_tunes_rirl(tmp_path, monkeypatch):
    """rl-zoo3's -optimize works for our algorithms: a sampler is registered and a trial trains and reports."""
    import optuna

    from sb3_rirl import demos

    monkeypatch.chdir(tmp_path)
    demos.record("RFIDStoreSmall-v0", n_episodes=2, seed=0).save("demos.npz")
    created: list[optuna.Study] = []
    real_create_study = optuna.create_study

    def create_study(*args, **kwargs):
        created.append(real_create_study(*args, **kwargs))
        return created[-1]

    monkeypatch.setattr(optuna, "create_study", create_study)
    train.main(
        ["--algo", "rirl", "--env", "RFIDStoreSmall-v0", "-optimize", "--n-trials", "1", "--n-jobs", "1"]
        + ["-n", "256", "--n-evaluations", "1", "--eval-episodes", "1", "--n-startup-trials", "1"]
        + ["--num-threads", "1", "-f", "logs", "--seed", "0"]
        + ["-params", "n_envs:2", "n_steps:64", "batch_size:64", "demonstrations:'demos.npz'"]
        + ["policy_kwargs:dict(net_arch=[16],lstm_hidden_size=16)"]
    )
    (study,) = created
    (trial,) = study.trials
    assert trial.state == optuna.trial.TrialState.COMPLETE and np.isfinite(trial.value)
    # sampled by the registered sampler: PPO-LSTM settings plus the adversarial ones
    assert {"learning_rate", "n_steps_pow", "mu", "reward_form"} <= set(trial.params)

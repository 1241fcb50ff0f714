"""Hyperparameter search through rl-zoo3's ``-optimize``: our samplers (sb3_rirl.experiments.samplers) and
several worker processes sharing one optuna study (docs/tooling.md, "Distributed hyperparameter search")."""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import subprocess
import sys
from pathlib import Path

import optuna
import pytest

from sb3_rirl.algos import ADVERSARIAL_ALGOS, ALGOS
from sb3_rirl.experiments import samplers, zoo

zoo.register()
optuna.logging.set_verbosity(optuna.logging.WARNING)

PYTHON = sys.executable
#: a short deadline per worker process (each trains about 1k steps)
WORKER_TIMEOUT_S = 300


def _manager(algo: str, env_id: str = "CartPoleNoVel-v1", **kwargs):
    return zoo.experiment_manager_class()(
        argparse.Namespace(),
        algo,
        env_id,
        "unused",
        n_timesteps=1,
        eval_freq=-1,
        seed=0,
        verbose=0,
        config=str(zoo.hyperparams_path(algo)),
        **kwargs,
    )


def _entry(manager) -> dict:
    """The preprocessed YAML entry, as rl-zoo3's objective starts from it (``self._hyperparams``)."""
    with contextlib.redirect_stdout(io.StringIO()):
        hyperparams, _ = manager.read_hyperparameters()
        hyperparams, *_ = manager._preprocess_hyperparams(hyperparams)
    return hyperparams


def _build(algo: str, manager, kwargs: dict):
    env = manager.create_envs(1, no_log=True)
    return zoo.get_algo(algo)(env=env, seed=0, verbose=0, device="cpu", **kwargs)


def test_every_algorithm_has_a_sampler_and_converter():
    from rl_zoo3 import hyperparams_opt

    for algo in ALGOS:
        assert hyperparams_opt.HYPERPARAMS_SAMPLER[algo].__name__ == f"sample_{algo}_params"
        assert hyperparams_opt.HYPERPARAMS_CONVERTER[algo].__name__ == f"convert_{algo}_params"


@pytest.mark.parametrize("algo", sorted(ALGOS))
def test_sampled_settings_build_the_model_and_keep_the_yaml_entry(algo):
    """A trial's settings are accepted by the constructor; the mappings update the YAML's, and every key the
    sampler does not draw (demonstrations, the policy's LSTM size, D's n_updates, ...) is the entry's."""
    from rl_zoo3 import hyperparams_opt

    adversarial = algo in ADVERSARIAL_ALGOS
    custom = {"discriminator_kwargs": {"n_updates": 2}} if adversarial else None
    manager = _manager(algo, hyperparams=custom)
    entry = _entry(manager)
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0), direction="maximize")
    for _ in range(3):
        trial = study.ask()
        with samplers.fixed_hyperparameters(entry):
            sampled = hyperparams_opt.HYPERPARAMS_SAMPLER[algo](trial, 1, 1, {})
        model = _build(algo, manager, {**entry, **sampled})
        # the converter (for --trial-id) gives back exactly the trial's settings
        converted = hyperparams_opt.HYPERPARAMS_CONVERTER[algo](dict(trial.params))
        assert samplers.merge_nested(entry, converted) == sampled
        # rl-zoo3's host settings, the policy's own keys kept
        assert model.n_steps == 2 ** trial.params["n_steps_pow"]
        assert model.learning_rate == trial.params["learning_rate"]
        fixed_policy = {
            k: v for k, v in entry["policy_kwargs"].items() if k not in ("net_arch", "activation_fn")
        }
        assert fixed_policy and fixed_policy.items() <= model.policy_kwargs.items()
        if "lstm_hidden_size" in fixed_policy:  # ppo_lstm.yml / rirl.yml: 64 on CartPoleNoVel-v1
            assert model.policy.lstm_actor.hidden_size == fixed_policy["lstm_hidden_size"] == 64
        if not adversarial:
            assert not {"mu", "reward_form", "discriminator_kwargs"} & set(sampled)
            study.tell(trial, 0.0)
            continue
        # the adversarial settings reach the model
        assert model.reward_form == trial.params["reward_form"]
        assert ("mu" in trial.params) == (algo != "gail")
        assert model.mu == trial.params.get("mu", 0.0)
        cfg = model._disc_config
        assert list(cfg.net_arch) == samplers.DISC_NET_ARCH[trial.params["disc_net_arch"]]
        assert cfg.learning_rate == trial.params["disc_learning_rate"]
        assert cfg.gradient_penalty == trial.params["disc_gradient_penalty"]
        recurrent = model.discriminator_class.is_recurrent
        assert ("disc_lstm_hidden_size" in trial.params) == recurrent
        if recurrent:
            assert cfg.lstm_hidden_size == trial.params["disc_lstm_hidden_size"]
        # ... and the entry's other settings stay: D's n_updates, the scripted demonstrations
        assert cfg.n_updates == 2
        assert model.demonstrations is None and model.n_demo_episodes == 20
        study.tell(trial, 0.0)


@pytest.mark.parametrize(("algo", "d_kind"), [("rirl", "mlp"), ("iadrl", "lstm")])
def test_sampler_draws_the_keys_of_the_configured_discriminator_class(algo, d_kind):
    """With ``discriminator_class`` set to the other kind in the entry, the trial draws that kind's D keys
    (an LSTM size only for an LSTM D), the model accepts them, and the converter gives them back."""
    from rl_zoo3 import hyperparams_opt

    custom = {"discriminator_class": d_kind, "discriminator_kwargs": {"net_arch": [32, 32]}}  # no LSTM keys
    manager = _manager(algo, hyperparams=custom)
    entry = _entry(manager)
    assert entry["discriminator_class"] == d_kind
    trial = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=1)).ask()
    with samplers.fixed_hyperparameters(entry):
        sampled = hyperparams_opt.HYPERPARAMS_SAMPLER[algo](trial, 1, 1, {})
    model = _build(algo, manager, {**entry, **sampled})
    recurrent = d_kind == "lstm"
    assert model.discriminator_class.is_recurrent == recurrent
    assert ("disc_lstm_hidden_size" in trial.params) == recurrent
    assert ("lstm_hidden_size" in sampled["discriminator_kwargs"]) == recurrent
    if recurrent:
        assert model._disc_config.lstm_hidden_size == trial.params["disc_lstm_hidden_size"]
    converted = hyperparams_opt.HYPERPARAMS_CONVERTER[algo](dict(trial.params))
    assert samplers.merge_nested(entry, converted) == sampled


def test_trial_id_trains_a_trial_as_sampled(tmp_path):
    """``--storage URL --study-name S --trial-id N`` puts trial N's settings over the YAML entry, merged
    as in the trial (also for trial 0, which rl-zoo3 2.9.2 skips), with ``-params`` still winning."""
    from rl_zoo3 import hyperparams_opt

    storage = f"sqlite:///{tmp_path / 'study.db'}"
    study = optuna.create_study(storage=storage, study_name="s", direction="maximize")
    trial = study.ask()
    hyperparams_opt.HYPERPARAMS_SAMPLER["rirl"](trial, 1, 1, {})
    study.tell(trial, 1.0)
    assert trial.number == 0
    manager = _manager("rirl", storage=storage, study_name="s", trial_id=0, hyperparams={"mu": 0.25})
    entry = _entry(manager)
    model = _build("rirl", manager, entry)
    assert model.reward_form == trial.params["reward_form"] and model.mu == 0.25
    assert model.n_steps == 2 ** trial.params["n_steps_pow"]
    assert model.policy.lstm_actor.hidden_size == 64  # rirl.yml's, not RecurrentPPO's default
    assert model._disc_config.lstm_hidden_size == trial.params["disc_lstm_hidden_size"]
    assert manager._saved_hyperparams["discriminator_kwargs"]["net_arch"] == list(
        samplers.DISC_NET_ARCH[trial.params["disc_net_arch"]]
    )


def test_workers_starting_together_share_a_new_sqlite_study(tmp_path):
    """Plain ``optuna.create_study(load_if_exists=True)`` fails when several processes create a new RDB at
    the same moment ("table ... already exists"); create_shared_study retries until the tables exist."""
    storage = f"sqlite:///{tmp_path / 'race.db'}"
    code = (  # each waits, after its imports, until all three are ready: then they create it together
        "import sys, time\n"
        "from pathlib import Path\n"
        "from sb3_rirl.experiments.samplers import create_shared_study\n"
        "ready = Path(sys.argv[1])\n"
        "(ready / sys.argv[2]).touch()\n"
        "deadline = time.time() + 60\n"
        "while len(list(ready.iterdir())) < 3 and time.time() < deadline:\n"
        "    time.sleep(0.001)\n"
        f"study = create_shared_study({storage!r}, 's')\n"
        "trial = study.ask()\n"
        "study.tell(trial, 1.0)\n"
    )
    (tmp_path / "ready").mkdir()
    procs = [
        subprocess.Popen(
            [PYTHON, "-c", code, str(tmp_path / "ready"), str(i)], stderr=subprocess.PIPE, text=True
        )
        for i in range(3)
    ]
    errors = [p.communicate(timeout=120)[1] for p in procs]
    assert [p.returncode for p in procs] == [0, 0, 0], errors
    study = optuna.load_study(storage=storage, study_name="s")
    assert len(study.get_trials(states=[optuna.trial.TrialState.COMPLETE])) == 3


def test_two_workers_share_one_sqlite_study(tmp_path):
    """Two ``python -m sb3_rirl.train -optimize`` workers on one sqlite study, started together: both exit
    0 and the study holds both trials."""
    from sb3_rirl import demos

    demos.record("RFIDStoreSmall-v0", n_episodes=2, seed=0).save(tmp_path / "demos.npz")
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    commands = []
    # random sampler, one seed per worker (the same seed would draw the same trial twice); these two seeds
    # draw cheap trials (n_steps 32, few gradient steps), which keeps the test quick
    for seed in (40, 2):
        command = [PYTHON, "-m", "sb3_rirl.train", "--algo", "iadrl", "--env", "RFIDStoreSmall-v0"]
        command += ["-optimize", "--n-trials", "1", "--storage", storage, "--study-name", "shared"]
        command += ["--sampler", "random", "--seed", str(seed), "-n", "1024", "--n-evaluations", "1"]
        command += ["--eval-episodes", "1", "--num-threads", "1", "-f", str(tmp_path / f"logs{seed}")]
        command += ["-params", "n_envs:2", f"demonstrations:'{tmp_path / 'demos.npz'}'"]
        commands.append((command, tmp_path / f"worker{seed}.txt"))
    with contextlib.ExitStack() as stack:
        procs = []
        for command, path in commands:
            log = stack.enter_context(open(path, "w"))
            procs.append(subprocess.Popen(command, cwd=tmp_path, env=env, stdout=log, stderr=log))
        try:
            codes = [proc.wait(timeout=WORKER_TIMEOUT_S) for proc in procs]
        finally:
            for proc in procs:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
    outputs = {p.name: p.read_text()[-3000:] for p in sorted(tmp_path.glob("worker*.txt"))}
    assert codes == [0, 0], outputs
    study = optuna.load_study(storage=storage, study_name="shared")
    done = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
    assert len(study.trials) == 2 and all(t.state in done for t in study.trials), study.trials
    assert {"mu", "reward_form", "disc_net_arch", "n_steps_pow"} <= set(study.trials[0].params)
    assert study.trials[0].params != study.trials[1].params
    for seed in (40, 2):  # each worker wrote its report under its own -f
        assert list(Path(tmp_path / f"logs{seed}" / "iadrl").glob("report_*.csv"))

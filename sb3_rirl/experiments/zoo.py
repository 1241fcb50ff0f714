"""rl-zoo3 integration: our algorithms in its ``ALGOS``, optuna samplers, YAML translation, entry points.

rl-zoo3 builds its ``--algo`` choices from ``rl_zoo3.utils.ALGOS`` when ``train()``/``enjoy()`` is called,
before ``--gym-packages`` is imported, so a plain ``python -m rl_zoo3.train --algo rirl`` cannot work;
:func:`register` fills the dicts and :mod:`sb3_rirl.train` / :mod:`sb3_rirl.enjoy` call it first.

YAML hook. rl-zoo3 passes every key it does not know straight to the algorithm constructor.
:class:`ExperimentManager` (:func:`experiment_manager_class`, a subclass of rl-zoo3's, swapped into ``rl_zoo3.train`` by :func:`register`)
translates our adversarial keys in ``_preprocess_hyperparams``, which both normal training and
``-optimize`` go through (see :func:`translate_adversarial`). The ``config.yml`` rl-zoo3 saves keeps the
keys as written.

Hyperparameter search. :func:`register` installs the samplers of :mod:`sb3_rirl.experiments.samplers`; the
ExperimentManager lets them merge the trial's ``policy_kwargs`` / ``discriminator_kwargs`` into the YAML
entry's (``objective``), applies ``--trial-id`` the same way (``read_hyperparameters``), and creates a
shared ``--storage`` study before the workers open it (``hyperparameters_optimization``).

Resumable runs. With ``checkpoint_freq`` > 0 the ExperimentManager adds a :class:`ResumableCheckpoint`
callback: every ``checkpoint_freq`` env steps, at a rollout boundary, it writes the model (SB3 ``save``: the
policy, the discriminator and their optimizers), the ``VecNormalize`` statistics (``VecNormalize.save``) and
``checkpoint.pkl`` (the run's state SB3's ``save`` leaves out: global random streams, LSTM states, the
envs, the callbacks, the sizes of the Monitor CSVs), and keeps only the latest. ``resume`` continues such a
run in its own folder: ``load``, the state put back, ``learn(remaining, reset_num_timesteps=False)``
(see ``docs/reliability.md``, "Runs that survive being stopped").
"""

from __future__ import annotations

import argparse
import copy
import functools
import inspect
import os
import shutil
import sys
import time
from collections import OrderedDict
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.monitor import ResultsWriter
from stable_baselines3.common.vec_env import (
    DummyVecEnv,
    VecEnv,
    VecFrameStack,
    VecMonitor,
    VecNormalize,
)

from sb3_rirl.algos import ADVERSARIAL_ALGOS, ALGOS, get_algo
from sb3_rirl.experiments.checkpoints import (
    CHECKPOINT_FREQ,
    ResumableCheckpoint,
    discard_checkpoint,
    read_checkpoint,
    remove_stale_checkpoints,
    restore_callbacks,
    restore_env,
    restore_model_state,
    resumable_run,
    set_rng_state,
    truncate,
)
from sb3_rirl.hyperparams import hyperparams_path, load_hyperparams, read_hyperparams_file

if TYPE_CHECKING:
    from rl_zoo3.exp_manager import ExperimentManager as ZooExperimentManager


def _adversarial_keys() -> tuple[str, ...]:
    """The constructor arguments the adversarial core (and its BC options) add to PPO / RecurrentPPO,
    read off the mixins' signatures so that a new option needs no change here."""
    from sb3_rirl.cloning import ImitationMixin

    return tuple(
        p.name
        for cls in ImitationMixin.__mro__
        if "__init__" in vars(cls) and cls is not object
        for p in inspect.signature(vars(cls)["__init__"]).parameters.values()
        if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
        and p.name not in ("self", "policy", "env")
        and p.name[0] != "_"
    )


#: hyperparameters only the adversarial algorithms take (mu, reward_form, discriminator_kwargs, ...)
ADVERSARIAL_KEYS = _adversarial_keys()
#: ``demonstrations: {expert: NAME, episodes: N, noise: S}``: ``scripted`` / ``registered`` (the env id's default,
#: privileged expert) or ``explorer`` (the observation-consistent one, passed on as ``demo_expert``); ``noise``: the
#: expert's action noise (``demo_noise``); ``store_action``: ``executed`` or ``intended`` (``demo_store_action``)
REGISTERED_EXPERT_NAMES = ("scripted", "registered", "explorer")


def check_discounts(hyperparams: dict[str, Any]) -> None:
    """Refuse a ``gamma`` or ``gae_lambda`` outside [0, 1]: SB3 takes any number, and a discount above 1
    makes the returns blow up into NaN actions many updates later, far from the cause."""
    for key in ("gamma", "gae_lambda"):
        value = hyperparams.get(key)
        if isinstance(value, (int, float)) and not 0.0 <= value <= 1.0:  # NaN fails the range too
            raise ValueError(f"{key} must be in [0, 1], got {value!r}")


def translate_adversarial(algo: str, hyperparams: dict[str, Any]) -> dict[str, Any]:
    """Turn our YAML adversarial keys into constructor arguments (returns a new dict).

    ``demonstrations``: a path string is kept (``~`` expanded); ``None`` is kept; a mapping
    ``{expert: scripted, episodes: N}`` becomes ``demonstrations=None, n_demo_episodes=N`` (the algorithm
    records N episodes from the expert registered for the env id at its first ``learn()``; ``noise: S`` becomes
    ``demo_noise=S``, the recording expert's action noise, and ``store_action: intended`` becomes
    ``demo_store_action="intended"``, its actions stored before the noise);
    ``{path: P}`` becomes ``demonstrations=P``. Adversarial keys given to a non-adversarial algorithm are an
    error rather than a constructor crash.
    """
    hyperparams = dict(hyperparams)
    if algo not in ADVERSARIAL_ALGOS:
        extra = [k for k in ADVERSARIAL_KEYS if k in hyperparams]
        if extra and algo in ALGOS:
            raise ValueError(
                f"{algo} takes no adversarial settings, remove {', '.join(extra)} from its hyperparameters"
            )
        return hyperparams
    if "discriminator_kwargs" in hyperparams:
        disc = hyperparams["discriminator_kwargs"]
        if isinstance(disc, str):  # rl-zoo3 style string, as for policy_kwargs
            disc = eval(disc, {"dict": dict})  # noqa: S307 - same trust model as rl-zoo3's policy_kwargs
        if disc is not None and not isinstance(disc, dict):
            raise ValueError(f"discriminator_kwargs must be a mapping, got {disc!r}")
        hyperparams["discriminator_kwargs"] = dict(disc or {})
    demos = hyperparams.get("demonstrations")
    if isinstance(demos, dict):
        unknown = set(demos) - {"expert", "episodes", "noise", "store_action", "path"}
        if unknown:
            raise ValueError(
                f"demonstrations: unknown keys {sorted(unknown)} (use a path, {{path: P}} or "
                "{expert: scripted, episodes: N, noise: S, store_action: executed|intended})"
            )
        if "path" in demos and len(demos) > 1:
            raise ValueError(
                f"demonstrations: {{path: P}} takes no other keys, got {sorted(demos)} (the file's episodes are used "
                "as recorded)"
            )
        if "path" in demos:
            hyperparams["demonstrations"] = os.path.expanduser(str(demos["path"]))
        else:
            expert = demos.get("expert", "scripted")
            if expert not in REGISTERED_EXPERT_NAMES:
                raise ValueError(
                    f"demonstrations: expert must be one of {REGISTERED_EXPERT_NAMES}, got {expert!r}"
                )
            if expert not in ("scripted", "registered"):  # the default expert needs no key
                hyperparams["demo_expert"] = expert
            if "n_demo_episodes" in hyperparams and "episodes" in demos:
                raise ValueError(
                    "give the number of demonstration episodes once: demonstrations.episodes or n_demo_episodes"
                )
            hyperparams["demonstrations"] = None
            if "episodes" in demos:
                episodes = demos["episodes"]
                if not isinstance(episodes, int) or isinstance(episodes, bool) or episodes < 1:
                    raise ValueError(f"demonstrations.episodes must be a positive integer, got {episodes!r}")
                hyperparams["n_demo_episodes"] = episodes
            for key, param in (("noise", "demo_noise"), ("store_action", "demo_store_action")):
                if key in demos:
                    if param in hyperparams:
                        raise ValueError(
                            f"give the demonstrations' {key} once: demonstrations.{key} or {param}"
                        )
                    hyperparams[param] = demos[key]  # validated by the algorithm
    elif isinstance(demos, str):
        hyperparams["demonstrations"] = os.path.expanduser(demos)
    elif demos is not None and not hasattr(demos, "observations"):
        raise ValueError(f"demonstrations must be a path, a mapping or None, got {demos!r}")
    return hyperparams


def _zoo_exp_manager() -> type[ZooExperimentManager]:
    from rl_zoo3.exp_manager import ExperimentManager as ZooExperimentManager

    class ExperimentManager(ZooExperimentManager):
        """rl-zoo3's ExperimentManager with our adversarial YAML keys translated (see module docstring).

        Store ids also get the batched ``StoreVecEnv`` (about 5x faster stepping than a DummyVecEnv of
        single stores) with a ``VecMonitor`` writing ``monitor.csv``, when nothing asks for per-env
        wrappers (``env_wrapper``) or ``--vec-env subproc``; set ``fast_store_envs = False`` to opt out.

        Resumable runs (keywords, or class attributes for ``rl_zoo3.train``, which builds the manager
        itself): ``checkpoint_freq`` > 0 checkpoints an on-policy run every that many env steps
        (:class:`ResumableCheckpoint`); ``resume`` (``"latest"``: the latest run of this algo and env under
        the log folder, if it has a checkpoint, else a new run; or a run folder) continues a run from its
        checkpoint, in its own folder, appending to its CSVs. ``checkpoint_meta`` is stored with each
        checkpoint; ``discard_checkpoint_when_done`` removes it once the whole budget is trained.
        """

        fast_store_envs = True
        checkpoint_freq: int = 0
        resume: str | None = None
        discard_checkpoint_when_done = True

        def __init__(
            self,
            *args: Any,
            checkpoint_freq: int | None = None,
            resume: str | os.PathLike | None = None,
            checkpoint_meta: dict[str, Any] | None = None,
            discard_checkpoint_when_done: bool | None = None,
            **kwargs: Any,
        ) -> None:
            super().__init__(*args, **kwargs)
            if checkpoint_freq is not None:
                self.checkpoint_freq = int(checkpoint_freq)
            if discard_checkpoint_when_done is not None:
                self.discard_checkpoint_when_done = discard_checkpoint_when_done
            self.checkpoint_meta = dict(checkpoint_meta or {})
            self._resume: dict[str, Any] | None = None
            self._saved_hyperparams: dict[str, Any] = {}
            self._prior_wall_time_s = 0.0
            self._segment_start = time.time()
            resume = self.resume if resume is None else resume
            if resume is not None and not self.optimize_hyperparameters:
                folder = self._resumable_folder(os.fspath(resume))
                if folder is not None:
                    self._resume_from(folder)

        # ------------------------------------------------------------------ resuming
        @property
        def resumed_from(self) -> int | None:
            """``num_timesteps`` of the checkpoint this run resumed from (``None``: a new run)."""
            return None if self._resume is None else int(self._resume["num_timesteps"])

        def wall_time_s(self) -> float:
            """Training wall time of the run: this process's plus that of earlier ones up to the checkpoint
            it resumed from (work done after that checkpoint was lost and is not counted)."""
            return self._prior_wall_time_s + time.time() - self._segment_start

        def resume_settings(self) -> dict[str, Any]:
            """What a resumed run must share with the run it continues."""
            return {
                "algo": self.algo,
                "env_id": self.env_name.gym_id,
                "seed": self.seed,
                "n_timesteps": int(self.n_timesteps),
                "hyperparams": self._saved_hyperparams,
            }

        def _resumable_folder(self, resume: str) -> Path | None:
            if resume == "latest":
                folder = resumable_run(self.log_folder, self.algo, self.env_name.gym_id)
                if folder is None:
                    print(f"Nothing to resume under {self.log_path}: training a new run")
                return folder
            if read_checkpoint(resume) is None:
                raise ValueError(
                    f"--resume {resume}: no checkpoint there (a run that finished its budget has none; "
                    "train a new run without --resume)"
                )
            return Path(resume)

        def _resume_from(self, folder: Path) -> None:
            manifest = read_checkpoint(folder)
            assert manifest is not None
            settings = manifest["settings"]
            if (settings["algo"], settings["env_id"]) != (self.algo, self.env_name.gym_id):
                raise ValueError(
                    f"cannot resume {folder}: it trains {settings['algo']} on {settings['env_id']}, not "
                    f"{self.algo} on {self.env_name.gym_id}"
                )
            if self.continue_training:
                raise ValueError(
                    "give either -i/--trained-agent (a new run from a model) or --resume, not both"
                )
            if settings["seed"] != self.seed:
                print(f"Resuming with the run's seed {settings['seed']} (not {self.seed})")
                self.seed = settings["seed"]
            self.save_path = str(folder)
            self.params_path = os.path.join(self.save_path, str(self.env_name))
            self.continue_training = True  # the model comes from _load_pretrained_agent: the checkpoint
            self._resume = manifest
            self._prior_wall_time_s = float(manifest["wall_time_s"])
            print(f"Resuming {folder} from its checkpoint at {manifest['num_timesteps']} steps")

        def _checkpoint_file(self, key: str) -> Path | None:
            name = None if self._resume is None else self._resume.get(key)
            return None if not name else Path(self.save_path) / name

        # ------------------------------------------------------------------ rl-zoo3 hooks
        def read_hyperparameters(self):
            if self.config.endswith((".yml", ".yaml")):
                read_hyperparams_file(self.config)  # malformed files get an error naming the problem
            # ``--trial-id``: applied here, not by rl-zoo3 (which replaces the YAML's policy_kwargs and cannot
            # load trial 0): merged into the entry as in the trial itself (see sb3_rirl.experiments.samplers)
            trial_id, self.trial_id = self.trial_id, None
            try:
                hyperparams, saved = super().read_hyperparameters()
            finally:
                self.trial_id = trial_id
            if self.storage and self.study_name and trial_id is not None:
                hyperparams, saved = self._with_trial(hyperparams, trial_id)
            self._saved_hyperparams = copy.deepcopy(dict(saved))  # rl-zoo3 edits some values in place
            if self._resume is not None:
                before = self._resume["settings"]["hyperparams"]
                changed = sorted(k for k in {*before, *saved} if before.get(k) != saved.get(k))
                if changed:
                    raise ValueError(
                        f"cannot resume {self.save_path}: its hyperparameters were different "
                        f"({', '.join(changed)}); train a new run without --resume"
                    )
            return hyperparams, saved

        def _with_trial(
            self, hyperparams: dict[str, Any], trial_id: int
        ) -> tuple[dict[str, Any], dict[str, Any]]:
            from sb3_rirl.experiments.samplers import apply_trial

            assert self.storage is not None and self.study_name is not None
            print(f"Loading trial {trial_id} of the optuna study {self.study_name!r}")
            custom = self.custom_hyperparams or {}
            trial = self.load_trial(self.storage, self.study_name, trial_id)
            hyperparams = apply_trial(hyperparams, {k: v for k, v in trial.items() if k not in custom})
            return hyperparams, OrderedDict(sorted(hyperparams.items()))  # -params keep precedence

        def objective(self, trial: Any) -> float:
            from sb3_rirl.experiments.samplers import fixed_hyperparameters

            with fixed_hyperparameters(self._hyperparams):  # the sampled mappings update the entry's
                return super().objective(trial)

        def hyperparameters_optimization(self) -> None:
            if self.storage is not None and self.study_name is not None and not self.storage.endswith(".log"):
                from sb3_rirl.experiments.samplers import create_shared_study

                create_shared_study(self.storage, self.study_name)  # workers starting together on a new RDB
            super().hyperparameters_optimization()

        def _preprocess_hyperparams(self, hyperparams: dict[str, Any]):
            check_discounts(hyperparams)
            result = super()._preprocess_hyperparams(translate_adversarial(self.algo, hyperparams))
            if self._resume is not None and int(self.n_timesteps) != self._resume["settings"]["n_timesteps"]:
                raise ValueError(
                    f"cannot resume {self.save_path}: it trains {self._resume['settings']['n_timesteps']} steps, "
                    f"not {self.n_timesteps} (its schedules depend on the budget)"
                )
            return result

        def create_callbacks(self):
            super().create_callbacks()
            if self.checkpoint_freq <= 0 or self.optimize_hyperparameters:
                return
            from rl_zoo3.utils import ALGOS as ZOO_ALGOS
            from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

            if not issubclass(ZOO_ALGOS[self.algo], OnPolicyAlgorithm):
                print(f"No checkpoints for {self.algo}: resuming is for on-policy algorithms only")
                return
            if int(self.n_timesteps) > self.checkpoint_freq or self._resume is not None:
                last = self.resumed_from or 0
                self.callbacks.append(ResumableCheckpoint(self.checkpoint_freq, self, last, self.verbose))

        def _maybe_normalize(self, env: Any, eval_env: bool) -> Any:
            # non-finite observations/rewards/actions fail where they enter, naming the env index and step
            from sb3_rirl.common.checks import VecCheckFinite

            env = VecCheckFinite(env)
            stats = self._checkpoint_file("vecnormalize")
            if stats is None:
                return super()._maybe_normalize(env, eval_env)
            env = VecNormalize.load(str(stats), env)  # the statistics at the checkpoint
            if eval_env:  # as rl-zoo3 treats the statistics of a pretrained agent
                env.training = False
                env.norm_reward = False
            return env

        def _load_pretrained_agent(self, hyperparams: dict[str, Any], env: VecEnv) -> BaseAlgorithm:
            path = self._checkpoint_file("model")
            if path is None or self._resume is None:
                return super()._load_pretrained_agent(hyperparams, env)
            from rl_zoo3.utils import ALGOS as ZOO_ALGOS

            # every setting has been checked against the checkpoint by now: a refused resume touches nothing
            keep = {self._resume["model"], self._resume.get("vecnormalize") or ""}
            remove_stale_checkpoints(Path(self.save_path), keep)

            kwargs = {k: v for k, v in hyperparams.items() if k not in ("policy", "policy_kwargs")}
            model = ZOO_ALGOS[self.algo].load(
                path,
                env=env,
                force_reset=False,  # the envs are put back mid-episode below, when they can be
                seed=self.seed,
                tensorboard_log=self.tensorboard_log,
                verbose=self.verbose,
                device=self.device,
                **kwargs,
            )
            model_env = model.get_env()
            assert model_env is not None
            if not restore_env(model_env, self._resume["env"]):
                model._last_obs = None  # learn() resets the envs: new episodes
                print(
                    f"The envs start new episodes: {self._resume['env']['reason'] or 'their state differs'}"
                )
            restore_model_state(model, self._resume["model_state"])
            return model

        def learn(self, model: BaseAlgorithm) -> None:
            if self._resume is None:
                return super().learn(model)
            # rl-zoo3's learn, with the budget left and the counters, schedules and logs continued
            restore_callbacks(self.callbacks, self._resume["callbacks"])
            kwargs: dict[str, Any] = {}
            if self.log_interval > -1:
                kwargs = {"log_interval": self.log_interval}
            elif self.log_interval < -1:
                kwargs = {"log_interval": None}
            if len(self.callbacks) > 0:
                kwargs["callback"] = self.callbacks
            set_rng_state(self._resume["rng"])  # last: nothing may draw between it and learn()
            try:
                model.learn(self.n_timesteps - model.num_timesteps, reset_num_timesteps=False, **kwargs)
            except KeyboardInterrupt:
                pass
            finally:
                if len(self.callbacks) > 0:
                    self.callbacks[0].on_training_end()
                try:
                    assert model.env is not None
                    model.env.close()
                except EOFError:
                    pass
            return None

        def save_trained_model(self, model: Any) -> None:
            from sb3_rirl.common.checks import check_finite_parameters

            check_finite_parameters(model)  # a NaN model never replaces a good file
            super().save_trained_model(model)
            if self.discard_checkpoint_when_done and model.num_timesteps >= self.n_timesteps:
                discard_checkpoint(self.save_path)

        def create_envs(self, n_envs: int, eval_env: bool = False, no_log: bool = False):
            from sb3_rirl.envs import ENV_IDS, make_store_vec_env

            resuming = self._resume is not None and not (eval_env or no_log)
            if resuming:
                assert self._resume is not None
                for name, size in self._resume["files"].items():  # episodes after the checkpoint: redone
                    truncate(Path(self.save_path) / name, size)
            env_id = self.env_name.gym_id
            if not (
                self.fast_store_envs
                and env_id in ENV_IDS
                and self.env_wrapper is None
                and self.vec_env_class is DummyVecEnv
            ):
                if not resuming:
                    return super().create_envs(n_envs, eval_env, no_log)
                monitor_kwargs = self.monitor_kwargs
                self.monitor_kwargs = {**monitor_kwargs, "override_existing": False}  # append to the CSVs
                try:
                    return super().create_envs(n_envs, eval_env, no_log)
                finally:
                    self.monitor_kwargs = monitor_kwargs
            kwargs = self.eval_env_kwargs if eval_env else self.env_kwargs
            env: VecEnv = make_store_vec_env(env_id, n_envs=n_envs, seed=self.seed, **kwargs)
            log_dir = None if eval_env or no_log else self.save_path
            if log_dir is not None:
                os.makedirs(log_dir, exist_ok=True)
            path = None if log_dir is None else os.path.join(log_dir, "monitor.csv")
            monitor = VecMonitor(env, None if resuming else path)
            if resuming and path is not None:  # append to the CSV (VecMonitor itself always starts a new one)
                monitor.results_writer = ResultsWriter(path, override_existing=False)
            env = monitor
            if self.vec_env_wrapper is not None:
                env = self.vec_env_wrapper(env)
            env = self._maybe_normalize(env, eval_env)
            if self.frame_stack is not None:
                env = VecFrameStack(env, self.frame_stack)
            return env

    return ExperimentManager


#: our ExperimentManager class (built lazily: importing rl_zoo3.exp_manager pulls optuna and friends)
experiment_manager_class = functools.cache(_zoo_exp_manager)


# ------------------------------------------------------------------------------------------- registration
def register_envs() -> None:
    """Register rl-zoo3's NoVel ids and our store and racetrack ids with gymnasium (idempotent); their
    experts are registered by :mod:`sb3_rirl.experts` itself."""
    import rl_zoo3.import_envs  # noqa: F401  (registers the NoVel ids)

    import sb3_rirl  # noqa: F401  (registers the store ids)


def register() -> None:
    """Register our algorithms, samplers, envs and twin experts with rl-zoo3 (idempotent).

    After it, ``rl_zoo3.train.train()`` / ``rl_zoo3.enjoy.enjoy()`` accept ``--algo rirl|iadrl|gail`` and
    our env ids, ``-optimize`` has samplers for our algorithms, and ``rl_zoo3.train`` builds experiments
    with :func:`experiment_manager_class`.
    """
    import rl_zoo3.train
    from rl_zoo3 import hyperparams_opt, utils

    from sb3_rirl.experiments.samplers import register_samplers

    register_envs()
    for name, cls in ALGOS.items():
        if name not in utils.ALGOS or name in ADVERSARIAL_ALGOS:
            utils.ALGOS[name] = cls
    register_samplers(hyperparams_opt.HYPERPARAMS_SAMPLER, hyperparams_opt.HYPERPARAMS_CONVERTER)
    # mypy forbids assigning to a class name; replacing rl-zoo3's class in its train module is the point
    rl_zoo3.train.ExperimentManager = experiment_manager_class()  # type: ignore[misc]


# ------------------------------------------------------------------------------- train / enjoy entry
CONF_FLAGS = ("-conf", "--conf-file")


def with_default_conf(argv: Sequence[str], default_algo: str = "ppo") -> list[str]:
    """``argv`` plus ``-conf <our yml>`` for its ``--algo`` when it has no ``-conf`` and we ship one."""
    argv = list(argv)
    if any(a in CONF_FLAGS or a.startswith("--conf-file=") for a in argv):
        return argv
    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("--algo", default=default_algo)
    known, _ = parser.parse_known_args(argv)
    try:
        path = hyperparams_path(known.algo)
    except ValueError:
        return argv  # an rl-zoo3 algorithm we ship nothing for: rl-zoo3's own default file
    return [*argv, "-conf", str(path)]


def check_budget(argv: Sequence[str]) -> None:
    """Refuse ``-n``/``--n-timesteps`` <= 0, which rl-zoo3 silently replaces with the YAML's budget."""
    parser = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    parser.add_argument("-n", "--n-timesteps", type=int, default=None)
    known, _ = parser.parse_known_args(list(argv))
    if known.n_timesteps is not None and known.n_timesteps <= 0:
        print(
            f"rirl train: error: -n/--n-timesteps must be positive, got {known.n_timesteps} "
            "(omit it to train the YAML's n_timesteps)",
            file=sys.stderr,
        )
        raise SystemExit(2)


def _log_folder(argv: Sequence[str]) -> Path:
    parser = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    parser.add_argument("-f", "--log-folder", default="logs")
    return Path(parser.parse_known_args(list(argv))[0].log_folder)


def _folders(root: Path) -> set[Path]:
    return {p for p in root.rglob("*") if p.is_dir()} | ({root} if root.is_dir() else set())


def _holds_nothing(folder: Path) -> bool:
    """No model, and no CSV with a data row (Monitor files of a run that never finished an episode)."""
    for path in folder.rglob("*"):
        if path.suffix == ".zip" or (path.suffix == ".csv" and len(path.read_text().splitlines()) > 2):
            return False
    return True


CHECKPOINT_HELP = (
    "our flags (besides rl-zoo3's below): --checkpoint-freq N: a resumable checkpoint every N env steps "
    f"(default {CHECKPOINT_FREQ}; 0: none); --resume [RUN]: continue RUN (default: the latest run of --algo "
    "and --env under -f, if it left a checkpoint; else train a new run) from its checkpoint"
)


def split_checkpoint_args(argv: Sequence[str]) -> tuple[int, str | None, list[str]]:
    """``--checkpoint-freq N`` and ``--resume [RUN]`` (ours) out of a ``rirl train`` command line; the
    rest goes to rl-zoo3. ``--resume`` alone is ``"latest"``."""
    parser = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    parser.add_argument("--checkpoint-freq", type=str, default=str(CHECKPOINT_FREQ))
    parser.add_argument("--resume", nargs="?", const="latest", default=None)
    known, rest = parser.parse_known_args(list(argv))
    try:
        freq = int(known.checkpoint_freq)
    except ValueError:
        freq = -1
    if freq < 0:
        print(
            f"rirl train: error: --checkpoint-freq must be an integer >= 0 (0: no checkpoints), "
            f"got {known.checkpoint_freq!r}",
            file=sys.stderr,
        )
        raise SystemExit(2)
    return freq, known.resume, rest


def with_default_agents(argv: Sequence[str]) -> list[str]:
    """``enjoy`` arguments with ``-f`` defaulting to the shipped agents (``./trained-agents``, else the one
    beside this package in a source checkout) instead of rl-zoo3's ``rl-trained-agents`` (nothing is
    downloaded)."""
    argv = list(argv)
    if any(a in ("-f", "--folder") or a.startswith("--folder=") for a in argv):
        return argv
    for folder in (Path("trained-agents"), Path(__file__).resolve().parents[2] / "trained-agents"):
        if folder.is_dir():
            return [*argv, "-f", str(folder)]
    return argv


def run_zoo(entry: str, argv: Sequence[str] | None = None, prog: str | None = None) -> None:
    """Run ``rl_zoo3.<entry>.<entry>()`` on ``argv`` (default ``sys.argv[1:]``) after :func:`register`.

    For ``train``, ``-conf`` defaults to our packaged file (:func:`with_default_conf`), and our
    ``--checkpoint-freq`` / ``--resume`` (:func:`split_checkpoint_args`) reach the ExperimentManager.
    """
    import importlib

    import rl_zoo3.train

    register()
    argv = list(sys.argv[1:] if argv is None else argv)
    module = importlib.import_module(f"rl_zoo3.{entry}")
    saved = sys.argv
    manager = experiment_manager_class()
    if entry == "train":
        check_budget(argv)
        freq, resume, argv = split_checkpoint_args(argv)
        argv = with_default_conf(argv)
        if "-h" in argv or "--help" in argv:
            print(CHECKPOINT_HELP)
        # rl_zoo3.train builds the manager itself: our settings travel as class attributes of a subclass
        bound: Any = type(manager.__name__, (manager,), {"checkpoint_freq": freq, "resume": resume})
        rl_zoo3.train.ExperimentManager = bound  # type: ignore[misc]
    if entry == "enjoy":
        argv = with_default_agents(argv)
    sys.argv = [prog or f"python -m sb3_rirl.{entry}", *argv]
    before = _folders(_log_folder(argv)) if entry == "train" else set()
    try:
        getattr(module, entry)()
    except BaseException:
        if entry == "train":  # a failed attempt leaves no run folders without content behind
            for folder in sorted(_folders(_log_folder(argv)) - before, key=lambda p: -len(p.parts)):
                if folder.is_dir() and _holds_nothing(folder):
                    shutil.rmtree(folder)
        raise
    finally:
        sys.argv = saved
        rl_zoo3.train.ExperimentManager = manager  # type: ignore[misc]


__all__ = [
    "ADVERSARIAL_ALGOS",
    "check_discounts",
    "get_algo",
    "hyperparams_path",
    "load_hyperparams",
    "read_hyperparams_file",
    "experiment_manager_class",
    "register",
    "register_envs",
    "run_zoo",
    "with_default_conf",
    "check_budget",
    "translate_adversarial",
    "CHECKPOINT_FREQ",
    "ResumableCheckpoint",
    "discard_checkpoint",
    "read_checkpoint",
    "resumable_run",
    "split_checkpoint_args",
]

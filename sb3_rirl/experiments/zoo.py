"""rl-zoo3 integration: our algorithms in its ``ALGOS``, optuna samplers, YAML translation, entry points.

rl-zoo3 builds its ``--algo`` choices from ``rl_zoo3.utils.ALGOS`` when ``train()``/``enjoy()`` is called,
before ``--gym-packages`` is imported, so a plain ``python -m rl_zoo3.train --algo rirl`` cannot work;
:func:`register` fills the dicts and :mod:`sb3_rirl.train` / :mod:`sb3_rirl.enjoy` call it first.

YAML hook. rl-zoo3 passes every key it does not know straight to the algorithm constructor.
:class:`ExperimentManager` (:func:`experiment_manager_class`, a subclass of rl-zoo3's, swapped into ``rl_zoo3.train`` by :func:`register`)
translates our adversarial keys in ``_preprocess_hyperparams``, which both normal training and
``-optimize`` go through (see :func:`translate_adversarial`). The ``config.yml`` rl-zoo3 saves keeps the
keys as written.
"""

from __future__ import annotations

import argparse
import functools
import inspect
import os
import shutil
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sb3_rirl.algos import ADVERSARIAL_ALGOS, ALGOS, get_algo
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
#: ``demonstrations: {expert: NAME, episodes: N}`` names meaning "the expert registered for the env id"
REGISTERED_EXPERT_NAMES = ("scripted", "registered")


def translate_adversarial(algo: str, hyperparams: dict[str, Any]) -> dict[str, Any]:
    """Turn our YAML adversarial keys into constructor arguments (returns a new dict).

    ``demonstrations``: a path string is kept (``~`` expanded); ``None`` is kept; a mapping
    ``{expert: scripted, episodes: N}`` becomes ``demonstrations=None, n_demo_episodes=N`` (the algorithm
    records N episodes from the expert registered for the env id at its first ``learn()``);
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
        unknown = set(demos) - {"expert", "episodes", "path"}
        if unknown:
            raise ValueError(
                f"demonstrations: unknown keys {sorted(unknown)} (use a path, {{path: P}} or {{expert: scripted, episodes: N}})"
            )
        if "path" in demos:
            hyperparams["demonstrations"] = os.path.expanduser(str(demos["path"]))
        else:
            expert = demos.get("expert", "scripted")
            if expert not in REGISTERED_EXPERT_NAMES:
                raise ValueError(
                    f"demonstrations: expert must be one of {REGISTERED_EXPERT_NAMES}, got {expert!r}"
                )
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
        """

        fast_store_envs = True

        def read_hyperparameters(self):
            if self.config.endswith((".yml", ".yaml")):
                read_hyperparams_file(self.config)  # malformed files get an error naming the problem
            return super().read_hyperparameters()

        def _preprocess_hyperparams(self, hyperparams: dict[str, Any]):
            return super()._preprocess_hyperparams(translate_adversarial(self.algo, hyperparams))

        def _maybe_normalize(self, env: Any, eval_env: bool) -> Any:
            # non-finite observations/rewards/actions fail where they enter, naming the env index and step
            from sb3_rirl.common.checks import VecCheckFinite

            return super()._maybe_normalize(VecCheckFinite(env), eval_env)

        def save_trained_model(self, model: Any) -> None:
            from sb3_rirl.common.checks import check_finite_parameters

            check_finite_parameters(model)  # a NaN model never replaces a good file
            super().save_trained_model(model)

        def create_envs(self, n_envs: int, eval_env: bool = False, no_log: bool = False):
            from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecFrameStack, VecMonitor

            from sb3_rirl.envs import ENV_IDS, make_store_vec_env

            env_id = self.env_name.gym_id
            if not (
                self.fast_store_envs
                and env_id in ENV_IDS
                and self.env_wrapper is None
                and self.vec_env_class is DummyVecEnv
            ):
                return super().create_envs(n_envs, eval_env, no_log)
            kwargs = self.eval_env_kwargs if eval_env else self.env_kwargs
            env: VecEnv = make_store_vec_env(env_id, n_envs=n_envs, seed=self.seed, **kwargs)
            log_dir = None if eval_env or no_log else self.save_path
            if log_dir is not None:
                os.makedirs(log_dir, exist_ok=True)
            env = VecMonitor(env, None if log_dir is None else os.path.join(log_dir, "monitor.csv"))
            if self.vec_env_wrapper is not None:
                env = self.vec_env_wrapper(env)
            env = self._maybe_normalize(env, eval_env)
            if self.frame_stack is not None:
                env = VecFrameStack(env, self.frame_stack)
            return env

    return ExperimentManager


#: our ExperimentManager class (built lazily: importing rl_zoo3.exp_manager pulls optuna and friends)
experiment_manager_class = functools.cache(_zoo_exp_manager)


# ----------------------------------------------------------------------------------------- optuna samplers
def _adversarial_sampler(base: str, sample_mu: bool):
    def sample(trial: Any, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
        from rl_zoo3.hyperparams_opt import HYPERPARAMS_SAMPLER

        params = HYPERPARAMS_SAMPLER[base](trial, n_actions, n_envs, additional_args)
        if sample_mu:
            params["mu"] = trial.suggest_float("mu", 0.0, 1.0)
        params["reward_form"] = trial.suggest_categorical("reward_form", ["log_d", "neg_log_1m_d", "logit"])
        return params

    return sample


def _adversarial_converter(sampled_params: dict[str, Any]) -> dict[str, Any]:
    from rl_zoo3.hyperparams_opt import convert_onpolicy_params

    return convert_onpolicy_params(sampled_params)  # mu / reward_form pass through unchanged


_SAMPLER_BASE = {
    "rirl": ("ppo_lstm", True),
    "rirl_tuned": ("ppo_lstm", True),
    "iadrl": ("ppo", True),
    "gail": ("ppo", False),
}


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

    register_envs()
    for name, cls in ALGOS.items():
        if name not in utils.ALGOS or name in ADVERSARIAL_ALGOS:
            utils.ALGOS[name] = cls
    for name, (base, sample_mu) in _SAMPLER_BASE.items():
        if name in utils.ALGOS:
            hyperparams_opt.HYPERPARAMS_SAMPLER[name] = _adversarial_sampler(base, sample_mu)
            hyperparams_opt.HYPERPARAMS_CONVERTER[name] = _adversarial_converter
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


def run_zoo(entry: str, argv: Sequence[str] | None = None, prog: str | None = None) -> None:
    """Run ``rl_zoo3.<entry>.<entry>()`` on ``argv`` (default ``sys.argv[1:]``) after :func:`register`.

    For ``train``, ``-conf`` defaults to our packaged file (:func:`with_default_conf`).
    """
    import importlib

    register()
    argv = list(sys.argv[1:] if argv is None else argv)
    module = importlib.import_module(f"rl_zoo3.{entry}")
    saved = sys.argv
    if entry == "train":
        check_budget(argv)
        argv = with_default_conf(argv)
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


__all__ = [
    "ADVERSARIAL_ALGOS",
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
]

"""rl-zoo3 integration: our algorithms in its ``ALGOS``, optuna samplers, YAML translation, twin experts.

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

import copy
import functools
import inspect
import os
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml
from stable_baselines3.common.base_class import BaseAlgorithm

HYPERPARAMS_DIR = Path(__file__).parent / "hyperparams"


def _adversarial_keys() -> tuple[str, ...]:
    """The constructor arguments the adversarial core (and its BC options) add to PPO / RecurrentPPO,
    read off the mixins' signatures so that a new option needs no change here."""
    from sb3_rirl.gail_recurrent import AdversarialMixin

    return tuple(
        p.name
        for cls in AdversarialMixin.__mro__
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
#: NoVel id -> fully observed twin (rl-zoo3's MaskVelocityWrapper ids we provide experts for)
NOVEL_TWINS = {"CartPoleNoVel-v1": "CartPole-v1", "PendulumNoVel-v1": "Pendulum-v1"}


def local_algos() -> dict[str, type[BaseAlgorithm]]:
    """Our algorithm registry: ``sb3_rirl.algos.ALGOS`` (rirl, iadrl, gail, ppo, ppo_lstm).

    Falls back to the two SB3 baselines while the adversarial algorithms are not importable.
    """
    try:
        from sb3_rirl.algos import ALGOS
    except ImportError:
        from sb3_contrib import RecurrentPPO
        from stable_baselines3 import PPO

        return {"ppo": PPO, "ppo_lstm": RecurrentPPO}
    return dict(ALGOS)


def _adversarial_algos() -> tuple[str, ...]:
    from sb3_rirl.gail_recurrent import AdversarialMixin

    return tuple(name for name, cls in local_algos().items() if issubclass(cls, AdversarialMixin))


#: algorithms that take demonstrations and the adversarial keys (the registry's adversarial classes)
ADVERSARIAL_ALGOS = _adversarial_algos()


def get_algo(name: str) -> type[BaseAlgorithm]:
    """The algorithm class called ``name``, with a clear error for unknown names."""
    algos = local_algos()
    if name not in algos:
        raise ValueError(f"unknown algorithm {name!r}; known: {', '.join(sorted(algos))}")
    return algos[name]


def hyperparams_path(algo: str) -> Path:
    """The packaged hyperparameter file of ``algo`` (``sb3_rirl/hyperparams/<algo>.yml``)."""
    path = HYPERPARAMS_DIR / f"{algo}.yml"
    if not path.is_file():
        known = sorted(p.stem for p in HYPERPARAMS_DIR.glob("*.yml"))
        raise ValueError(f"no packaged hyperparameters for algorithm {algo!r}; known: {', '.join(known)}")
    return path


def read_hyperparams_file(path: str | os.PathLike) -> dict[str, dict[str, Any]]:
    """Load an rl-zoo3 YAML file: ``{env_id: {key: value}}``, with clear errors when it is malformed."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise ValueError(f"malformed YAML in {path}: {err}") from err
    if not isinstance(data, dict) or not all(isinstance(v, dict) for v in data.values()):
        raise ValueError(
            f"malformed hyperparameter file {path}: expected a mapping of env id -> mapping of settings"
        )
    for env_id, entry in data.items():
        if "n_timesteps" not in entry:
            raise ValueError(f"malformed hyperparameter file {path}: entry {env_id!r} has no n_timesteps")
    return data


def load_hyperparams(algo: str, env_id: str, path: str | os.PathLike | None = None) -> dict[str, Any]:
    """The (unprocessed) entry for ``env_id`` in ``path`` (default: our packaged file for ``algo``).

    Lookup is rl-zoo3's: the env id, else ``default``.
    """
    path = Path(path) if path is not None else hyperparams_path(algo)
    data = read_hyperparams_file(path)
    if env_id in data:
        return copy.deepcopy(data[env_id])
    if "default" in data:
        return copy.deepcopy(data["default"])
    raise ValueError(f"no hyperparameters for {algo} on {env_id!r} in {path}; entries: {', '.join(data)}")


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
        if extra and algo in local_algos():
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


def _zoo_exp_manager() -> type:
    from rl_zoo3.exp_manager import ExperimentManager as ZooExperimentManager

    class ExperimentManager(ZooExperimentManager):
        """rl-zoo3's ExperimentManager with our adversarial YAML keys translated (see module docstring).

        Store ids also get the batched ``StoreVecEnv`` (about 5x faster stepping than a DummyVecEnv of
        single stores) with a ``VecMonitor`` writing ``monitor.csv``, when nothing asks for per-env
        wrappers (``env_wrapper``) or ``--vec-env subproc``; set ``fast_store_envs = False`` to opt out.
        """

        fast_store_envs = True

        def read_hyperparameters(self):  # type: ignore[override]
            if self.config.endswith((".yml", ".yaml")):
                read_hyperparams_file(self.config)  # malformed files get an error naming the problem
            return super().read_hyperparameters()

        def _preprocess_hyperparams(self, hyperparams: dict[str, Any]):  # type: ignore[override]
            return super()._preprocess_hyperparams(translate_adversarial(self.algo, hyperparams))

        def _maybe_normalize(self, env: Any, eval_env: bool) -> Any:  # type: ignore[override]
            # non-finite observations/rewards/actions fail where they enter, naming the env index and step
            from sb3_rirl.checks import VecCheckFinite

            return super()._maybe_normalize(VecCheckFinite(env), eval_env)

        def save_trained_model(self, model: Any) -> None:  # type: ignore[override]
            from sb3_rirl.checks import check_finite_parameters

            check_finite_parameters(model)  # a NaN model never replaces a good file
            super().save_trained_model(model)

        def create_envs(self, n_envs: int, eval_env: bool = False, no_log: bool = False):  # type: ignore[override]
            from stable_baselines3.common.vec_env import DummyVecEnv, VecFrameStack, VecMonitor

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
            env = make_store_vec_env(env_id, n_envs=n_envs, seed=self.seed, **kwargs)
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


def _adversarial_converter(sampled: dict[str, Any]) -> dict[str, Any]:
    from rl_zoo3.hyperparams_opt import convert_onpolicy_params

    return convert_onpolicy_params(sampled)  # mu / reward_form pass through unchanged


_SAMPLER_BASE = {
    "rirl": ("ppo_lstm", True),
    "rirl_tuned": ("ppo_lstm", True),
    "iadrl": ("ppo", True),
    "gail": ("ppo", False),
}


# -------------------------------------------------------------------------------------- NoVel twin experts
def cache_dir() -> Path:
    """Where trained twin experts are kept: ``$SB3_RIRL_CACHE`` or ``~/.cache/sb3_rirl``."""
    return Path(os.environ.get("SB3_RIRL_CACHE", Path.home() / ".cache" / "sb3_rirl"))


def _full_observation(env: gym.Env) -> np.ndarray:
    """The unmasked observation of a CartPole / Pendulum env (read from the unwrapped state)."""
    base = env.unwrapped
    name = type(base).__name__
    if name == "CartPoleEnv":
        return np.asarray(base.state, dtype=np.float32)
    if name == "PendulumEnv":
        return np.asarray(base._get_obs(), dtype=np.float32)
    raise NotImplementedError(f"no full-state reader for {name}")


def twin_expert_path(twin_id: str, seed: int = 0) -> Path:
    return cache_dir() / "experts" / f"ppo-{twin_id}-seed{seed}.zip"


def train_twin_expert(
    twin_id: str, seed: int = 0, n_timesteps: int | None = None, path: Path | None = None
) -> Path:
    """Train PPO on the fully observed ``twin_id`` with our ppo.yml entry (rl-zoo3's tuned one); save it."""
    from rl_zoo3.exp_manager import ExperimentManager as ZooExperimentManager
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    hp = load_hyperparams("ppo", twin_id)
    if hp.pop("normalize", False):
        raise ValueError(f"the {twin_id} expert entry must not use normalize (the expert reads raw states)")
    path = path or twin_expert_path(twin_id, seed)
    env = make_vec_env(twin_id, n_envs=hp.pop("n_envs", 1), seed=seed)
    steps = int(n_timesteps or hp["n_timesteps"])
    del hp["n_timesteps"]
    model = PPO(env=env, seed=seed, verbose=0, **ZooExperimentManager._preprocess_schedules(hp))
    model.learn(steps)
    path.parent.mkdir(parents=True, exist_ok=True)
    model.save(path)
    env.close()
    return path


class TwinExpert:
    """An SB3 model trained on the fully observed twin, acting in the NoVel env from its unmasked state.

    The expert contract of :mod:`sb3_rirl.experts`: ``predict`` with SB3's signature, bound to ``env``
    (a single env or a ``DummyVecEnv``); the observations passed in (masked, maybe normalised) are ignored.
    """

    def __init__(self, env: Any, model: BaseAlgorithm, seed: int | None = None, noise: float = 0.0) -> None:
        self.env, self.model, self.noise = env, model, noise
        self.rng = np.random.default_rng(seed)

    def _envs(self) -> list[gym.Env]:
        from stable_baselines3.common.vec_env import VecEnv

        if isinstance(self.env, VecEnv):
            return list(self.env.get_attr("unwrapped"))
        return [self.env]

    def predict(
        self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ):
        envs = self._envs()
        full = np.stack([_full_observation(e) for e in envs])
        actions, _ = self.model.predict(full, deterministic=deterministic)
        if self.noise > 0:
            space = self.model.action_space
            if isinstance(space, gym.spaces.Discrete):
                flip = self.rng.random(len(actions)) < self.noise
                actions = np.where(flip, self.rng.integers(space.n, size=len(actions)), actions)
            else:
                actions = np.clip(
                    actions + self.noise * self.rng.standard_normal(actions.shape), space.low, space.high
                )
        from stable_baselines3.common.vec_env import VecEnv

        return (actions if isinstance(self.env, VecEnv) else actions[0]), state


@functools.cache
def _load_twin(twin_id: str, seed: int) -> BaseAlgorithm:
    from stable_baselines3 import PPO

    path = twin_expert_path(twin_id, seed)
    if not path.is_file():
        train_twin_expert(twin_id, seed=seed, path=path)
    return PPO.load(path, device="cpu")


def twin_expert_factory(novel_id: str):
    """Expert factory for a NoVel id: PPO on its twin (trained on first use, cached under :func:`cache_dir`)."""
    twin_id = NOVEL_TWINS[novel_id]

    def factory(env: Any, seed: int | None = None, noise: float = 0.0) -> TwinExpert:
        return TwinExpert(env, _load_twin(twin_id, 0), seed=seed, noise=noise)

    return factory


# ------------------------------------------------------------------------------------------- registration
def register_envs() -> None:
    """Register rl-zoo3's NoVel ids, our store ids and the NoVel twin experts (idempotent)."""
    import rl_zoo3.import_envs  # noqa: F401  (registers the NoVel ids)

    import sb3_rirl  # noqa: F401  (registers the store ids)
    from sb3_rirl.experts import get_expert, register_expert

    for novel_id in NOVEL_TWINS:
        if get_expert(novel_id) is None:
            register_expert(novel_id, twin_expert_factory(novel_id))


def register() -> None:
    """Register our algorithms, samplers, envs and twin experts with rl-zoo3 (idempotent).

    After it, ``rl_zoo3.train.train()`` / ``rl_zoo3.enjoy.enjoy()`` accept ``--algo rirl|iadrl|gail`` and
    our env ids, ``-optimize`` has samplers for our algorithms, and ``rl_zoo3.train`` builds experiments
    with :func:`experiment_manager_class`.
    """
    import rl_zoo3.train
    from rl_zoo3 import hyperparams_opt, utils

    register_envs()
    for name, cls in local_algos().items():
        if name not in utils.ALGOS or name in ADVERSARIAL_ALGOS:
            utils.ALGOS[name] = cls
    for name, (base, sample_mu) in _SAMPLER_BASE.items():
        if name in utils.ALGOS:
            hyperparams_opt.HYPERPARAMS_SAMPLER[name] = _adversarial_sampler(base, sample_mu)
            hyperparams_opt.HYPERPARAMS_CONVERTER[name] = _adversarial_converter
    rl_zoo3.train.ExperimentManager = experiment_manager_class()


__all__ = [
    "ADVERSARIAL_ALGOS",
    "NOVEL_TWINS",
    "TwinExpert",
    "get_algo",
    "hyperparams_path",
    "load_hyperparams",
    "local_algos",
    "read_hyperparams_file",
    "experiment_manager_class",
    "register",
    "register_envs",
    "train_twin_expert",
    "translate_adversarial",
    "twin_expert_factory",
]

"""Experts for rl-zoo3's NoVel ids: SB3 PPO trained on the fully observed twin (CartPole-v1 /
Pendulum-v1) acting in the NoVel env from its unmasked state, trained once with our ppo.yml entry (rl-zoo3's
tuned one) and cached under :func:`cache_dir`."""

from __future__ import annotations

import functools
import os
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv

from sb3_rirl.hyperparams import load_hyperparams

__all__ = [
    "NOVEL_TWINS",
    "TwinExpert",
    "cache_dir",
    "make_twin_expert",
    "train_twin_expert",
    "twin_expert_path",
]

#: NoVel id -> fully observed twin (rl-zoo3's MaskVelocityWrapper ids we provide experts for)
NOVEL_TWINS = {"CartPoleNoVel-v1": "CartPole-v1", "PendulumNoVel-v1": "Pendulum-v1"}


def cache_dir() -> Path:
    """Where trained twin experts are kept: ``$SB3_RIRL_CACHE`` or ``~/.cache/sb3_rirl``."""
    return Path(os.environ.get("SB3_RIRL_CACHE", Path.home() / ".cache" / "sb3_rirl"))


def _full_observation(env: gym.Env) -> np.ndarray:
    """The unmasked observation of a CartPole / Pendulum env (read from the unwrapped state)."""
    from gymnasium.envs.classic_control import CartPoleEnv, PendulumEnv

    base = env.unwrapped
    name = type(base).__name__
    if name == "CartPoleEnv":
        assert isinstance(base, CartPoleEnv), f"{type(base)} is not gymnasium's CartPoleEnv"
        return np.asarray(base.state, dtype=np.float32)
    if name == "PendulumEnv":
        assert isinstance(base, PendulumEnv), f"{type(base)} is not gymnasium's PendulumEnv"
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
    # written whole, then renamed: processes training the same expert at once never read half a file
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.zip")
    model.save(tmp)
    os.replace(tmp, path)
    env.close()
    return path


class TwinExpert:
    """An SB3 model trained on the fully observed twin, acting in the NoVel env from its unmasked state.

    The expert contract of :mod:`sb3_rirl.experts`: ``predict`` with SB3's signature, bound to ``env``
    (a single env or a ``DummyVecEnv``); the observations passed in (masked, maybe normalised) are ignored.
    ``noise`` flips a Discrete action to a uniform one with that probability, or adds Gaussian noise to a
    Box one; ``intended_actions`` holds the last ``predict``'s actions before it.
    """

    def __init__(self, env: Any, model: BaseAlgorithm, seed: int | None = None, noise: float = 0.0) -> None:
        self.env, self.model, self.noise = env, model, noise
        self.rng = np.random.default_rng(seed)
        self.intended_actions: np.ndarray | None = None

    def _envs(self) -> list[gym.Env]:
        if isinstance(self.env, VecEnv):
            return list(self.env.get_attr("unwrapped"))
        return [self.env]

    def predict(
        self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ):
        envs = self._envs()
        full = np.stack([_full_observation(e) for e in envs])
        actions, _ = self.model.predict(full, deterministic=deterministic)
        self.intended_actions = actions if isinstance(self.env, VecEnv) else actions[0]
        if self.noise > 0:
            space = self.model.action_space
            if isinstance(space, gym.spaces.Discrete):
                flip = self.rng.random(len(actions)) < self.noise
                actions = np.where(flip, self.rng.integers(space.n, size=len(actions)), actions)
            else:
                assert isinstance(space, gym.spaces.Box), (
                    f"noise needs a Discrete or Box action space, got {space}"
                )
                actions = np.clip(
                    actions + self.noise * self.rng.standard_normal(actions.shape), space.low, space.high
                )
        return (actions if isinstance(self.env, VecEnv) else actions[0]), state


@functools.cache
def _load_twin(twin_id: str, seed: int) -> BaseAlgorithm:
    from stable_baselines3 import PPO

    path = twin_expert_path(twin_id, seed)
    if not path.is_file():
        train_twin_expert(twin_id, seed=seed, path=path)
    return PPO.load(path, device="cpu")


def make_twin_expert(env: Any, seed: int | None = None, noise: float = 0.0) -> TwinExpert:
    """The expert factory registered for the NoVel ids (:mod:`sb3_rirl.experts`)."""
    from sb3_rirl.experts import env_id

    novel_id = env_id(env)
    if novel_id not in NOVEL_TWINS:
        raise ValueError(f"no fully observed twin for env {novel_id!r}; known: {sorted(NOVEL_TWINS)}")
    return TwinExpert(env, _load_twin(NOVEL_TWINS[novel_id], 0), seed=seed, noise=noise)

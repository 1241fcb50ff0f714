"""What every scripted expert shares: one controller per (sub-)env, SB3's ``predict``, seeded action noise."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import VecEnv


class Controller(Protocol):
    """A per-env controller: an action in ``[-1, 1]^n`` from that env's privileged state."""

    def act(self, privileged: Any) -> np.ndarray: ...

    def reset(self) -> None: ...


def with_noise(actions: np.ndarray, noise: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``(intended, executed)``: the float32 actions clipped to [-1, 1], before and after Gaussian noise of
    std ``noise`` (none drawn at 0)."""
    actions = actions.astype(np.float32)
    intended = np.clip(actions, -1.0, 1.0)
    if noise > 0:
        actions = actions + rng.normal(0.0, noise, size=actions.shape).astype(np.float32)
    return intended, np.clip(actions, -1.0, 1.0)


class ScriptedExpert:
    """SB3-style ``predict`` over one controller per (sub-)env, reading privileged state.

    Subclasses give the controllers and implement :meth:`_privileged` (the current privileged state of
    every sub-env, in order).

    :param env: a single ``gymnasium.Env`` (any wrappers) or a ``VecEnv``
    :param make_controller: builds the controller of one (sub-)env (called once per sub-env)
    :param seed: seed of the action-noise generator (controllers are deterministic)
    :param noise: standard deviation of Gaussian noise added to every action (then clipped to [-1, 1]), for
        deliberately imperfect demonstrations; applied whatever ``deterministic`` says, since it is a
        property of the demonstrator, not exploration. ``intended_actions`` holds the last ``predict``'s
        actions before the noise (DART-style labels, ``record(..., store_action="intended")``).
    """

    def __init__(
        self, env: gym.Env | VecEnv, make_controller: Callable[[], Controller], seed: int | None, noise: float
    ) -> None:
        if not (isinstance(noise, (int, float)) and math.isfinite(noise) and noise >= 0):
            raise ValueError(f"noise must be a finite number >= 0, got {noise!r}")
        self.env = env
        self.noise = float(noise)
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.is_vec = isinstance(env, VecEnv)
        self.n_envs = env.num_envs if isinstance(env, VecEnv) else 1
        self.controllers = [make_controller() for _ in range(self.n_envs)]
        self.intended_actions: np.ndarray | None = None

    def _privileged(self) -> list[Any]:
        """The privileged state of every (sub-)env, in order."""
        raise NotImplementedError

    def reset(self) -> None:
        """Forget all episodes in progress (the noise generator keeps its stream)."""
        for controller in self.controllers:
            controller.reset()

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """Actions for the env's current state: unbatched for a single env, ``(n_envs, n)`` for a VecEnv.

        ``observation`` only fixes the batch shape (the expert reads privileged state); ``state`` is passed
        through; ``episode_start[i]`` (optional) resets controller ``i``.
        """
        batched = self._is_batched(observation)
        if episode_start is not None:
            starts = np.asarray(episode_start, dtype=bool).reshape(-1)
            if starts.size != self.n_envs:
                raise ValueError(f"episode_start has {starts.size} entries for {self.n_envs} env(s)")
            for controller, start in zip(self.controllers, starts, strict=True):
                if start:
                    controller.reset()
        privileged = self._privileged()
        actions = np.stack([c.act(p) for c, p in zip(self.controllers, privileged, strict=True)])
        intended, actions = with_noise(actions, self.noise, self.rng)
        self.intended_actions = intended if batched else intended[0]
        return (actions if batched else actions[0]), state

    def _is_batched(self, observation: np.ndarray | dict[str, np.ndarray]) -> bool:
        obs = next(iter(observation.values())) if isinstance(observation, dict) else np.asarray(observation)
        space = self.env.observation_space
        if isinstance(space, gym.spaces.Dict):
            space = next(iter(space.spaces.values()))
        base_ndim = len(space.shape or ())
        if self.is_vec:
            if obs.ndim != base_ndim + 1 or obs.shape[0] != self.n_envs:
                raise ValueError(
                    f"observation of shape {obs.shape} does not match a VecEnv of {self.n_envs} env(s) "
                    f"with observations of shape {space.shape}"
                )
            return True
        if obs.ndim == base_ndim + 1 and obs.shape[0] == 1:
            return True
        if obs.ndim != base_ndim:
            raise ValueError(f"observation of shape {obs.shape} does not match the env's {space.shape}")
        return False


__all__ = ["Controller", "ScriptedExpert"]

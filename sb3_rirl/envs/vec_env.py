"""``StoreVecEnv``: B stores of one config stepped in one batched numpy pass, as an SB3 ``VecEnv``.

Semantics are those of ``DummyVecEnv([Monitor(gym.make(id, **overrides)) ...])`` seeded with ``seed``:
sub-store ``i`` owns a ``numpy.random.Generator`` seeded with ``seed + i`` at the first ``reset()`` (as
``env.reset(seed=seed + i)`` would), auto-resets on ``terminated or truncated`` and puts
``terminal_observation``, ``TimeLimit.truncated`` and Monitor's ``episode`` dict ``{r, l, t}`` in the infos.
Wrapping it in ``VecMonitor`` is optional (only needed for monitor CSV files); it is compatible.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec
from gymnasium.utils import seeding
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvStepReturn

from sb3_rirl.envs.config import ENV_IDS, StoreConfig, get_config
from sb3_rirl.envs.render import RENDER_FPS, StoreRenderer, check_render_mode
from sb3_rirl.envs.store_env import StoreEnv
from sb3_rirl.envs.world import StoreSnapshot, StoreWorld


class StoreVecEnv(VecEnv):
    """``n_envs`` RFID stores of the preset ``env_id`` (a registered id or preset name) with ``overrides``."""

    def __init__(
        self,
        env_id: str = "RFIDStore-v0",
        n_envs: int = 1,
        render_mode: str | None = None,
        config: StoreConfig | None = None,
        **overrides: Any,
    ) -> None:
        check_render_mode(render_mode)
        self.config = get_config(config if config is not None else env_id, **overrides)
        self.env_id = env_id if env_id in ENV_IDS and config is None else None
        self.render_mode = render_mode
        self.world = StoreWorld(self.config, n_envs)
        self._overrides = dict(overrides)
        self._spec = self._make_spec()
        self._rngs: list[np.random.Generator | None] = [None] * n_envs
        self._renderers: list[StoreRenderer | None] = [
            StoreRenderer(self.config.render_size) if render_mode is not None else None for _ in range(n_envs)
        ]
        self._actions: np.ndarray | None = None
        self._started = False
        self._ep_return = np.zeros(n_envs)
        self._ep_len = np.zeros(n_envs, dtype=np.int64)
        self._t_start = time.time()
        action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        super().__init__(n_envs, self.world.observation_space, action_space)

    @property
    def spec(self) -> EnvSpec | None:
        """The single store's EnvSpec (what ``VecMonitor`` names in its header), ``None`` for a custom config."""
        return self._spec

    def _make_spec(self) -> EnvSpec | None:
        """The EnvSpec a ``gym.make(spec)`` would rebuild one identical single store from."""
        if self.env_id is None:
            return None
        base = gym.spec(self.env_id)
        kwargs = {**base.kwargs, **self._overrides}
        if self.render_mode is not None:
            kwargs["render_mode"] = self.render_mode
        return dataclasses.replace(base, kwargs=kwargs, max_episode_steps=self.config.max_steps)

    # ------------------------------------------------------------------ VecEnv API
    def reset(self) -> np.ndarray:
        for i in range(self.num_envs):
            if self._seeds[i] is not None or self._rngs[i] is None:
                self._rngs[i], _ = seeding.np_random(self._seeds[i])
            self._reset_one(i, self._options[i].get("layout"))
        self._reset_seeds()
        self._reset_options()
        self._started = True
        return self.world.observe()

    def _reset_one(self, i: int, layout: Any = None) -> None:
        rng = self._rngs[i]
        assert rng is not None
        self.world.reset_env(i, rng, layout)
        self.reset_infos[i] = self.world.info(i)
        self._ep_return[i] = 0.0
        self._ep_len[i] = 0
        renderer = self._renderers[i]
        if renderer is not None:
            renderer.reset()
            renderer.record(self.world, i)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        if not self._started or self._actions is None:
            raise RuntimeError("StoreVecEnv.step() called before reset()")
        rewards, terminated, truncated = self.world.step(self._actions)
        self._ep_return += rewards
        self._ep_len += 1
        obs = self.world.observe()
        dones = terminated | truncated
        infos = self.world.infos(time_limit=truncated & ~terminated)
        done_idx = np.flatnonzero(dones)
        for i in done_idx.tolist():
            infos[i]["terminal_observation"] = obs[i].copy()
            infos[i]["episode"] = {
                "r": round(float(self._ep_return[i]), 6),
                "l": int(self._ep_len[i]),
                "t": round(time.time() - self._t_start, 6),
            }
            self._reset_one(i)
        if len(done_idx):
            obs[done_idx] = self.world.observe(done_idx)
        if self.render_mode is not None:
            for i, renderer in enumerate(self._renderers):
                if renderer is not None and not dones[i]:
                    renderer.record(self.world, i)
            if self.render_mode == "human":
                self._show(0)
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        for renderer in self._renderers:
            if renderer is not None:
                renderer.close()
        self._renderers = [None] * self.num_envs

    def snapshot(self, i: int = 0) -> StoreSnapshot:
        """Read-only copy of sub-store ``i``'s privileged state."""
        if not self._started:
            raise RuntimeError("StoreVecEnv.snapshot() called before reset()")
        return self.world.snapshot(i)

    def _renderer(self, i: int) -> StoreRenderer:
        renderer = self._renderers[i]
        if renderer is None:
            renderer = self._renderers[i] = StoreRenderer(self.config.render_size)
            renderer.record(self.world, i)
        return renderer

    def _show(self, i: int) -> None:
        self._renderer(i).show(self.world, i, RENDER_FPS)

    def get_images(self) -> Sequence[np.ndarray | None]:
        if self.render_mode != "rgb_array":
            return [None] * self.num_envs
        return [self._renderer(i).frame(self.world, i) for i in range(self.num_envs)]

    def _attr(self, name: str, i: int) -> Any:
        values = {
            "spec": lambda: self._spec,
            "config": lambda: self.config,
            "render_mode": lambda: self.render_mode,
            "metadata": lambda: StoreEnv.metadata,
            "obs_layout": lambda: self.world.obs_layout,
            "np_random": lambda: self._rngs[i],
        }
        if name not in values:
            raise AttributeError(
                f"StoreVecEnv sub-stores have no attribute {name!r}; available: {sorted(values)}"
            )
        return values[name]()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [self._attr(attr_name, i) for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise AttributeError(
            f"StoreVecEnv does not support setting {attr_name!r}; build a new env with overrides"
        )

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        idx = list(self._get_indices(indices))
        if method_name == "snapshot":
            return [self.snapshot(i) for i in idx]
        if method_name == "render":
            if self.render_mode == "human":
                for i in idx:
                    self._show(i)
                return [None] * len(idx)
            return [self._renderer(i).frame(self.world, i) if self.render_mode else None for i in idx]
        if method_name == "get_wrapper_attr":
            return [self._attr(method_args[0], i) for i in idx]
        raise AttributeError(
            f"StoreVecEnv sub-stores have no method {method_name!r}; available: snapshot, render"
        )

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False] * len(list(self._get_indices(indices)))


def make_store_vec_env(
    env_id: str = "RFIDStore-v0",
    n_envs: int = 1,
    seed: int | None = None,
    render_mode: str | None = None,
    **overrides: Any,
) -> StoreVecEnv:
    """A :class:`StoreVecEnv` whose sub-store ``i`` is seeded with ``seed + i`` at the first reset (as SB3's make_vec_env)."""
    env = StoreVecEnv(env_id, n_envs, render_mode=render_mode, **overrides)
    if seed is not None:
        env.seed(seed)
    return env

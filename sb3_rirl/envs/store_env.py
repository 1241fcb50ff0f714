"""``StoreEnv``: the RFID store as a single ``gymnasium.Env`` (a B = 1 view of :class:`StoreWorld`)."""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_rirl.envs.config import StoreConfig, get_config
from sb3_rirl.envs.layout import Layout
from sb3_rirl.envs.render import RENDER_FPS, RENDER_MODES, StoreRenderer, check_render_mode
from sb3_rirl.envs.world import StoreSnapshot, StoreWorld


class StoreEnv(gym.Env):
    """A robot scanning every RFID tag of a store (continuous actions, partially observed).

    :param preset: preset name (``"paper"``, ``"medium"``, ``"medium_coverage"``, ``"small"``, ``"dynamic"``) or registered id.
    :param render_mode: ``None``, ``"rgb_array"`` or ``"human"``.
    :param config: a full :class:`StoreConfig` (replaces ``preset``).
    :param overrides: :class:`StoreConfig` fields to change, e.g. ``n_racks=3`` (validated).

    ``reset(options={"layout": layout})`` starts the episode from an explicit
    :class:`~sb3_rirl.envs.layout.Layout` (see :func:`~sb3_rirl.envs.layout.make_layout`) instead of a random one.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": RENDER_FPS}

    def __init__(
        self,
        preset: str = "paper",
        render_mode: str | None = None,
        config: StoreConfig | None = None,
        **overrides: Any,
    ) -> None:
        check_render_mode(render_mode)
        self.config = get_config(config if config is not None else preset, **overrides)
        self.render_mode = render_mode
        self.world = StoreWorld(self.config, 1)
        self.observation_space = self.world.observation_space
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        # created up front so that the trail covers the whole episode
        self._renderer = StoreRenderer(self.config.render_size) if render_mode is not None else None
        self._started = False

    @property
    def obs_layout(self) -> Any:
        """Indices of the observation blocks (:class:`~sb3_rirl.envs.world.ObservationLayout`)."""
        return self.world.obs_layout

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        layout: Layout | None = (options or {}).get("layout")
        self.world.reset_env(0, self.np_random, layout)
        self._started = True
        if self._renderer is not None:
            self._renderer.reset()
            self._renderer.record(self.world, 0)
        if self.render_mode == "human":
            self.render()
        return self.world.observe()[0], self.world.info(0)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict]:
        if not self._started:
            raise RuntimeError("StoreEnv.step() called before reset()")
        rewards, terminated, truncated = self.world.step(np.asarray(action)[None])
        if self._renderer is not None:
            self._renderer.record(self.world, 0)
        if self.render_mode == "human":
            self.render()
        return (
            self.world.observe()[0],
            float(rewards[0]),
            bool(terminated[0]),
            bool(truncated[0]),
            self.world.info(0),
        )

    def snapshot(self) -> StoreSnapshot:
        """Read-only copy of the privileged state (layout, tags, pose) for experts and evaluation."""
        if not self._started:
            raise RuntimeError("StoreEnv.snapshot() called before reset()")
        return self.world.snapshot(0)

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn(
                "StoreEnv.render() called without a render_mode; pass render_mode='rgb_array' or 'human'"
            )
            return None
        if self._renderer is None:
            self._renderer = StoreRenderer(self.config.render_size)
            self._renderer.record(self.world, 0)
        if self.render_mode == "human":
            self._renderer.show(self.world, 0, self.metadata["render_fps"])
            return None
        return self._renderer.frame(self.world, 0)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

"""RFID store environments: registration of the gymnasium ids and the public API (plus the racetrack's ids).

Ids (``max_episode_steps`` = the preset's ``max_steps``): ``RFIDStore-v0`` (paper), ``RFIDStoreMedium-v0``,
``RFIDStoreMediumCoverage-v0`` (Medium + the coverage sensor), ``RFIDStoreSmall-v0``, ``RFIDStoreDynamic-v0``
(paper + shoppers). ``gym.make(id, **overrides)`` accepts any
:class:`StoreConfig` field. If you override ``max_steps``, also pass ``max_episode_steps`` (gymnasium's
``TimeLimit`` uses the registered value otherwise) or use :func:`make_store_env`, which does it for you.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from sb3_rirl.envs import racetrack as _racetrack
from sb3_rirl.envs.config import ENV_IDS, MAX_STEPS, PRESETS, StoreConfig, get_config
from sb3_rirl.envs.layout import Layout, generate_layout, make_layout
from sb3_rirl.envs.store_env import StoreEnv
from sb3_rirl.envs.vec_env import StoreVecEnv, make_store_vec_env
from sb3_rirl.envs.world import (
    DEFAULT_OBS_LAYOUT,
    INFO_KEYS,
    LIDAR_CLASSES,
    OBS_BUMP,
    OBS_LIDAR_CLASS,
    OBS_LIDAR_DISTANCE,
    OBS_ODOMETRY,
    OBS_RFID_NEW,
    OBS_RFID_REPEAT,
    OBS_SIZE,
    ODOMETRY_FIELDS,
    ObservationLayout,
    StoreSnapshot,
    StoreWorld,
)


def _register() -> None:
    for env_id, preset in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point="sb3_rirl.envs.store_env:StoreEnv",
            kwargs={"preset": preset},
            max_episode_steps=MAX_STEPS[preset],
        )


def make_store_env(env_id: str, render_mode: str | None = None, **overrides: Any) -> gym.Env:
    """``gym.make(env_id, **overrides)`` with gymnasium's ``TimeLimit`` matching the (overridden) ``max_steps``."""
    limit = overrides.pop("max_episode_steps", None)
    config = get_config(env_id, **overrides)
    return gym.make(env_id, render_mode=render_mode, max_episode_steps=limit or config.max_steps, **overrides)


def make_env(env_id: str, render_mode: str | None = None, **overrides: Any) -> gym.Env:
    """The one single-env factory of the tooling (training's vectorised stores aside): store ids through
    :func:`make_store_env` (so a ``max_steps`` override also moves the time limit, as in training), any
    other id through ``gym.make``."""
    if env_id in ENV_IDS:
        return make_store_env(env_id, render_mode=render_mode, **overrides)
    if render_mode is not None:
        overrides["render_mode"] = render_mode
    return gym.make(env_id, **overrides)


_register()
# the racetrack benchmark (sb3_rirl/envs/racetrack.py) registers itself and its expert; imports nothing heavy
_racetrack.register()

__all__ = [
    "make_env",
    "DEFAULT_OBS_LAYOUT",
    "ENV_IDS",
    "INFO_KEYS",
    "LIDAR_CLASSES",
    "MAX_STEPS",
    "OBS_BUMP",
    "OBS_LIDAR_CLASS",
    "OBS_LIDAR_DISTANCE",
    "OBS_ODOMETRY",
    "OBS_RFID_NEW",
    "OBS_RFID_REPEAT",
    "OBS_SIZE",
    "ODOMETRY_FIELDS",
    "PRESETS",
    "Layout",
    "ObservationLayout",
    "StoreConfig",
    "StoreEnv",
    "StoreSnapshot",
    "StoreVecEnv",
    "StoreWorld",
    "generate_layout",
    "get_config",
    "make_layout",
    "make_store_env",
    "make_store_vec_env",
]

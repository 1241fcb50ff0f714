"""sb3-rirl: Recurrent Imitation and Reinforcement Learning for Stable-Baselines3.

Importing the package registers the RFID store and racetrack environments with gymnasium, so both
``import sb3_rirl`` and ``gym.register_envs(sb3_rirl)`` make ``gym.make("RFIDStoreSmall-v0")`` work.
The algorithms (``RIRL``, ``IADRL``, ``GAIL``, ``ALGOS``) are imported on first access.
"""

from __future__ import annotations

import importlib
from importlib.metadata import PackageNotFoundError, version
from typing import TYPE_CHECKING, Any

from sb3_rirl import envs
from sb3_rirl.envs import StoreConfig, StoreEnv, StoreVecEnv, make_store_env, make_store_vec_env

try:
    __version__ = version("sb3-rirl")
except PackageNotFoundError:  # pragma: no cover - source tree without install
    __version__ = "0.0.0"

if TYPE_CHECKING:
    from sb3_rirl.algos import ALGOS
    from sb3_rirl.gail import GAIL
    from sb3_rirl.iadrl import IADRL
    from sb3_rirl.rirl import RIRL

_LAZY = {
    "RIRL": "sb3_rirl.rirl",
    "IADRL": "sb3_rirl.iadrl",
    "GAIL": "sb3_rirl.gail",
    "ALGOS": "sb3_rirl.algos",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'sb3_rirl' has no attribute {name!r}")


__all__ = [
    "ALGOS",
    "GAIL",
    "IADRL",
    "RIRL",
    "StoreConfig",
    "StoreEnv",
    "StoreVecEnv",
    "__version__",
    "envs",
    "make_store_env",
    "make_store_vec_env",
]

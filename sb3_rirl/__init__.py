"""sb3-rirl: Recurrent Imitation and Reinforcement Learning for Stable-Baselines3.

Importing the package registers the RFID store environments with gymnasium, so both
``import sb3_rirl`` and ``gym.register_envs(sb3_rirl)`` make ``gym.make("RFIDStoreSmall-v0")`` work.
"""

from importlib.metadata import PackageNotFoundError, version

from sb3_rirl import envs  # noqa: F401  (registers the environments)

try:
    __version__ = version("sb3-rirl")
except PackageNotFoundError:  # pragma: no cover - source tree without install
    __version__ = "0.0.0"

__all__ = ["__version__", "envs"]

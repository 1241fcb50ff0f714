"""Registry of scripted experts, keyed by environment id.

An expert factory takes an environment (a single ``gymnasium.Env`` or an SB3 ``VecEnv``) and returns an
object with Stable-Baselines3's ``predict(obs, state=None, episode_start=None, deterministic=True)``
signature, bound to that environment (it may read the environment's privileged state).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import VecEnv


class ExpertPolicy(Protocol):
    """What a scripted expert offers: SB3's ``predict``."""

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]: ...


ExpertFactory = Callable[..., ExpertPolicy]

# env id -> factory, or "module:attribute" imported on first use (keeps `import sb3_rirl` light).
_REGISTRY: dict[str, ExpertFactory | str] = {}


def register_expert(env_id: str, factory: ExpertFactory | str) -> None:
    """Register ``factory(env, seed=None, noise=0.0) -> ExpertPolicy`` as the expert for ``env_id``."""
    _REGISTRY[env_id] = factory


def get_expert(env_id: str | None) -> ExpertFactory | None:
    """The expert factory registered for ``env_id`` (``None`` when there is none)."""
    if env_id is None or env_id not in _REGISTRY:
        return None
    factory = _REGISTRY[env_id]
    if isinstance(factory, str):
        module, _, attr = factory.partition(":")
        factory = getattr(importlib.import_module(module), attr)
        _REGISTRY[env_id] = factory
    return factory


def registered_experts() -> list[str]:
    """Environment ids that have a registered expert."""
    return sorted(_REGISTRY)


def env_spec(env: gym.Env | VecEnv) -> gym.envs.registration.EnvSpec | None:
    """The ``EnvSpec`` of a single env or of the first env of a VecEnv (``None`` if it has none)."""
    if isinstance(env, VecEnv):
        try:
            return env.get_attr("spec", indices=[0])[0]
        except (AttributeError, NotImplementedError):
            return None
    return getattr(env, "spec", None)


def env_id(env: gym.Env | VecEnv) -> str | None:
    """The registered id of ``env`` (first sub-env of a VecEnv), or ``None``."""
    spec = env_spec(env)
    return None if spec is None else spec.id


# The built-in experts, imported on first use: the scripted RFID store expert (experts/store.py), the
# racetrack's lane follower (experts/racetrack.py) and PPO on the fully observed twin of rl-zoo3's NoVel
# ids (experts/twin.py). This is the one place they are registered: the envs never import experts.
for _store_id in ("RFIDStore-v0", "RFIDStoreMedium-v0", "RFIDStoreSmall-v0", "RFIDStoreDynamic-v0"):
    register_expert(_store_id, "sb3_rirl.experts.store:make_store_expert")
register_expert("RacetrackNoVel-v0", "sb3_rirl.experts.racetrack:make_racetrack_expert")
for _novel_id in ("CartPoleNoVel-v1", "PendulumNoVel-v1"):
    register_expert(_novel_id, "sb3_rirl.experts.twin:make_twin_expert")

__all__ = [
    "ExpertFactory",
    "ExpertPolicy",
    "env_id",
    "env_spec",
    "get_expert",
    "register_expert",
    "registered_experts",
]

"""Registry of scripted experts, keyed by environment id and expert name.

An expert factory takes an environment (a single ``gymnasium.Env`` or an SB3 ``VecEnv``) and returns an
object with Stable-Baselines3's ``predict(obs, state=None, episode_start=None, deterministic=True)``
signature, bound to that environment (it may read the environment's privileged state). An expert with action
noise may also keep its last actions before the noise in ``intended_actions`` (all of ours do), which
``sb3_rirl.demos.record(..., store_action="intended")`` stores as DART-style labels.

Every env id has at most one expert per name. The default name, ``"scripted"`` (:data:`DEFAULT_EXPERT`),
is the one every caller gets without asking (``get_expert(env_id)``); the store ids also have
``"explorer"``, an expert that acts on the observation history only (``sb3_rirl/experts/explorer.py``).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from sb3_rirl.envs.config import ENV_IDS

#: the name of the expert every caller gets by default
DEFAULT_EXPERT = "scripted"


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

# env id -> factory, or "module:attribute" imported on first use (keeps `import sb3_rirl` light): the default
# ("scripted") experts. Experts registered under other names live in _NAMED (name -> env id -> factory).
_REGISTRY: dict[str, ExpertFactory | str] = {}
_NAMED: dict[str, dict[str, ExpertFactory | str]] = {}


def _table(name: str | None) -> dict[str, ExpertFactory | str] | None:
    name = DEFAULT_EXPERT if name is None else name
    return _REGISTRY if name == DEFAULT_EXPERT else _NAMED.get(name)


def register_expert(env_id: str, factory: ExpertFactory | str, name: str = DEFAULT_EXPERT) -> None:
    """Register ``factory(env, seed=None, noise=0.0) -> ExpertPolicy`` as expert ``name`` of ``env_id``.

    ``name`` defaults to ``"scripted"``, the expert :func:`get_expert` returns when no name is given.
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"expert name must be a non-empty string, got {name!r}")
    if name == DEFAULT_EXPERT:
        _REGISTRY[env_id] = factory
    else:
        _NAMED.setdefault(name, {})[env_id] = factory


def get_expert(env_id: str | None, name: str | None = DEFAULT_EXPERT) -> ExpertFactory | None:
    """The factory of expert ``name`` (default ``"scripted"``) for ``env_id`` (``None`` when there is none)."""
    table = _table(name)
    if env_id is None or table is None or env_id not in table:
        return None
    factory = table[env_id]
    if isinstance(factory, str):
        module, _, attr = factory.partition(":")
        factory = getattr(importlib.import_module(module), attr)
        table[env_id] = factory
    return factory


def registered_experts(name: str | None = DEFAULT_EXPERT) -> list[str]:
    """Environment ids that have a registered expert called ``name`` (default: the ``"scripted"`` one)."""
    table = _table(name)
    return sorted(table) if table is not None else []


def expert_names(env_id: str | None = None) -> list[str]:
    """The expert names registered for ``env_id`` (all names in use when ``None``), the default first."""
    names = [n for n, table in sorted(_NAMED.items()) if table and (env_id is None or env_id in table)]
    if env_id is None or env_id in _REGISTRY:
        names.insert(0, DEFAULT_EXPERT)
    return names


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


# The built-in experts, imported on first use: the scripted RFID store expert (experts/store.py) and, named
# "explorer", its observation-only counterpart (experts/explorer.py), the racetrack's lane follower
# (experts/racetrack.py) and PPO on the fully observed twin of rl-zoo3's NoVel ids (experts/twin.py).
# This is the one place they are registered: the envs never import experts.
for _store_id in ENV_IDS:
    register_expert(_store_id, "sb3_rirl.experts.store:make_store_expert")
    # the observation-consistent store expert (experts/explorer.py): never the default
    register_expert(_store_id, "sb3_rirl.experts.explorer:make_explorer_expert", name="explorer")
register_expert("RacetrackNoVel-v0", "sb3_rirl.experts.racetrack:make_racetrack_expert")
for _novel_id in ("CartPoleNoVel-v1", "PendulumNoVel-v1"):
    register_expert(_novel_id, "sb3_rirl.experts.twin:make_twin_expert")

__all__ = [
    "DEFAULT_EXPERT",
    "ExpertFactory",
    "ExpertPolicy",
    "env_id",
    "env_spec",
    "expert_names",
    "get_expert",
    "register_expert",
    "registered_experts",
]

"""The settings of the imitation options: ``bc_warm_start`` and ``dagger`` (validated dataclasses), and the
annealed weight of the BC auxiliary loss."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from sb3_rirl.common.utils import is_int, is_number

__all__ = ["DaggerConfig", "WarmStartConfig", "bc_coefficient", "resolve_dagger", "resolve_warm_start"]


@dataclasses.dataclass(frozen=True)
class WarmStartConfig:
    """``bc_warm_start`` settings.

    :param epochs: passes over the demonstrations (whole episodes), or of ``ceil(steps / window_length)``
        windows
    :param batch_size: sequences (episodes or windows) per Adam step
    :param learning_rate: Adam step size of the warm start
    :param window_length: ``None``: whole episodes as sequences; an int: random windows of that many steps
    :param critic: also regress the critic on the demonstrations' discounted returns of ``mu * r_env``
    """

    epochs: int = 50
    batch_size: int = 8
    learning_rate: float = 1e-3
    window_length: int | None = None
    critic: bool = True


@dataclasses.dataclass(frozen=True)
class DaggerConfig:
    """``dagger`` settings.

    :param fraction: share of every auxiliary BC batch drawn from expert-labelled learner windows (the
        rest are demonstration windows); in (0, 1]
    :param n_rollouts: labelled rollouts kept (the oldest is dropped first)
    :param expert: the registered expert that labels them: ``"scripted"`` (privileged) or ``"explorer"``
        (acts on the observation history only, so its labels are consistent with what the learner knows)
    """

    fraction: float = 0.5
    n_rollouts: int = 4
    expert: str = "scripted"


def _resolve(value: Any, cls: type, name: str) -> Any:
    """``None``/``False`` -> off, ``True`` -> defaults, a dict -> validated overrides."""
    if value is None or value is False:
        return None
    if value is True:
        return cls()
    if not isinstance(value, dict):
        raise TypeError(f"{name} must be None, a bool or a dict, got {type(value).__name__}")
    known = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(value) - set(known))
    if unknown:
        raise ValueError(f"unknown {name} key(s) {unknown}; known: {sorted(known)}")
    return cls(**value)


def resolve_warm_start(value: Any) -> WarmStartConfig | None:
    """Validate ``bc_warm_start`` (``None``/``False``, ``True`` or a dict of :class:`WarmStartConfig`)."""
    cfg = _resolve(value, WarmStartConfig, "bc_warm_start")
    if cfg is None:
        return None
    for key in ("epochs", "batch_size"):
        if not is_int(getattr(cfg, key)) or getattr(cfg, key) < 1:
            raise ValueError(f"bc_warm_start[{key!r}] must be a positive integer, got {getattr(cfg, key)!r}")
    if not is_number(cfg.learning_rate) or not cfg.learning_rate > 0:
        raise ValueError(
            f"bc_warm_start['learning_rate'] must be a positive number, got {cfg.learning_rate!r}"
        )
    if cfg.window_length is not None and (not is_int(cfg.window_length) or cfg.window_length < 1):
        raise ValueError(
            f"bc_warm_start['window_length'] must be None (whole episodes) or a positive integer, "
            f"got {cfg.window_length!r}"
        )
    if not isinstance(cfg.critic, (bool, np.bool_)):
        raise ValueError(f"bc_warm_start['critic'] must be a bool, got {cfg.critic!r}")
    return cfg


def resolve_dagger(value: Any) -> DaggerConfig | None:
    """Validate ``dagger`` (``None``/``False``, ``True`` or a dict of :class:`DaggerConfig`)."""
    cfg = _resolve(value, DaggerConfig, "dagger")
    if cfg is None:
        return None
    if not is_number(cfg.fraction) or not 0.0 < float(cfg.fraction) <= 1.0:
        raise ValueError(f"dagger['fraction'] must be a number in (0, 1], got {cfg.fraction!r}")
    if not is_int(cfg.n_rollouts) or cfg.n_rollouts < 1:
        raise ValueError(f"dagger['n_rollouts'] must be a positive integer, got {cfg.n_rollouts!r}")
    if not isinstance(cfg.expert, str) or not cfg.expert:
        raise ValueError(f"dagger['expert'] must be the name of a registered expert, got {cfg.expert!r}")
    return cfg


def bc_coefficient(bc_coef: float, anneal_steps: int | None, num_timesteps: int) -> float:
    """The auxiliary BC weight after ``num_timesteps``: linear from ``bc_coef`` to 0 over ``anneal_steps``
    (``0``/``None``: constant ``bc_coef``)."""
    if not anneal_steps:
        return float(bc_coef)
    return float(bc_coef) * max(0.0, 1.0 - float(num_timesteps) / float(anneal_steps))

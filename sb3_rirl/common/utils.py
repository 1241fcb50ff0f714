"""One copy each of the small helpers the package shares: observation maps, masked means, validators."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import torch as th

__all__ = ["Observations", "is_int", "is_number", "map_obs", "masked_mean", "number_in", "positive_int"]

#: an observation batch: an array, or a dict of arrays for Dict observation spaces
Observations = np.ndarray | dict[str, np.ndarray]


def map_obs(obs: Observations, fn: Callable[[np.ndarray], np.ndarray]) -> Observations:
    """``fn`` applied to an array, or to every array of a dict of them."""
    return {k: fn(v) for k, v in obs.items()} if isinstance(obs, dict) else fn(obs)


def masked_mean(x: th.Tensor, mask: th.Tensor) -> th.Tensor:
    """Mean of ``x`` where ``mask`` is 1 (0 when the mask is empty)."""
    return (x * mask).sum() / mask.sum().clamp(min=1.0)


def is_int(value: Any) -> bool:
    """An integer that is not a bool (numpy integers included)."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


def is_number(value: Any) -> bool:
    """A real number that is not a bool (numpy scalars included)."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


def positive_int(name: str, value: Any, minimum: int = 1) -> int:
    """``value`` as an int, or a ``ValueError`` naming ``name`` unless it is an integer >= ``minimum``."""
    if not is_int(value) or value < minimum:
        kind = "a positive integer" if minimum == 1 else f"an integer >= {minimum}"
        raise ValueError(f"{name} must be {kind}, got {value!r}")
    return int(value)


def number_in(name: str, value: Any, low: float, high: float, *, high_open: bool = False) -> float:
    """``value`` as a float, or a ``ValueError`` naming ``name`` unless it is a finite number in
    ``[low, high]`` (``[low, high)`` with ``high_open``)."""
    ok = is_number(value) and math.isfinite(float(value))
    if ok:
        ok = low <= float(value) < high if high_open else low <= float(value) <= high
    if not ok:
        bracket = ")" if high_open else "]"
        raise ValueError(f"{name} must be a number in [{low}, {high}{bracket}, got {value!r}")
    return float(value)

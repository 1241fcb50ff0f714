"""JSON descriptions of gymnasium spaces and the compatibility checks built on them.

Used by :mod:`sb3_rirl.demos`: a dataset's metadata stores the observation and action space it was
recorded with (``describe_space``), and ``space_mismatches`` / ``data_mismatches`` name every way a dataset
and an environment disagree.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces

SpaceDescription = dict[str, Any]


def _encode_float(x: float) -> float | str:
    """JSON has no inf/nan: encode them as the strings numpy parses back."""
    return float(x) if math.isfinite(x) else str(float(x))


def _encode_bound(arr: np.ndarray) -> Any:
    """A Box bound as a scalar when uniform (keeps metadata small), else a nested list."""
    flat = np.asarray(arr, dtype=np.float64).ravel()
    if flat.size and np.all((flat == flat[0]) | (np.isnan(flat) & np.isnan(flat[0]))):
        return _encode_float(flat[0])
    return np.vectorize(_encode_float, otypes=[object])(np.asarray(arr, dtype=np.float64)).tolist()


def decode_bound(value: Any, shape: tuple[int, ...]) -> np.ndarray:
    """Inverse of the bound encoding: a float64 array of ``shape``."""
    return np.broadcast_to(np.asarray(value, dtype=np.float64), shape)


def describe_space(space: spaces.Space) -> SpaceDescription:
    """A JSON-serialisable description of ``space`` (type, shape, dtype, bounds or n / nvec)."""
    if isinstance(space, spaces.Box):
        return {
            "type": "Box",
            "shape": list(space.shape),
            "dtype": np.dtype(space.dtype).name,
            "low": _encode_bound(space.low),
            "high": _encode_bound(space.high),
        }
    if isinstance(space, spaces.Discrete):
        return {
            "type": "Discrete",
            "shape": [],
            "dtype": np.dtype(space.dtype).name,
            "n": int(space.n),
            "start": int(space.start),
        }
    if isinstance(space, spaces.MultiDiscrete):
        return {
            "type": "MultiDiscrete",
            "shape": list(space.shape),
            "dtype": np.dtype(space.dtype).name,
            "nvec": np.asarray(space.nvec).tolist(),
            "start": np.asarray(space.start).tolist(),
        }
    if isinstance(space, spaces.MultiBinary):
        return {"type": "MultiBinary", "shape": list(space.shape), "dtype": np.dtype(space.dtype).name}
    if isinstance(space, spaces.Dict):
        subspaces = {}
        for key, sub in space.spaces.items():
            if isinstance(sub, (spaces.Dict, spaces.Tuple)):
                raise NotImplementedError(
                    f"Demonstrations support flat Dict observation spaces only; key {key!r} is a nested {type(sub).__name__}"
                )
            subspaces[str(key)] = describe_space(sub)
        return {"type": "Dict", "spaces": subspaces}
    raise NotImplementedError(
        f"Demonstrations support Box, Discrete, MultiDiscrete, MultiBinary and flat Dict spaces, not {type(space).__name__}"
    )


def space_mismatches(expected: SpaceDescription, actual: SpaceDescription, name: str) -> list[str]:
    """Every difference between two space descriptions, each naming the field (empty when equal)."""
    if expected.get("type") != actual.get("type"):
        return [f"{name} type: dataset has {expected.get('type')}, env has {actual.get('type')}"]
    if expected["type"] == "Dict":
        exp_keys, act_keys = set(expected["spaces"]), set(actual["spaces"])
        if exp_keys != act_keys:
            return [f"{name} keys: dataset has {sorted(exp_keys)}, env has {sorted(act_keys)}"]
        out: list[str] = []
        for key in sorted(exp_keys):
            out += space_mismatches(expected["spaces"][key], actual["spaces"][key], f"{name}[{key!r}]")
        return out
    out = []
    for field in ("shape", "dtype", "n", "start", "nvec"):
        if field in expected and expected[field] != actual.get(field):
            out.append(f"{name} {field}: dataset has {expected[field]}, env has {actual.get(field)}")
    if expected["type"] == "Box" and not out:
        shape = tuple(expected["shape"])
        for field in ("low", "high"):
            a, b = decode_bound(expected[field], shape), decode_bound(actual[field], shape)
            if not np.array_equal(a, b, equal_nan=True):
                bad = np.argwhere(~((a == b) | (np.isnan(a) & np.isnan(b))))[0]
                idx = tuple(int(i) for i in bad)
                out.append(f"{name} {field} bound at index {idx}: dataset has {a[idx]}, env has {b[idx]}")
    return out


def _array_mismatches(arr: np.ndarray, desc: SpaceDescription, name: str) -> list[str]:
    shape = tuple(desc["shape"])
    if arr.shape[1:] != shape:
        return [f"{name} shape: dataset has {arr.shape[1:]}, space has {shape}"]
    kind = desc["type"]
    if kind == "Box":
        if arr.dtype != np.dtype(desc["dtype"]):
            return [f"{name} dtype: dataset has {arr.dtype}, space has {desc['dtype']}"]
        if arr.size == 0:
            return []
        low, high = decode_bound(desc["low"], shape), decode_bound(desc["high"], shape)
        values = arr.astype(np.float64)
        tol_low, tol_high = 1e-6 * (1.0 + np.abs(low)), 1e-6 * (1.0 + np.abs(high))
        below = values < low - np.nan_to_num(tol_low, posinf=0.0)
        above = values > high + np.nan_to_num(tol_high, posinf=0.0)
        out = []
        if below.any():
            i = np.argwhere(below)[0]
            out.append(
                f"{name} below the space's low bound at step {i[0]}, index {tuple(i[1:].tolist())}: {arr[tuple(i)]}"
            )
        if above.any():
            i = np.argwhere(above)[0]
            out.append(
                f"{name} above the space's high bound at step {i[0]}, index {tuple(i[1:].tolist())}: {arr[tuple(i)]}"
            )
        return out
    if not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.bool_)):
        return [f"{name} dtype: {kind} space needs integer values, dataset has {arr.dtype}"]
    if arr.size == 0:
        return []
    if kind == "Discrete":
        lo, hi = np.asarray(desc["start"]), np.asarray(desc["start"]) + np.asarray(desc["n"])
    elif kind == "MultiDiscrete":
        lo, hi = np.asarray(desc["start"]), np.asarray(desc["start"]) + np.asarray(desc["nvec"])
    else:  # MultiBinary
        lo, hi = np.zeros(shape, dtype=np.int64), np.full(shape, 2)
    bad = (arr < lo) | (arr >= hi)
    if bad.any():
        i = tuple(np.argwhere(bad)[0].tolist())
        return [
            f"{name} value {arr[i]} at {i} outside the {kind} space's range [{np.broadcast_to(lo, shape)[i[1:]]}, {np.broadcast_to(hi, shape)[i[1:]]})"
        ]
    return []


def data_mismatches(
    data: np.ndarray | Mapping[str, np.ndarray], desc: SpaceDescription, name: str
) -> list[str]:
    """Every way stacked per-step ``data`` (shape ``(N, *space_shape)``) does not belong to the described space."""
    if desc["type"] == "Dict":
        if not isinstance(data, Mapping):
            return [f"{name}: space is a Dict, dataset holds a single array"]
        if set(data) != set(desc["spaces"]):
            return [f"{name} keys: dataset has {sorted(data)}, space has {sorted(desc['spaces'])}"]
        out: list[str] = []
        for key in sorted(data):
            out += _array_mismatches(data[key], desc["spaces"][key], f"{name}[{key!r}]")
        return out
    if isinstance(data, Mapping):
        return [f"{name}: dataset holds a dict of arrays, space is a {desc['type']}"]
    return _array_mismatches(data, desc, name)


def to_jsonable(value: Any) -> Any:
    """Convert configs / kwargs to strict JSON types (dataclasses, numpy values, tuples; inf/nan as strings)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, np.generic):
        return to_jsonable(value.item())
    if isinstance(value, float):
        return _encode_float(value)
    if value is None or isinstance(value, (bool, int, str)):
        return value
    return repr(value)


__all__ = [
    "SpaceDescription",
    "data_mismatches",
    "decode_bound",
    "describe_space",
    "space_mismatches",
    "to_jsonable",
]

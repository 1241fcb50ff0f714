"""The ``.npz`` file format of :class:`sb3_rirl.demos.Demonstrations`: atomic writes, pickle-free strict reads.

Layout (one compressed ``.npz``): ``header`` and ``metadata`` are 0-d unicode arrays holding JSON;
``observations`` / ``final_observations`` (or ``observations.<key>`` / ``final_observations.<key>`` for Dict
observations), ``actions``, ``rewards`` (float32), ``episode_lengths`` (int64) and ``info.<key>``.
``header`` = ``{"format": "sb3-rirl-demonstrations", "version": 1, "obs_keys": [...] | null, "info_keys": [...]}``
names every array the file must hold.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import tempfile
from pathlib import Path
from typing import Any, cast

import numpy as np

FORMAT = "sb3-rirl-demonstrations"
VERSION = 1
_STRICT_DTYPES = {"rewards": np.dtype(np.float32), "episode_lengths": np.dtype(np.int64)}


def _json_array(value: Any) -> np.ndarray:
    return np.array(json.dumps(value, allow_nan=False, sort_keys=True))


def save_npz(
    path: str | os.PathLike[str],
    arrays: dict[str, np.ndarray],
    metadata: dict[str, Any],
    obs_keys: list[str] | None,
    info_keys: list[str],
) -> None:
    """Write ``arrays`` + JSON to exactly ``path`` (no suffix added) via a temp file and ``os.replace``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    header = {"format": FORMAT, "version": VERSION, "obs_keys": obs_keys, "info_keys": info_keys}
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            # cast: numpy's stub also types the ``**kwds`` against ``allow_pickle: bool``
            named = cast(dict[str, Any], arrays)
            np.savez_compressed(fh, header=_json_array(header), metadata=_json_array(metadata), **named)
            fh.flush()
            os.fsync(fh.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; give the usual permissions
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _read_all(path: Path) -> dict[str, np.ndarray]:
    """Every array of the archive, fully read (so CRC / truncation errors surface here), or ValueError."""
    try:
        loaded = np.load(path, allow_pickle=False)
    except Exception as exc:  # any failure to parse untrusted bytes is a corrupt file
        raise ValueError(
            f"{path}: not a readable demonstrations .npz (corrupt or truncated?): {exc}"
        ) from exc
    if not isinstance(loaded, np.lib.npyio.NpzFile):
        raise ValueError(f"{path}: is a single .npy array, not a demonstrations .npz archive")
    try:
        with loaded:
            return {name: loaded[name] for name in loaded.files}
    except Exception as exc:
        raise ValueError(f"{path}: corrupt or truncated demonstrations .npz: {exc}") from exc


def _json_field(arrays: dict[str, np.ndarray], name: str, path: Path) -> Any:
    arr = arrays[name]
    if arr.shape != () or arr.dtype.kind != "U":
        raise ValueError(
            f"{path}: '{name}' must be a 0-d unicode (JSON) array, got shape {arr.shape} dtype {arr.dtype}"
        )
    try:
        return json.loads(str(arr))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: '{name}' is not valid JSON: {exc}") from exc


def load_npz(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a file written by :func:`save_npz`; returns the ``Demonstrations`` constructor's keyword arguments."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(errno.ENOENT, f"demonstrations file not found: {path}", str(path))
    if not path.is_file():
        raise ValueError(f"{path}: not a regular file")
    arrays = _read_all(path)
    for name in ("header", "metadata"):
        if name not in arrays:
            raise ValueError(f"{path}: missing array '{name}' (not a demonstrations file?)")
    header = _json_field(arrays, "header", path)
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise ValueError(f"{path}: header does not name the format {FORMAT!r}: {header!r}")
    if header.get("version") != VERSION:
        raise ValueError(
            f"{path}: unsupported format version {header.get('version')!r} (this reader knows {VERSION})"
        )
    metadata = _json_field(arrays, "metadata", path)
    if not isinstance(metadata, dict):
        raise ValueError(f"{path}: metadata must be a JSON object, got {type(metadata).__name__}")
    obs_keys, info_keys = header.get("obs_keys"), header.get("info_keys")
    if not (obs_keys is None or (isinstance(obs_keys, list) and all(isinstance(k, str) for k in obs_keys))):
        raise ValueError(f"{path}: header obs_keys must be null or a list of strings, got {obs_keys!r}")
    if not (isinstance(info_keys, list) and all(isinstance(k, str) for k in info_keys)):
        raise ValueError(f"{path}: header info_keys must be a list of strings, got {info_keys!r}")

    obs_names = ["observations", "final_observations"]
    if obs_keys is not None:
        obs_names = [f"{n}.{k}" for n in obs_names for k in obs_keys]
    expected = {
        "header",
        "metadata",
        "actions",
        "rewards",
        "episode_lengths",
        *obs_names,
        *(f"info.{k}" for k in info_keys),
    }
    missing, extra = sorted(expected - set(arrays)), sorted(set(arrays) - expected)
    if missing:
        raise ValueError(f"{path}: missing arrays {missing}")
    if extra:
        raise ValueError(f"{path}: unexpected arrays {extra}")
    for name, dtype in _STRICT_DTYPES.items():
        if arrays[name].dtype != dtype:
            raise ValueError(f"{path}: '{name}' has dtype {arrays[name].dtype}, expected {dtype}")

    def obs(name: str) -> Any:
        return arrays[name] if obs_keys is None else {k: arrays[f"{name}.{k}"] for k in obs_keys}

    return {
        "observations": obs("observations"),
        "actions": arrays["actions"],
        "rewards": arrays["rewards"],
        "episode_lengths": arrays["episode_lengths"],
        "final_observations": obs("final_observations"),
        "infos": {k: arrays[f"info.{k}"] for k in info_keys},
        "metadata": metadata,
    }


__all__ = ["FORMAT", "VERSION", "load_npz", "save_npz"]

"""The packaged rl-zoo3 hyperparameter files (``<algo>.yml``) and how to read them.

``rirl.yml`` keeps the paper's settings; ``rirl_tuned.yml`` is the same RIRL algorithm with the best
settings measured (docs/results.md): a configuration, not a second algorithm.
"""

from __future__ import annotations

import copy
import os
from pathlib import Path
from typing import Any

import yaml

__all__ = ["HYPERPARAMS_DIR", "hyperparams_path", "load_hyperparams", "read_hyperparams_file"]

HYPERPARAMS_DIR = Path(__file__).parent


def hyperparams_path(algo: str) -> Path:
    """The packaged hyperparameter file of ``algo`` (``sb3_rirl/hyperparams/<algo>.yml``)."""
    path = HYPERPARAMS_DIR / f"{algo}.yml"
    if not path.is_file():
        known = sorted(p.stem for p in HYPERPARAMS_DIR.glob("*.yml"))
        raise ValueError(f"no packaged hyperparameters for algorithm {algo!r}; known: {', '.join(known)}")
    return path


def read_hyperparams_file(path: str | os.PathLike) -> dict[str, dict[str, Any]]:
    """Load an rl-zoo3 YAML file: ``{env_id: {key: value}}``, with clear errors when it is malformed."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise ValueError(f"malformed YAML in {path}: {err}") from err
    if not isinstance(data, dict) or not all(isinstance(v, dict) for v in data.values()):
        raise ValueError(
            f"malformed hyperparameter file {path}: expected a mapping of env id -> mapping of settings"
        )
    for env_id, entry in data.items():
        if "n_timesteps" not in entry:
            raise ValueError(f"malformed hyperparameter file {path}: entry {env_id!r} has no n_timesteps")
    return data


def load_hyperparams(algo: str, env_id: str, path: str | os.PathLike | None = None) -> dict[str, Any]:
    """The (unprocessed) entry for ``env_id`` in ``path`` (default: our packaged file for ``algo``).

    Lookup is rl-zoo3's: the env id, else ``default``.
    """
    path = Path(path) if path is not None else hyperparams_path(algo)
    data = read_hyperparams_file(path)
    if env_id in data:
        return copy.deepcopy(data[env_id])
    if "default" in data:
        return copy.deepcopy(data["default"])
    raise ValueError(f"no hyperparameters for {algo} on {env_id!r} in {path}; entries: {', '.join(data)}")

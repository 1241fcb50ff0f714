"""The :class:`Demonstrations` container (public API: :mod:`sb3_rirl.demos`)."""

from __future__ import annotations

import contextlib
import json
import os
import warnings
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from sb3_rirl.common.utils import Observations, map_obs
from sb3_rirl.demos import fileformat
from sb3_rirl.demos.spaces import data_mismatches, describe_space, space_mismatches
from sb3_rirl.demos.windows import Windows, sample_windows

_NUMERIC_KINDS = "biuf"  # bool, signed / unsigned integer, float
_IMITATION_HINT = (
    "the imitation library is needed for this; it is not a dependency of sb3-rirl (its pins conflict with "
    "current SB3): install it with `pip install --no-deps imitation`"
)


def _as_numeric(value: Any, name: str) -> np.ndarray:
    arr = np.asarray(value)
    if arr.dtype.kind not in _NUMERIC_KINDS:
        raise ValueError(f"{name} must be a numeric (bool, integer or float) array, got dtype {arr.dtype}")
    if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        raise ValueError(f"{name} has a non-finite value {arr[bad]} at index {bad}")
    arr = np.array(arr, copy=True)
    arr.setflags(write=False)
    return arr


def _as_observations(value: Any, name: str) -> Observations:
    if isinstance(value, Mapping):
        if not value:
            raise ValueError(f"{name} is an empty dict")
        out = {}
        for key, arr in value.items():
            if not isinstance(key, str):
                raise ValueError(f"{name} keys must be strings, got {key!r}")
            if isinstance(arr, Mapping):
                raise NotImplementedError(
                    f"{name}[{key!r}] is a nested dict: only flat Dict observations are supported"
                )
            out[key] = _as_numeric(arr, f"{name}[{key!r}]")
        return out
    return _as_numeric(value, name)


def _obs_items(obs: Observations, name: str) -> list[tuple[str, np.ndarray]]:
    """``(label, array)`` pairs, dict keys in sorted order."""
    return [(f"{name}[{k!r}]", obs[k]) for k in sorted(obs)] if isinstance(obs, dict) else [(name, obs)]


def _check_rows(obs: Observations, rows: int, name: str, per: str) -> None:
    for label, arr in _obs_items(obs, name):
        if arr.ndim == 0 or arr.shape[0] != rows:
            raise ValueError(f"{label} must have {rows} rows (one per {per}), got shape {arr.shape}")


@contextlib.contextmanager
def _description_errors(attr: str) -> Iterator[None]:
    """A malformed space description in the metadata is a ValueError naming it."""
    try:
        yield
    except (
        KeyError,
        TypeError,
        AttributeError,
        ValueError,
    ) as exc:  # the checks themselves only return lists
        raise ValueError(
            f"metadata {attr!r} is not a valid space description ({type(exc).__name__}: {exc})"
        ) from exc


def _env_spec(env: Any) -> Any:
    """The EnvSpec of a gymnasium Env or of an SB3 VecEnv's sub-envs (``None`` when unknown)."""
    spec = getattr(env, "spec", None)
    if spec is None and hasattr(env, "get_attr"):
        try:
            spec = env.get_attr("spec", [0])[0]
        except (AttributeError, IndexError):
            spec = None
    return spec if hasattr(spec, "id") else None


class Demonstrations:
    """Whole expert episodes, steps concatenated, validated on construction (arrays are read-only copies).

    :param observations: ``(N, *obs_shape)`` array, or a dict of such arrays for Dict observation spaces.
    :param actions: ``(N, *act_shape)`` array (integers for Discrete / MultiDiscrete actions).
    :param rewards: ``(N,)`` env rewards (stored as float32).
    :param episode_lengths: ``(E,)`` positive integers summing to ``N``.
    :param final_observations: ``(E, *obs_shape)``: the observation after each episode's last action.
    :param infos: per-episode numeric arrays ``(E,)``; ``return`` and ``length`` are added when absent.
    :param metadata: JSON-serialisable dict. When it holds ``observation_space`` / ``action_space``
        descriptions (see :func:`describe_space`), the arrays are checked against them.
    """

    def __init__(
        self,
        observations: Observations,
        actions: np.ndarray,
        rewards: np.ndarray,
        episode_lengths: np.ndarray | Sequence[int],
        final_observations: Observations,
        infos: Mapping[str, np.ndarray] | None = None,
        metadata: Mapping[str, Any] | None = None,
    ) -> None:
        lengths = np.asarray(episode_lengths)
        if lengths.size == 0:
            raise ValueError("a dataset needs at least one episode (episode_lengths is empty)")
        if lengths.ndim != 1 or lengths.dtype.kind not in "iu":
            raise ValueError(
                f"episode_lengths must be a 1-D integer array, got shape {lengths.shape} dtype {lengths.dtype}"
            )
        if np.any(lengths <= 0):
            raise ValueError(
                f"episode_lengths must be positive, episode {int(np.argmax(lengths <= 0))} has length {lengths.min()}"
            )
        self.episode_lengths = _as_numeric(lengths.astype(np.int64), "episode_lengths")
        n_steps, n_eps = int(lengths.sum()), int(lengths.size)

        self.observations = _as_observations(observations, "observations")
        self.final_observations = _as_observations(final_observations, "final_observations")
        _check_rows(self.observations, n_steps, "observations", "step")
        _check_rows(self.final_observations, n_eps, "final_observations", "episode")
        if isinstance(self.observations, dict) != isinstance(self.final_observations, dict) or (
            isinstance(self.observations, dict) and set(self.observations) != set(self.final_observations)
        ):
            raise ValueError(
                "final_observations must have the same structure (array or dict keys) as observations"
            )
        for (label, obs), (_, fin) in zip(
            _obs_items(self.observations, "observations"),
            _obs_items(self.final_observations, "final_observations"),
            strict=True,
        ):
            if obs.shape[1:] != fin.shape[1:] or obs.dtype != fin.dtype:
                raise ValueError(
                    f"final {label} must match the step observations: shape {fin.shape[1:]} dtype {fin.dtype} vs "
                    f"shape {obs.shape[1:]} dtype {obs.dtype}"
                )

        self.actions = _as_numeric(actions, "actions")
        if self.actions.ndim == 0 or self.actions.shape[0] != n_steps:
            raise ValueError(
                f"actions must have {n_steps} rows (sum of episode_lengths), got shape {self.actions.shape}"
            )
        rewards = _as_numeric(rewards, "rewards")
        if rewards.shape != (n_steps,):
            raise ValueError(f"rewards must have shape ({n_steps},), got {rewards.shape}")
        self.rewards = _as_numeric(rewards.astype(np.float32), "rewards")

        self.infos = self._build_infos(infos, n_eps)
        self.metadata = self._build_metadata(metadata)
        problems = []
        for attr, checks in (
            (
                "observation_space",
                (("observations", self.observations), ("final_observations", self.final_observations)),
            ),
            ("action_space", (("actions", self.actions),)),
        ):
            if attr in self.metadata:
                with _description_errors(attr):
                    for label, data in checks:
                        problems += data_mismatches(data, self.metadata[attr], label)
        if problems:
            raise ValueError("data do not match the spaces in the metadata: " + "; ".join(problems))

        ends = np.cumsum(self.episode_lengths)
        self._episode_ends = ends
        self._episode_begins = ends - self.episode_lengths
        starts = np.zeros(n_steps, dtype=bool)
        starts[self._episode_begins] = True
        starts.setflags(write=False)
        self.episode_starts = starts

    def _build_infos(self, infos: Mapping[str, np.ndarray] | None, n_eps: int) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {}
        for key, value in (infos or {}).items():
            arr = _as_numeric(value, f"infos[{key!r}]")
            if arr.shape != (n_eps,):
                raise ValueError(
                    f"infos[{key!r}] must have shape ({n_eps},) (one value per episode), got {arr.shape}"
                )
            out[str(key)] = arr
        if "length" in out and not np.array_equal(out["length"], self.episode_lengths):
            raise ValueError("infos['length'] disagrees with episode_lengths")
        if "length" not in out:
            out["length"] = self.episode_lengths
        if "return" not in out:
            bounds = np.concatenate([[0], np.cumsum(self.episode_lengths)[:-1]])
            out["return"] = _as_numeric(
                np.add.reduceat(self.rewards.astype(np.float64), bounds), "infos['return']"
            )
        return out

    @staticmethod
    def _build_metadata(metadata: Mapping[str, Any] | None) -> dict[str, Any]:
        meta = dict(metadata or {})
        try:
            return json.loads(json.dumps(meta, allow_nan=False))
        except (TypeError, ValueError) as exc:
            raise ValueError(
                f"metadata must be JSON-serialisable (use sb3_rirl.demos.spaces.to_jsonable): {exc}"
            ) from exc

    # ------------------------------------------------------------------ basic views
    def __len__(self) -> int:
        return int(self.rewards.shape[0])

    @property
    def n_episodes(self) -> int:
        return int(self.episode_lengths.shape[0])

    @property
    def episode_slices(self) -> list[slice]:
        """``observations[d.episode_slices[e]]`` are episode ``e``'s steps."""
        return [slice(int(b), int(e)) for b, e in zip(self._episode_begins, self._episode_ends, strict=True)]

    @property
    def episode_index(self) -> np.ndarray:
        """``(N,)`` episode number of every step."""
        return np.repeat(np.arange(self.n_episodes), self.episode_lengths)

    @property
    def dones(self) -> np.ndarray:
        """``(N,)`` bool, True at the last step of every episode."""
        out = np.zeros(len(self), dtype=bool)
        out[self._episode_ends - 1] = True
        return out

    @property
    def obs_shape(self) -> tuple[int, ...] | dict[str, tuple[int, ...]]:
        if isinstance(self.observations, dict):
            return {k: v.shape[1:] for k, v in self.observations.items()}
        return self.observations.shape[1:]

    @property
    def act_shape(self) -> tuple[int, ...]:
        return self.actions.shape[1:]

    def __repr__(self) -> str:
        env = self.metadata.get("env_id")
        return f"Demonstrations(env_id={env!r}, episodes={self.n_episodes}, steps={len(self)})"

    def __eq__(self, other: object) -> bool:
        """Equal arrays (values, dtypes, shapes), infos and metadata."""
        if not isinstance(other, Demonstrations):
            return NotImplemented
        (mine, meta), (theirs, other_meta) = self.to_arrays_and_metadata(), other.to_arrays_and_metadata()
        return (
            meta == other_meta
            and mine.keys() == theirs.keys()
            and all(mine[k].dtype == theirs[k].dtype and np.array_equal(mine[k], theirs[k]) for k in mine)
        )

    __hash__ = None  # type: ignore[assignment]

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Unpickling: numpy does not keep the read-only flag, so set it again."""
        self.__dict__.update(state)
        for value in state.values():
            for arr in value.values() if isinstance(value, dict) else [value]:
                if isinstance(arr, np.ndarray):
                    arr.setflags(write=False)

    # ------------------------------------------------------------------ learner access
    def transitions(self) -> tuple[Observations, np.ndarray]:
        """Flat ``(observations, actions)`` of all steps (read-only arrays)."""
        return self.observations, self.actions

    def transitions_with_next(self) -> tuple[Observations, np.ndarray, Observations, np.ndarray]:
        """``(obs, actions, next_obs, dones)``; ``next_obs`` of an episode's last step is its final observation."""
        nxt_index = np.arange(1, len(self) + 1)
        dones = self.dones

        def shift(obs: np.ndarray, fin: np.ndarray) -> np.ndarray:
            nxt = obs[np.minimum(nxt_index, len(self) - 1)].copy()
            nxt[dones] = fin
            return nxt

        if isinstance(self.observations, dict):
            assert isinstance(self.final_observations, dict)
            nxt: Observations = {
                k: shift(v, self.final_observations[k]) for k, v in self.observations.items()
            }
        else:
            assert isinstance(self.final_observations, np.ndarray)
            nxt = shift(self.observations, self.final_observations)
        return self.observations, self.actions, nxt, dones

    def sample_windows(self, n: int, length: int, rng: np.random.Generator) -> Windows:
        """Where :meth:`windows` cuts its windows: a :class:`~sb3_rirl.demos.windows.Windows` of the 1-D
        step layout (the same draws from ``rng``)."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise ValueError(f"n must be a non-negative integer, got {n!r}")
        if isinstance(length, bool) or not isinstance(length, (int, np.integer)) or length < 1:
            raise ValueError(f"length must be a positive integer, got {length!r}")
        if not isinstance(rng, np.random.Generator):
            raise TypeError(
                f"rng must be a numpy.random.Generator (np.random.default_rng(seed)), got {type(rng).__name__}"
            )
        return sample_windows(self.episode_starts, int(n), int(length), rng)

    def windows(
        self, n: int, length: int, rng: np.random.Generator
    ) -> tuple[Observations, np.ndarray, np.ndarray]:
        """``n`` random windows of ``length`` consecutive steps, each inside one episode.

        Sampled by :func:`sb3_rirl.demos.windows.sample_windows`: each window's first step is uniform over
        all ``len(self)`` steps (so episodes are weighted by their length), with replacement; a window runs
        to ``length`` steps or to its episode's end, whichever is first; positions past the end are zero
        and ``mask`` is False there (``mask[:, 0]`` is always True). Returns ``(obs (n, L, *obs_shape), actions (n, L, *act_shape), mask (n, L) bool)``;
        for Dict observations ``obs`` is a dict of such arrays.
        """
        windows = self.sample_windows(n, length, rng)
        obs = windows.take_obs(self.observations, zero_padding=True)
        return obs, windows.take(self.actions, zero_padding=True), windows.mask

    def episode(self, e: int) -> dict[str, Any]:
        """Episode ``e`` as a dict: ``observations``, ``actions``, ``rewards``, ``final_observation``, ``infos``."""
        if not -self.n_episodes <= e < self.n_episodes:
            raise IndexError(f"episode {e} out of range for {self.n_episodes} episodes")
        e = e % self.n_episodes
        sl = self.episode_slices[e]
        return {
            "observations": map_obs(self.observations, lambda a: a[sl]),
            "actions": self.actions[sl],
            "rewards": self.rewards[sl],
            "final_observation": map_obs(self.final_observations, lambda a: a[e]),
            "infos": {k: v[e].item() for k, v in self.infos.items()},
        }

    # ------------------------------------------------------------------ summaries and checks
    def summary(self) -> dict[str, Any]:
        """Plain-Python summary: episodes, steps, success_rate (None without success info), step and return
        statistics, and the mean of every other per-episode info (``mean_<key>``)."""
        lengths = self.episode_lengths.astype(np.float64)
        returns = self.infos["return"].astype(np.float64)
        out: dict[str, Any] = {
            "env_id": self.metadata.get("env_id"),
            "expert": self.metadata.get("expert"),
            "episodes": self.n_episodes,
            "steps": len(self),
            "success_rate": float(np.mean(self.infos["success"])) if "success" in self.infos else None,
            "mean_steps": float(lengths.mean()),
            "median_steps": float(np.median(lengths)),
            "p95_steps": float(np.percentile(lengths, 95)),
            "min_steps": int(lengths.min()),
            "max_steps": int(lengths.max()),
            "mean_return": float(returns.mean()),
            "std_return": float(returns.std()),
            "min_return": float(returns.min()),
            "max_return": float(returns.max()),
        }
        for key, value in sorted(self.infos.items()):
            if key not in ("return", "length", "success"):
                out[f"mean_{key}"] = float(np.mean(value.astype(np.float64)))
        return out

    def check_compatible(self, env: gym.Env | VecEnv) -> None:
        """Raise ``ValueError`` naming every mismatch between this dataset and ``env``'s spaces.

        Compares the recorded spaces in the metadata (type, shape, dtype, bounds, n / nvec) with the env's,
        and checks the stored observations and actions themselves against the env's spaces.
        """
        problems = []
        for attr, data in (("observation_space", self.observations), ("action_space", self.actions)):
            space = getattr(env, attr, None)
            if not isinstance(space, gym.spaces.Space):
                raise TypeError(
                    f"check_compatible needs a gymnasium Env or SB3 VecEnv, {type(env).__name__} has no {attr}"
                )
            desc = describe_space(space)
            with _description_errors(attr):
                found = space_mismatches(self.metadata[attr], desc, attr) if attr in self.metadata else []
            # The data are checked too (datasets without metadata, or data outside the env's bounds).
            problems += found or data_mismatches(
                data, desc, "observations" if attr == "observation_space" else "actions"
            )
        env_name = self.metadata.get("env_id")
        if problems:
            raise ValueError(
                f"demonstrations (env_id={env_name!r}) are not compatible with this env: "
                + "; ".join(problems)
            )
        spec = _env_spec(env)
        if env_name and spec is not None and spec.id != env_name:
            warnings.warn(
                f"demonstrations recorded on {env_name!r} are used on {spec.id!r}: the spaces match, but the "
                "expert's behaviour may not fit this env",
                UserWarning,
                stacklevel=2,
            )

    # ------------------------------------------------------------------ persistence
    def to_arrays_and_metadata(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """The flat named arrays (the ``.npz`` layout) and the metadata."""
        arrays: dict[str, np.ndarray] = {}
        for name, obs in (
            ("observations", self.observations),
            ("final_observations", self.final_observations),
        ):
            if isinstance(obs, dict):
                arrays.update({f"{name}.{k}": v for k, v in obs.items()})
            else:
                arrays[name] = obs
        arrays.update(actions=self.actions, rewards=self.rewards, episode_lengths=self.episode_lengths)
        arrays.update({f"info.{k}": v for k, v in self.infos.items()})
        return arrays, self.metadata

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write one compressed ``.npz`` (arrays + JSON metadata) at exactly ``path``, atomically."""
        obs_keys = sorted(self.observations) if isinstance(self.observations, dict) else None
        fileformat.save_npz(
            path, self.to_arrays_and_metadata()[0], self.metadata, obs_keys, sorted(self.infos)
        )

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Demonstrations:
        """Load a file written by :meth:`save` (``allow_pickle=False``), validating everything.

        Raises ``FileNotFoundError`` for a missing file and ``ValueError`` naming the problem for a corrupt
        or truncated archive, missing arrays, wrong dtypes or shapes, non-finite values or inconsistent
        episode lengths.
        """
        content = fileformat.load_npz(path)
        try:
            return cls(**content)
        except (ValueError, TypeError, NotImplementedError) as exc:
            raise ValueError(f"{os.fspath(path)}: invalid demonstrations: {exc}") from exc

    # ------------------------------------------------------------------ imitation interop
    def to_imitation(self) -> list[Any]:
        """One ``imitation.data.types.TrajectoryWithRew`` per episode (``obs`` has T+1 entries, the last being
        the final observation; ``terminal`` from the per-episode ``terminated`` info, True when absent)."""
        types = _imitation_types()
        terminated = self.infos.get("terminated")
        out = []
        for e, sl in enumerate(self.episode_slices):
            if isinstance(self.observations, dict):
                assert isinstance(self.final_observations, dict)
                obs: Any = types.DictObs(
                    {
                        k: np.concatenate([v[sl], self.final_observations[k][e : e + 1]])
                        for k, v in self.observations.items()
                    }
                )
            else:
                assert isinstance(self.final_observations, np.ndarray)
                obs = np.concatenate([self.observations[sl], self.final_observations[e : e + 1]])
            out.append(
                types.TrajectoryWithRew(
                    obs=obs,
                    acts=np.array(self.actions[sl]),
                    infos=None,
                    terminal=bool(terminated[e]) if terminated is not None else True,
                    rews=np.array(self.rewards[sl]),
                )
            )
        return out

    @classmethod
    def from_imitation(
        cls, trajectories: Sequence[Any], metadata: Mapping[str, Any] | None = None
    ) -> Demonstrations:
        """Build a dataset from ``imitation`` trajectories (``Trajectory`` gets zero rewards; ``terminal`` is
        kept as the ``terminated`` info, its negation as ``truncated``)."""
        types = _imitation_types()
        if len(trajectories) == 0:
            raise ValueError("from_imitation needs at least one trajectory")
        obs_parts: list[Observations] = []
        fin_parts: list[Observations] = []
        acts, rews, lengths, terminal = [], [], [], []
        for i, traj in enumerate(trajectories):
            if not isinstance(traj, types.Trajectory):
                raise TypeError(f"trajectory {i} is a {type(traj).__name__}, not an imitation Trajectory")
            obs = traj.obs
            if isinstance(obs, types.DictObs):
                d = {k: obs.get(k) for k in obs.keys()}
                obs_parts.append({k: v[:-1] for k, v in d.items()})
                fin_parts.append({k: v[-1:] for k, v in d.items()})
            else:
                obs_parts.append(np.asarray(obs)[:-1])
                fin_parts.append(np.asarray(obs)[-1:])
            acts.append(np.asarray(traj.acts))
            rews.append(np.asarray(getattr(traj, "rews", np.zeros(len(traj.acts))), dtype=np.float32))
            lengths.append(len(traj.acts))
            terminal.append(bool(traj.terminal))

        def cat(parts: list[Any]) -> Observations:
            if isinstance(parts[0], dict):
                return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
            return np.concatenate(parts)

        terminated = np.array(terminal)
        return cls(
            observations=cat(obs_parts),
            actions=np.concatenate(acts),
            rewards=np.concatenate(rews),
            episode_lengths=np.array(lengths, dtype=np.int64),
            final_observations=cat(fin_parts),
            infos={"terminated": terminated, "truncated": ~terminated},
            metadata=metadata,
        )


def _imitation_types() -> Any:
    try:
        from imitation.data import types
    except ImportError as exc:
        raise ImportError(_IMITATION_HINT) from exc
    return types


__all__ = ["Demonstrations", "Observations"]

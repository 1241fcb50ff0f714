"""Store evaluation: per-episode metrics of a model (or the scripted expert) and their summary.

Seeds: test episode ``i`` resets its environment with ``seed + i``, for the model and for the expert, so
both face the same stores. The model's action sampling (stochastic mode) draws from one stream seeded with
``seed`` (SB3's ``set_random_seed``), so results repeat exactly for the same ``seed`` and ``n_envs``.
Recurrent models get their LSTM state and ``episode_start`` threaded exactly as in SB3's
``evaluate_policy``: ``episode_start`` is True on an episode's first step, the state is carried otherwise.

Per episode: return (sum of environment rewards), steps (episode length; an unfinished episode counts with
its length at the step limit), finished (``info["is_success"]``), tags read / total, unscanned %,
collisions, the expert's steps on the same seed and efficiency ``expert_steps / max(steps, expert_steps)``
for a finished episode and 0 for an unfinished one (it did not do the job; :func:`efficiency`).
Non-store environments have no tag keys: those columns and efficiency are NaN, finished is False.

Generic per-episode extras: ``terminated`` (the episode ended by termination, not truncation) and every
numeric scalar ``info`` key of the last step that is not one of the above (e.g. the racetrack's ``crashed``,
``distance``, ``on_road``, ``speed``), kept in ``EpisodeMetrics.info`` and written as ``info.<key>`` CSV
columns. :func:`summarize` adds ``mean_<key>`` for each, ``success_rate`` and, for an env that reports
``crashed``, ``crash_rate`` (crashed at the end, or terminated without ``is_success``, e.g. off the road).
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import json
import math
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.utils import set_random_seed

MODES = ("stochastic", "deterministic")
INFO_PREFIX = "info."
# info keys with their own columns, or not a per-episode quantity
_OWN_INFO_KEYS = frozenset(
    {"is_success", "tags_read", "tags_total", "unscanned_fraction", "collisions", "TimeLimit.truncated"}
)


@dataclass(frozen=True)
class EpisodeMetrics:
    """One test episode."""

    mode: str
    episode: int
    seed: int
    episode_return: float
    steps: int
    finished: bool
    tags_read: float
    tags_total: float
    unscanned_pct: float
    collisions: float
    expert_steps: float = math.nan
    efficiency: float = math.nan
    terminated: bool = False
    info: dict[str, float] = field(default_factory=dict)

    def row(self) -> dict[str, Any]:
        """Flat CSV row: the fields, with ``info`` spread as ``info.<key>`` columns."""
        d = asdict(self)
        extras = d.pop("info")
        return {**d, **{INFO_PREFIX + k: v for k, v in extras.items()}}

    @classmethod
    def from_row(cls, row: dict[str, Any]) -> EpisodeMetrics:
        """Inverse of :meth:`row` (numbers parsed or not; missing new columns take their defaults)."""
        values = {k: row[k] for k in cls.__dataclass_fields__ if k in row and k != "info"}
        for k in ("episode", "seed", "steps"):
            values[k] = int(values[k])
        for k in ("finished", "terminated"):
            if k in values:
                values[k] = values[k] in (True, "True", 1, 1.0)
        extras = {
            k[len(INFO_PREFIX) :]: float(v)
            for k, v in row.items()
            if k.startswith(INFO_PREFIX) and v not in ("", None)
        }
        return cls(**values, info=extras)


def episode_info(info: dict[str, Any]) -> dict[str, float]:
    """The numeric scalar ``info`` entries of an episode's last step (bools as 0/1), own columns excluded."""
    extras = {}
    for key, value in info.items():
        if key in _OWN_INFO_KEYS or not isinstance(key, str):
            continue
        arr = np.asarray(value) if isinstance(value, (bool, int, float, np.generic, np.ndarray)) else None
        if arr is not None and arr.ndim == 0 and (arr.dtype.kind in "biuf"):
            extras[key] = float(arr)
    return extras


def _info_float(info: dict[str, Any], key: str) -> float:
    value = info.get(key)
    return math.nan if value is None else float(np.asarray(value, dtype=float).sum())


def _episode_metrics(
    mode: str,
    episode: int,
    seed: int,
    ret: float,
    steps: int,
    info: dict[str, Any],
    terminated: bool = False,
) -> EpisodeMetrics:
    unscanned = _info_float(info, "unscanned_fraction")
    finished = info.get("is_success")
    if finished is None:
        finished = unscanned == 0.0
    return EpisodeMetrics(
        mode=mode,
        episode=episode,
        seed=seed,
        episode_return=float(ret),
        steps=int(steps),
        finished=bool(finished),
        tags_read=_info_float(info, "tags_read"),
        tags_total=_info_float(info, "tags_total"),
        unscanned_pct=100.0 * unscanned,
        collisions=_info_float(info, "collisions"),
        terminated=bool(terminated),
        info=episode_info(info),
    )


def _stack(observations: Sequence[Any]) -> Any:
    if isinstance(observations[0], dict):
        return {k: np.stack([o[k] for o in observations]) for k in observations[0]}
    return np.stack(observations)


def make_env_fn(
    env_id: str, env_kwargs: dict[str, Any] | None = None, render_mode: str | None = None
) -> Callable[[], gym.Env]:
    """A constructor of single ``env_id`` environments (clear error for unknown ids)."""
    from sb3_rirl.experiments import zoo

    zoo.register_envs()
    if env_id not in gym.registry:
        raise ValueError(f"unknown environment id {env_id!r} (not in the gymnasium registry)")
    from sb3_rirl.envs import make_env

    kwargs = dict(env_kwargs or {})
    return lambda: make_env(env_id, render_mode, **kwargs)


@contextlib.contextmanager
def sde_noise_kept(model: Any) -> Iterator[None]:
    """Leave a gSDE policy's exploration matrices as they were (an evaluation during training must not
    change the noise of the rollout it interrupts)."""
    dist = getattr(getattr(model, "policy", None), "action_dist", None)
    saved = {k: getattr(dist, k) for k in ("exploration_mat", "exploration_matrices") if hasattr(dist, k)}
    try:
        yield
    finally:
        for key, value in saved.items():
            setattr(dist, key, value)


def sde_noise(model: Any, n_envs: int, step: int, deterministic: bool) -> None:
    """A gSDE policy's exploration matrix for stochastic actions: drawn at step 0 and every
    ``sde_sample_freq`` steps (never, for ``sde_sample_freq <= 0``, after step 0), as SB3 does in training."""
    if deterministic or not getattr(model, "use_sde", False):
        return
    freq = int(getattr(model, "sde_sample_freq", -1))
    if step == 0 or (freq > 0 and step % freq == 0):
        model.policy.reset_noise(n_envs)


def evaluate_model(
    model: BaseAlgorithm,
    env_id: str,
    n_episodes: int,
    seed: int = 0,
    deterministic: bool = False,
    n_envs: int = 8,
    env_kwargs: dict[str, Any] | None = None,
    normalize_obs: Callable[[Any], Any] | None = None,
    progress: bool = False,
) -> list[EpisodeMetrics]:
    """Run episodes ``seed .. seed + n_episodes - 1`` of ``model`` on ``n_envs`` envs stepped side by side.

    Stochastic actions of a gSDE policy (``use_sde``) draw their exploration matrix from ``seed`` and redraw
    it every ``sde_sample_freq`` steps, as in training, rather than keep whatever matrix the model last had.
    """
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be >= 1, got {n_episodes}")
    with sde_noise_kept(model):
        make = make_env_fn(env_id, env_kwargs)
        set_random_seed(seed)
        n_envs = min(n_envs, n_episodes)
        sde_noise(model, n_envs, 0, deterministic)
        envs = [make() for _ in range(n_envs)]
        mode = "deterministic" if deterministic else "stochastic"
        slot_episode = list(range(n_envs))
        observations = [env.reset(seed=seed + i)[0] for i, env in enumerate(envs)]
        returns, lengths = np.zeros(n_envs), np.zeros(n_envs, dtype=int)
        active = np.ones(n_envs, dtype=bool)
        episode_start = np.ones(n_envs, dtype=bool)
        state = None
        next_episode, step = n_envs, 0
        results: dict[int, EpisodeMetrics] = {}
        bar = _progress(n_episodes, f"evaluate {mode}") if progress else None
        while active.any():
            obs = _stack(observations)
            if normalize_obs is not None:
                obs = normalize_obs(obs)
            actions, state = model.predict(
                obs, state=state, episode_start=episode_start, deterministic=deterministic
            )
            episode_start = np.zeros(n_envs, dtype=bool)
            step += 1
            sde_noise(model, n_envs, step, deterministic)
            for j in np.flatnonzero(active):
                obs_j, reward, terminated, truncated, info = envs[j].step(actions[j])
                returns[j] += float(reward)
                lengths[j] += 1
                observations[j] = obs_j
                if terminated or truncated:
                    ep = slot_episode[j]
                    results[ep] = _episode_metrics(
                        mode, ep, seed + ep, returns[j], lengths[j], info, bool(terminated)
                    )
                    if bar is not None:
                        bar.update(1)
                    episode_start[j] = True
                    returns[j], lengths[j] = 0.0, 0
                    if next_episode < n_episodes:
                        slot_episode[j] = next_episode
                        observations[j] = envs[j].reset(seed=seed + next_episode)[0]
                        next_episode += 1
                    else:
                        active[j] = False
        if bar is not None:
            bar.close()
        for env in envs:
            env.close()
        return [results[i] for i in range(n_episodes)]


def evaluate_expert(
    env_id: str,
    n_episodes: int,
    seed: int = 0,
    env_kwargs: dict[str, Any] | None = None,
    progress: bool = False,
) -> list[EpisodeMetrics]:
    """The registered expert of ``env_id`` on episodes ``seed .. seed + n_episodes - 1`` (mode ``expert``)."""
    from sb3_rirl.experts import get_expert

    factory = get_expert(env_id)
    if factory is None:
        raise ValueError(f"no expert registered for {env_id!r}")
    make = make_env_fn(env_id, env_kwargs)
    env = make()
    results = []
    bar = _progress(n_episodes, "evaluate expert") if progress else None
    for i in range(n_episodes):
        obs, _ = env.reset(seed=seed + i)
        expert = factory(env, seed=seed + i)
        state, episode_start = None, np.ones(1, dtype=bool)
        info: dict[str, Any]
        ret, steps, done, info = 0.0, 0, False, {}
        while not done:
            action, state = expert.predict(obs, state=state, episode_start=episode_start, deterministic=True)
            episode_start = np.zeros(1, dtype=bool)
            obs, reward, terminated, truncated, info = env.step(action)
            ret += float(reward)
            steps += 1
            done = terminated or truncated
        metrics = _episode_metrics("expert", i, seed + i, ret, steps, info, bool(terminated))
        results.append(_with_efficiency(metrics, metrics.steps))
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    env.close()
    return results


def efficiency(steps: float, expert_steps: float, finished: bool, is_store: bool = True) -> float:
    """``expert_steps / max(steps, expert_steps)`` for a finished episode, 0 for an unfinished one.

    NaN without an expert reference or outside the store (no notion of finishing).
    """
    if math.isnan(expert_steps) or not is_store:
        return math.nan
    return expert_steps / max(steps, expert_steps) if finished else 0.0


def _with_efficiency(metrics: EpisodeMetrics, expert_steps: float) -> EpisodeMetrics:
    eff = efficiency(metrics.steps, expert_steps, metrics.finished, not math.isnan(metrics.tags_total))
    return dataclasses.replace(metrics, expert_steps=float(expert_steps), efficiency=float(eff))


def add_expert_reference(
    episodes: Sequence[EpisodeMetrics], expert: Sequence[EpisodeMetrics]
) -> list[EpisodeMetrics]:
    """Fill ``expert_steps`` and ``efficiency`` of ``episodes`` from the expert's run on the same seeds."""
    by_seed = {e.seed: e.steps for e in expert}
    return [_with_efficiency(m, by_seed.get(m.seed, math.nan)) for m in episodes]


def summarize(episodes: Sequence[EpisodeMetrics]) -> dict[str, float]:
    """Summary of one mode's episodes.

    full_scan_rate: fraction of episodes that read every tag; worst/mean_unscanned_pct; median/p95_steps over
    all episodes (unfinished ones at their length); median_steps_finished over finished ones;
    collisions_per_1000_steps = 1000 * total collisions / total steps; efficiency_vs_expert: mean of
    ``expert_steps / max(steps, expert_steps)``; mean/std return. Generic: success_rate (``is_success``),
    mean_<key> of every ``info`` extra, crash_rate where the env reports ``crashed``.
    """
    if not episodes:
        raise ValueError("no episodes to summarize")
    steps = np.array([e.steps for e in episodes], dtype=float)
    finished = np.array([e.finished for e in episodes])
    unscanned = np.array([e.unscanned_pct for e in episodes])
    collisions = np.array([e.collisions for e in episodes])
    returns = np.array([e.episode_return for e in episodes])
    efficiency = np.array([e.efficiency for e in episodes])

    def nan_or(fn: Callable[[np.ndarray], Any], values: np.ndarray) -> float:
        values = values[~np.isnan(values)]
        return float(fn(values)) if values.size else math.nan

    return {
        "n_episodes": len(episodes),
        "full_scan_rate": float(finished.mean()),
        "worst_unscanned_pct": nan_or(np.max, unscanned),
        "mean_unscanned_pct": nan_or(np.mean, unscanned),
        "median_steps": float(np.median(steps)),
        "p95_steps": float(np.percentile(steps, 95)),
        "median_steps_finished": float(np.median(steps[finished])) if finished.any() else math.nan,
        "collisions_per_1000_steps": 1000.0 * nan_or(np.sum, collisions) / float(steps.sum()),
        "efficiency_vs_expert": nan_or(np.mean, efficiency),
        "mean_return": float(returns.mean()),
        "std_return": float(returns.std()),
        **_generic_summary(episodes, finished),
    }


def _generic_summary(episodes: Sequence[EpisodeMetrics], finished: np.ndarray) -> dict[str, float]:
    keys = sorted({k for e in episodes for k in e.info})
    out = {"success_rate": float(finished.mean())}
    for key in keys:
        values = np.array([e.info.get(key, math.nan) for e in episodes], dtype=float)
        values = values[~np.isnan(values)]
        out[f"mean_{key}"] = float(values.mean()) if values.size else math.nan
    if "crashed" in keys:
        failed = [e.info.get("crashed", 0.0) > 0 or (e.terminated and not e.finished) for e in episodes]
        out["crash_rate"] = float(np.mean(failed))
    return out


def evaluate(
    model: BaseAlgorithm | None,
    env_id: str,
    n_episodes: int = 200,
    seed: int = 0,
    modes: Sequence[str] = MODES,
    n_envs: int = 8,
    env_kwargs: dict[str, Any] | None = None,
    normalize_obs: Callable[[Any], Any] | None = None,
    with_expert: bool = True,
    progress: bool = False,
) -> tuple[list[EpisodeMetrics], dict[str, dict[str, float]]]:
    """Evaluate ``model`` in each mode (``model=None``: the expert alone), against the expert on the same seeds.

    Returns all episodes (expert ones with mode ``expert``) and ``{mode: summary}``.
    """
    for mode in modes:
        if mode not in MODES:
            raise ValueError(f"unknown evaluation mode {mode!r}; known: {MODES}")
    from sb3_rirl.experts import get_expert

    expert: list[EpisodeMetrics] = []
    if (with_expert or model is None) and get_expert(env_id) is not None:
        expert = evaluate_expert(env_id, n_episodes, seed, env_kwargs, progress)
    elif model is None:
        raise ValueError(f"no expert registered for {env_id!r}")
    episodes: list[EpisodeMetrics] = []
    summaries: dict[str, dict[str, float]] = {}
    if model is not None:
        for mode in modes:
            run = evaluate_model(
                model,
                env_id,
                n_episodes,
                seed,
                mode == "deterministic",
                n_envs,
                env_kwargs,
                normalize_obs,
                progress,
            )
            run = add_expert_reference(run, expert) if expert else run
            episodes.extend(run)
            summaries[mode] = summarize(run)
    if expert:
        episodes.extend(expert)
        summaries["expert"] = summarize(expert)
    return episodes, summaries


def write_results(
    out: str | os.PathLike,
    episodes: Sequence[EpisodeMetrics],
    summaries: dict[str, Any],
    meta: dict[str, Any] | None = None,
) -> tuple[Path, Path]:
    """Write ``episodes.csv`` and ``summary.json`` under ``out``; returns their paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    csv_path, json_path = out / "episodes.csv", out / "summary.json"
    write_episodes_csv(csv_path, episodes)
    json_path.write_text(
        json.dumps({**(meta or {}), "summary": summaries}, indent=2, default=_json_default) + "\n"
    )
    return csv_path, json_path


def write_episodes_csv(
    path: str | os.PathLike, episodes: Sequence[EpisodeMetrics], extra: dict[str, Any] | None = None
) -> None:
    """Per-episode rows (``extra`` columns first, e.g. algo and seed in a comparison)."""
    write_episode_rows(path, [{**(extra or {}), **e.row()} for e in episodes], tuple(extra or {}))


def write_episode_rows(
    path: str | os.PathLike, rows: Sequence[dict[str, Any]], first: Sequence[str] = ()
) -> None:
    """Rows of :meth:`EpisodeMetrics.row` (plus the ``first`` columns, e.g. algo and train_seed) as a CSV:
    the metric columns, then every ``info.<key>`` column any row has (empty where a row lacks it)."""
    fields = [*first, *(k for k in EpisodeMetrics.__dataclass_fields__ if k != "info")]
    fields += sorted({k for r in rows for k in r if k.startswith(INFO_PREFIX)})
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields, restval="", extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)


def read_episodes_csv(path: str | os.PathLike) -> list[dict[str, Any]]:
    """Rows of an episodes CSV with numbers parsed (``finished`` as bool)."""
    rows = []
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            parsed: dict[str, Any] = {}
            for k, v in row.items():
                if k in ("finished", "terminated"):
                    parsed[k] = v == "True"
                else:
                    try:
                        parsed[k] = float(v)
                    except ValueError:
                        parsed[k] = v
            rows.append(parsed)
    return rows


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serialisable: {value!r}")


def _progress(total: int, desc: str):
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, leave=False)


# ------------------------------------------------------------------------------------------ model loading
def find_model(path: str | os.PathLike, env_id: str) -> Path:
    """``path`` if it is a file; in a folder ``<env_id>.zip`` (else ``best_model.zip``), or the one nested
    ``<env_id>.zip`` (a ``rirl compare`` run folder)."""
    path = Path(path)
    if path.is_file():
        return path
    if path.is_dir():
        for name in (f"{env_id}.zip", "best_model.zip", "model.zip"):
            if (path / name).is_file():
                return path / name
        nested = sorted(path.glob(f"**/{env_id}.zip"))  # e.g. a `rirl compare` run folder
        if len(nested) == 1:
            return nested[0]
        if nested:
            raise ValueError(f"several models under {path}: {', '.join(map(str, nested))}; name one")
    if Path(f"{path}.zip").is_file():
        return Path(f"{path}.zip")
    raise FileNotFoundError(
        f"no model at {path} (expected a .zip or an rl-zoo3 run folder with {env_id}.zip)"
    )


def infer_algo(model_path: Path) -> str | None:
    """The algorithm of an rl-zoo3 layout path ``<log>/<algo>/<env>_<n>/<file>.zip`` (``None`` if unknown)."""
    from sb3_rirl.algos import ALGOS as algos

    for parent in model_path.resolve().parents:
        if parent.name in algos:
            return parent.name
    return None


def load_model(
    path: str | os.PathLike, env_id: str, algo: str | None = None, device: str = "cpu"
) -> tuple[BaseAlgorithm, Callable[[Any], Any] | None]:
    """Load a saved model and, if one was saved with it, its ``VecNormalize`` observation normaliser.

    ``algo`` defaults to the one named in an rl-zoo3 path. The normaliser is looked up as rl-zoo3 saves it
    (``<run>/<env_id>/vecnormalize.pkl``) or next to the zip (``vecnormalize.pkl``).
    """
    from sb3_rirl.algos import ADVERSARIAL_ALGOS, get_algo

    model_path = find_model(path, env_id)
    algo = algo or infer_algo(model_path)
    if algo is None:
        raise ValueError(f"cannot tell the algorithm of {model_path}: pass --algo")
    entries = _zip_entries(model_path)
    if "data" not in entries:
        hint = (
            " (it looks like a demonstrations file: pass it as demonstrations=...)"
            if "actions.npy" in entries
            else ""
        )
        raise ValueError(f"{model_path} is not a model saved by Stable-Baselines3{hint}")
    has_disc = "discriminator.pth" in entries
    if has_disc != (algo in ADVERSARIAL_ALGOS):
        saved = (
            "an adversarial algorithm (RIRL, IADRL or GAIL: it has a discriminator)"
            if has_disc
            else "a plain one"
        )
        raise ValueError(
            f"{model_path} was saved by {saved}, but --algo {algo} was given: pass the algorithm it was trained with"
        )
    model = get_algo(algo).load(model_path, device=device)
    normalizer = None
    for stats in (model_path.parent / env_id / "vecnormalize.pkl", model_path.parent / "vecnormalize.pkl"):
        if stats.is_file():
            normalizer = load_obs_normalizer(stats, env_id)
            break
    return model, normalizer


def _zip_entries(path: Path) -> set[str]:
    import zipfile

    if not zipfile.is_zipfile(path):
        raise ValueError(f"{path} is not a model saved by Stable-Baselines3 (not a zip archive)")
    with zipfile.ZipFile(path) as archive:
        return set(archive.namelist())


def load_obs_normalizer(stats_path: str | os.PathLike, env_id: str) -> Callable[[Any], Any]:
    """``VecNormalize.normalize_obs`` with the statistics saved at ``stats_path`` (frozen)."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    vec = VecNormalize.load(str(stats_path), DummyVecEnv([make_env_fn(env_id)]))
    vec.training = False
    return vec.normalize_obs


# ---------------------------------------------------------------------------------------------- rendering
def record_frames(
    model: BaseAlgorithm | None,
    env_id: str,
    seed: int = 0,
    deterministic: bool = False,
    max_steps: int | None = None,
    env_kwargs: dict[str, Any] | None = None,
    normalize_obs: Callable[[Any], Any] | None = None,
    expert_name: str = "scripted",
) -> tuple[list[np.ndarray], EpisodeMetrics]:
    """``rgb_array`` frames of one episode (reset with ``seed``) of ``model``, or of the registered expert
    ``expert_name`` if ``None``."""
    env = make_env_fn(env_id, env_kwargs, render_mode="rgb_array")()
    obs, _ = env.reset(seed=seed)
    if model is None:
        from sb3_rirl.experts import get_expert

        factory = get_expert(env_id, expert_name)
        if factory is None:
            raise ValueError(f"no expert {expert_name!r} registered for {env_id!r}")
        policy, batched = factory(env, seed=seed), False
        deterministic = True
    else:
        set_random_seed(seed)
        policy, batched = model, True
        sde_noise(model, 1, 0, deterministic)
    frames = [np.asarray(env.render())]
    state, episode_start = None, np.ones(1, dtype=bool)
    info: dict[str, Any]
    ret, steps, done, info, terminated = 0.0, 0, False, {}, False
    while not done and (max_steps is None or steps < max_steps):
        model_obs = _stack([obs]) if batched else obs
        if batched and normalize_obs is not None:
            model_obs = normalize_obs(model_obs)
        action, state = policy.predict(
            model_obs, state=state, episode_start=episode_start, deterministic=deterministic
        )
        episode_start = np.zeros(1, dtype=bool)
        obs, reward, terminated, truncated, info = env.step(action[0] if batched else action)
        ret, steps, done = ret + float(reward), steps + 1, terminated or truncated
        if batched:
            sde_noise(model, 1, steps, deterministic)
        frames.append(np.asarray(env.render()))
    env.close()
    mode = "expert" if model is None else ("deterministic" if deterministic else "stochastic")
    return frames, _episode_metrics(mode, 0, seed, ret, steps, info, bool(terminated))


def save_animation(frames: Sequence[np.ndarray], path: str | os.PathLike, fps: int = 30) -> Path:
    """Write ``frames`` as a GIF (Pillow) or, for ``.mp4``, a video (needs ``imageio`` + ``imageio-ffmpeg``)."""
    path = Path(path)
    if not frames:
        raise ValueError("no frames to save")
    path.parent.mkdir(parents=True, exist_ok=True)
    suffix = path.suffix.lower()
    if suffix == ".gif":
        from PIL import Image

        images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
        images[0].save(
            path, save_all=True, append_images=images[1:], duration=max(1, round(1000 / fps)), loop=0
        )
    elif suffix == ".mp4":
        try:
            import imageio.v2 as imageio
        except ImportError as err:
            raise ImportError(
                "MP4 output needs `pip install imageio imageio-ffmpeg` (or write a .gif)"
            ) from err
        try:
            imageio.mimsave(path, [np.asarray(f, dtype=np.uint8) for f in frames], fps=fps)
        except (ImportError, ValueError, RuntimeError) as err:
            raise RuntimeError(
                f"could not write {path} ({err}); is imageio-ffmpeg installed? A .gif always works"
            ) from err
    else:
        raise ValueError(f"unsupported animation format {suffix!r}: use .gif or .mp4")
    return path

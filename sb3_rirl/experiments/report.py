"""The report of a comparison, drawn from its CSVs alone (``rirl plot OUT`` redraws it): Figs 6-8 of the
paper, the learning curves with their Student-t intervals, and the results table.

Running (:mod:`sb3_rirl.experiments.compare`) writes the CSVs; nothing here trains or evaluates.
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sb3_rirl.experiments import evaluation

FIGURES = ("fig6_training_reward.png", "fig7_training_steps.png", "fig8_unscanned_cdf.png")
TABLE = "results.md"
BEST_EVALUATION = "evaluation_best.csv"  # rirl compare --best-episodes: the final test of the best models
CURVE_FIGURE = "fig_curves.png"
# Fig 8 candidates, first with data wins: (evaluation.csv column, file, x label, title); the store's first
CDF_METRICS = (
    ("unscanned_pct", FIGURES[2], "unscanned tags (%)", "unscanned-tag percentage"),
    (evaluation.INFO_PREFIX + "distance", "fig8_distance_cdf.png", "distance driven (m)", "distance driven"),
)


def read_rows(path: Path) -> list[dict[str, Any]]:
    """The rows of a CSV written by the comparison, with numbers and booleans parsed."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    for row in rows:
        for k, v in row.items():
            if k in ("algo", "mode"):
                continue
            if v in ("True", "False"):
                row[k] = v == "True"
                continue
            for kind in (int, float):
                try:
                    row[k] = kind(v)
                    break
                except (TypeError, ValueError):
                    pass
    return rows


# ------------------------------------------------------------------------------------------ figures, table
def _title(out: Path) -> str:
    try:
        return json.loads((out / "compare.json").read_text())["env_id"]
    except (OSError, KeyError, json.JSONDecodeError):
        return out.name


def _smooth(values: np.ndarray, window: int) -> np.ndarray:
    if window <= 1 or values.size < window:
        return values
    kernel = np.ones(window) / window
    return np.convolve(values, kernel, mode="valid")


def _training_figure(ax: Any, training: list[dict[str, Any]], key: str, algos: Sequence[str]) -> None:
    for algo in algos:
        per_seed = defaultdict(list)
        for row in training:
            if row["algo"] == algo:
                per_seed[row["train_seed"]].append(row[key])
        if not per_seed:
            continue
        n = min(len(v) for v in per_seed.values())
        if n == 0:
            continue
        curves = np.array([v[:n] for v in per_seed.values()], dtype=float)
        window = max(1, n // 50)
        curves = np.array([_smooth(c, window) for c in curves])
        x = np.arange(curves.shape[1]) + window
        mean = curves.mean(axis=0)
        (line,) = ax.plot(x, mean, label=f"{algo} ({len(per_seed)} seed{'s' if len(per_seed) > 1 else ''})")
        if len(curves) > 1:
            std = curves.std(axis=0)
            ax.fill_between(x, mean - std, mean + std, color=line.get_color(), alpha=0.2)
    ax.set_xlabel("training episode")
    ax.grid(alpha=0.3)
    ax.legend()


def _algos_in(rows: list[dict[str, Any]]) -> list[str]:
    seen: dict[str, None] = {}
    for row in rows:
        seen.setdefault(row["algo"], None)
    return list(seen)


def plot(out: str | os.PathLike) -> dict[str, Path]:
    """Draw Figs 6-8 and write the table from OUT's CSVs alone; returns ``{name: path}``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    missing = [n for n in ("training.csv", "evaluation.csv", "runs.csv") if not (out / n).is_file()]
    if missing:
        raise FileNotFoundError(
            f"{out} has no {', '.join(missing)}: run `rirl compare ... --out {out}` first"
        )
    training = read_rows(out / "training.csv")
    test = read_rows(out / "evaluation.csv")
    runs = read_rows(out / "runs.csv")
    for name, rows, needed in (
        ("runs.csv", runs, ("algo", "train_seed", "timesteps", "wall_time_s")),
        ("evaluation.csv", test, ("algo", "mode", "episode_return")),
    ):
        if not rows or any(k not in rows[0] for k in needed):
            raise ValueError(
                f"{out / name} has no rows with the columns {', '.join(needed)}: not the output of "
                f"`rirl compare` (rerun it with --out {out})"
            )
    algos = _algos_in(runs)
    title = _title(out)
    paths = {}
    for name, key, ylabel, heading in (
        (
            FIGURES[0],
            "return",
            "episode reward (sum over the episode)",
            "Fig 6: accumulated reward per training episode",
        ),
        (FIGURES[1], "length", "steps per episode", "Fig 7: steps per training episode"),
    ):
        fig, ax = plt.subplots(figsize=(7, 4.5))
        _training_figure(ax, training, key, algos)
        ax.set_ylabel(ylabel)
        ax.set_title(f"{heading}\n{title} (mean ± std over seeds)")
        fig.tight_layout()
        fig.savefig(out / name, dpi=120)
        plt.close(fig)
        paths[name] = out / name

    name, path = cdf_figure(plt, out, test, algos, title)
    paths[name] = path
    if (out / "curves.csv").is_file():
        curves = read_rows(out / "curves.csv")
        paths[CURVE_FIGURE] = curve_figure(plt, curves, out / CURVE_FIGURE, title)
    if (out / BEST_EVALUATION).is_file():  # rirl compare --best-episodes: the best models' rows, labelled
        best = read_rows(out / BEST_EVALUATION)
        picked = {r["algo"] for r in best}
        test = test + [{**r, "algo": best_label(r["algo"])} for r in best]
        runs = runs + [{**r, "algo": best_label(r["algo"])} for r in runs if r["algo"] in picked]
    paths[TABLE] = write_table(out, test, runs, title)
    return paths


def best_label(algo: str) -> str:
    """The table's name for ``algo``'s best models on validation (``rirl compare --best-episodes``)."""
    return f"{algo} (best on validation)"


# Student t 0.975 quantiles for 1..30 degrees of freedom (beyond: the normal's 1.960)
_T975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145,
         2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048,
         2.045, 2.042)  # fmt: skip


def t_quantile_975(dof: int) -> float:
    """The two-sided 95 % Student t quantile for ``dof`` degrees of freedom."""
    if dof < 1:
        raise ValueError(f"need at least 1 degree of freedom, got {dof}")
    return _T975[dof - 1] if dof <= len(_T975) else 1.960


def mean_interval(values: Sequence[float]) -> tuple[float, float]:
    """The mean of ``values`` and the half-width of its 95 % Student t interval (0 for one value)."""
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        raise ValueError("need at least one value")
    if v.size == 1:
        return float(v[0]), 0.0
    return float(v.mean()), t_quantile_975(v.size - 1) * float(v.std(ddof=1)) / math.sqrt(v.size)


def welch_interval(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float]:
    """``mean(a) - mean(b)``, the half-width of its 95 % Welch interval and Welch's degrees of freedom
    (the t quantile is taken at the whole degrees below them, which widens the interval a little)."""
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if x.size < 2 or y.size < 2:
        raise ValueError(f"Welch's interval needs at least 2 values on each side, got {x.size} and {y.size}")
    va, vb = x.var(ddof=1) / x.size, y.var(ddof=1) / y.size
    if va + vb == 0:
        return float(x.mean() - y.mean()), 0.0, math.inf
    dof = (va + vb) ** 2 / (va**2 / (x.size - 1) + vb**2 / (y.size - 1))
    half = t_quantile_975(max(1, int(dof))) * math.sqrt(va + vb)
    return float(x.mean() - y.mean()), half, float(dof)


def curve_summary(
    curves: list[dict[str, Any]], key: str = "mean_return"
) -> dict[tuple[str, str], dict[str, Any]]:
    """Per (algo, mode): the evaluation steps and, over seeds, the mean of ``key`` and its 95 % interval
    (Student t over the seeds' values at each point; a point counts only where every seed has it). For a
    rate (a ``*_rate`` key, a fraction) the interval is cut at [0, 1], the values a rate can take."""
    by: dict[tuple[str, str], dict[int, dict[int, float]]] = defaultdict(lambda: defaultdict(dict))
    for r in curves:
        by[(r["algo"], r["mode"])][int(r["timesteps"])][int(r["train_seed"])] = float(r[key])
    out: dict[tuple[str, str], dict[str, Any]] = {}
    for group, points in by.items():
        n_seeds = max(len(v) for v in points.values())
        steps = sorted(t for t, v in points.items() if len(v) == n_seeds)
        values = np.array([[points[t][s] for s in sorted(points[t])] for t in steps])  # (points, seeds)
        mean = values.mean(axis=1)
        if n_seeds > 1:
            half = t_quantile_975(n_seeds - 1) * values.std(axis=1, ddof=1) / np.sqrt(n_seeds)
        else:
            half = np.zeros_like(mean)
        low, high = mean - half, mean + half
        if key.endswith("_rate"):
            low, high = np.clip(low, 0.0, 1.0), np.clip(high, 0.0, 1.0)
        out[group] = {"timesteps": np.array(steps), "values": values, "mean": mean, "low": low,
                      "high": high, "n_seeds": n_seeds}  # fmt: skip
    return out


def curve_figure(
    plt: Any, curves: list[dict[str, Any]], path: Path, title: str, key: str = "mean_return"
) -> Path:
    """Learning curves: ``key`` at each evaluation point, mean and 95 % interval over seeds, one panel per mode."""
    summary = curve_summary(curves, key)
    modes = [m for m in evaluation.MODES if any(g[1] == m for g in summary)]
    fig, axes = plt.subplots(1, len(modes), figsize=(6.5 * len(modes), 4.5), squeeze=False)
    for ax, mode in zip(axes[0], modes, strict=True):
        for (algo, m), s in summary.items():
            if m != mode:
                continue
            ax.plot(s["timesteps"], s["mean"], label=f"{algo} ({s['n_seeds']} seeds)")
            ax.fill_between(s["timesteps"], s["low"], s["high"], alpha=0.2)
        ax.set_xlabel("env steps")
        ax.set_ylabel(key.replace("_", " "))
        ax.set_title(f"{title}: {mode} (mean, 95 % interval over seeds)")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def has_values(test: list[dict[str, Any]], key: str) -> bool:
    return any(isinstance(r.get(key), (int, float)) and not math.isnan(r[key]) for r in test)


def cdf_figure(
    plt: Any, out: Path, test: list[dict[str, Any]], algos: Sequence[str], title: str
) -> tuple[str, Path]:
    """Fig 8: CDF over the test episodes of the first :data:`CDF_METRICS` entry with data, per mode."""
    key, name, xlabel, what = next((c for c in CDF_METRICS if has_values(test, c[0])), CDF_METRICS[0])
    modes = [m for m in evaluation.MODES if any(r["mode"] == m for r in test)] or ["expert"]
    fig, axes = plt.subplots(1, len(modes), figsize=(6 * len(modes), 4.5), squeeze=False)
    for ax, mode in zip(axes[0], modes, strict=True):
        drawn = False
        for algo in [*algos, "expert"]:
            values = np.array(
                [r.get(key, math.nan) for r in test if r["algo"] == algo and r["mode"] in (mode, "expert")],
                dtype=float,
            )
            values = np.sort(values[~np.isnan(values)])
            if values.size:
                drawn = True
                cdf = np.arange(1, values.size + 1) / values.size
                ax.step(
                    np.concatenate([[min(0.0, values[0])], values]),
                    np.concatenate([[0.0], cdf]),
                    where="post",
                    label=algo,
                    linestyle="--" if algo == "expert" else "-",
                )
        ax.set_xlabel(xlabel)
        ax.set_ylabel("fraction of test episodes")
        if key == "unscanned_pct":
            ax.set_xlim(-2, 102)  # the expert's all-zero CDF stays visible
        ax.set_ylim(0, 1.02)
        ax.set_title(f"{mode} actions")
        ax.grid(alpha=0.3)
        if drawn:
            ax.legend(loc="lower right" if key == "unscanned_pct" else "upper left")
        else:
            ax.text(0.5, 0.5, "no tag data for this environment", ha="center", transform=ax.transAxes)
    fig.suptitle(f"Fig 8: CDF of {what} over test episodes — {title}")
    fig.tight_layout()
    fig.savefig(out / name, dpi=120)
    plt.close(fig)
    return name, out / name


def _fmt(values: Sequence[float], scale: float = 1.0, digits: int = 1) -> str:
    arr = np.array(values, dtype=float) * scale
    arr = arr[~np.isnan(arr)]
    if arr.size == 0:
        return "n/a"
    if arr.size == 1:
        return f"{arr[0]:.{digits}f}"
    return f"{arr.mean():.{digits}f} ± {arr.std():.{digits}f}"


def _store_columns() -> list[tuple[str, str, float, int]]:
    return [
        ("full-scan %", "full_scan_rate", 100.0, 1),
        ("worst unscanned %", "worst_unscanned_pct", 1.0, 1),
        ("median steps", "median_steps", 1.0, 0),
        ("median steps (finished)", "median_steps_finished", 1.0, 0),
        ("p95 steps", "p95_steps", 1.0, 0),
        ("efficiency vs expert", "efficiency_vs_expert", 1.0, 2),
        ("collisions / 1k steps", "collisions_per_1000_steps", 1.0, 2),
        ("test return", "mean_return", 1.0, 1),
    ]


def _generic_columns(test: list[dict[str, Any]]) -> list[tuple[str, str, float, int]]:
    """Columns outside the store: success, crash rate and each episode-end info number (mean)."""
    keys = sorted(
        k[len(evaluation.INFO_PREFIX) :]
        for k in {k for r in test for k in r}
        if k.startswith(evaluation.INFO_PREFIX)
    )
    cols = [("success %", "success_rate", 100.0, 1)]
    if "crashed" in keys:  # crash % counts any unsuccessful termination (off the road too)
        cols += [("crash %", "crash_rate", 100.0, 1), ("collision %", "mean_crashed", 100.0, 1)]
    cols += [(f"{k} at end (mean)", f"mean_{k}", 1.0, 1) for k in keys if k != "crashed"]
    cols += [("median steps", "median_steps", 1.0, 0), ("test return", "mean_return", 1.0, 1)]
    return cols


def write_table(out: Path, test: list[dict[str, Any]], runs: list[dict[str, Any]], title: str) -> Path:
    """Markdown table per evaluation mode: per-seed summaries, mean ± std over seeds (store envs: and
    each seed's full-scan rate, in seed order).

    Store columns for an env with tag data, else success / crash rate / episode-end info numbers.
    """
    lines = [f"# Comparison on {title}", ""]
    n_eval = len({r["episode"] for r in test})
    store = has_values(test, "tags_total")
    if store:
        lines.append(
            f"{n_eval} test episodes per run; values are mean ± std over seeds of each seed's summary "
            "(steps: episode length, unfinished episodes at the step limit; efficiency = expert_steps / max(steps, expert_steps), 0 if unfinished)."
        )
        columns = _store_columns()
    else:
        lines.append(
            f"{n_eval} test episodes per run; values are mean ± std over seeds of each seed's summary "
            "(success: info['is_success']; crash: crashed, or terminated without success, e.g. off the road; "
            "collision: info['crashed'] on the last step; "
            "'at end': the info value on an episode's last step; steps: episode length)."
        )
        columns = _generic_columns(test)
    per_seed_col = " full-scan % per seed |" if store else ""
    header = (
        "| algorithm | seeds | "
        + " | ".join(c[0] for c in columns)
        + f" |{per_seed_col} training steps | wall time (s) |"
    )
    sep = "|" + "---|" * (len(columns) + 4 + int(store))
    algos = _algos_in(runs)
    budget = {a: [r["timesteps"] for r in runs if r["algo"] == a] for a in algos}
    walls = {a: [r["wall_time_s"] for r in runs if r["algo"] == a] for a in algos}
    modes = [m for m in evaluation.MODES if any(r["mode"] == m for r in test)]
    for mode in modes:
        lines += ["", f"## {mode} actions", "", header, sep]
        for algo in [*algos, "expert"]:
            rows = [
                r for r in test if r["algo"] == algo and r["mode"] == (mode if algo != "expert" else "expert")
            ]
            if not rows:
                continue
            per_seed = defaultdict(list)
            for r in rows:
                per_seed[r["train_seed"]].append(evaluation.EpisodeMetrics.from_row(r))
            summaries = [evaluation.summarize(per_seed[k]) for k in sorted(per_seed)]
            cells = [
                _fmt([s.get(key, math.nan) for s in summaries], scale, digits)
                for _, key, scale, digits in columns
            ]
            if store:  # the spread behind the mean ± std, seed by seed
                cells.append(" / ".join(f"{100 * s['full_scan_rate']:.0f}" for s in summaries))
            lines.append(
                f"| {algo} | {len(summaries) if algo != 'expert' else '-'} | "
                + " | ".join(cells)
                + f" | {_fmt(budget.get(algo, [math.nan]), digits=0)} | {_fmt(walls.get(algo, [math.nan]), digits=0)} |"
            )
    path = out / TABLE
    path.write_text("\n".join(lines) + "\n")
    return path

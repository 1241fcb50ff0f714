"""Learning curves of several ``rirl compare --eval-freq`` folders side by side, with a table.

Each ``LABEL=FOLDER[:ALGO]`` names one method: the curves of ``ALGO`` (default: every algorithm) in a compare
folder (its ``curves.csv``, or the runs' ``curve.csv`` files while the compare is unfinished). The figure
shows the mean and the 95 % interval (Student t) over seeds at each evaluation point; the table gives the
final return, the env steps each seed needs to reach ``--threshold`` and, against ``--reference``, the
evaluation points where a method's mean lies below the reference's interval. ``--metric`` picks the curve's
column (``mean_return``, or the store's ``full_scan_rate``, a fraction); ``--unfinished`` also reads runs that
are still training (their last points then have fewer seeds, or are the only ones there are).

    python benchmarks/learning_curves.py --threshold 475 --reference RecurrentPPO \\
        --runs RecurrentPPO=runs/cp:ppo_lstm RIRL=runs/cp:rirl --title CartPoleNoVel-v1 --out docs/results/novel
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path
from typing import Any

import numpy as np

from sb3_rirl.experiments import callbacks, evaluation, report


def read_curves(folder: Path, algo: str | None, unfinished: bool = False) -> list[dict[str, Any]]:
    """The curve rows of ``folder`` (merged file, else the runs' own), optionally of one algorithm."""
    merged = folder / "curves.csv"
    if merged.is_file():
        rows = report.read_rows(merged)
    else:
        rows = []
        for path in sorted(folder.glob("runs/*/seed_*/curve.csv")):
            if not unfinished and not (path.parent / "done.json").is_file():
                continue  # an unfinished run would bias the last points
            run_algo, seed = path.parent.parent.name, int(path.parent.name.split("_")[1])
            rows += [{"algo": run_algo, "train_seed": seed, **r} for r in report.read_rows(path)]
    return [r for r in rows if algo is None or r["algo"] == algo]


def steps_to(values: np.ndarray, steps: np.ndarray, threshold: float) -> float:
    """First evaluation step at which ``values`` reach ``threshold`` (NaN if never)."""
    hit = np.flatnonzero(values >= threshold)
    return float(steps[hit[0]]) if hit.size else math.nan


def _ci(values: np.ndarray, digits: int = 1) -> str:
    mean, half = report.mean_interval(values)
    return f"{mean:.{digits}f}" + (f" ± {half:.{digits}f}" if values.size > 1 else "")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--runs", nargs="+", required=True, help="LABEL=FOLDER[:ALGO]")
    parser.add_argument(
        "--threshold", type=float, required=True, help="value of --metric that counts as solved"
    )
    parser.add_argument(
        "--metric",
        default="mean_return",
        choices=["mean_return", "full_scan_rate", "success_rate"],
        help="the curve column (default mean_return)",
    )
    parser.add_argument(
        "--unfinished", action="store_true", help="also read the curves of runs still training"
    )
    parser.add_argument("--reference", default=None, help="label the others are checked against")
    parser.add_argument("--title", default="")
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    rows: list[dict[str, Any]] = []
    for item in args.runs:
        label, _, target = item.partition("=")
        folder, _, algo = target.partition(":")
        found = read_curves(Path(folder), algo or None, args.unfinished)
        if not found:
            raise SystemExit(f"no curves for {item}")
        rows += [{**r, "algo": label} for r in found]
    summary = report.curve_summary(rows, args.metric)
    digits = 1 if args.metric == "mean_return" else 2
    what = args.metric.replace("_", " ")
    # a label may name several folders (their seeds are pooled)
    labels = list(dict.fromkeys(item.partition("=")[0] for item in args.runs))

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    report.curve_figure(plt, rows, out / "curves.png", args.title, args.metric)
    with open(out / "curves.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=["algo", "train_seed", *callbacks.CURVE_FIELDS])
        writer.writeheader()
        writer.writerows({k: r.get(k, "") for k in writer.fieldnames} for r in rows)

    lines = [f"# Learning curves: {args.title}", ""]
    for mode in evaluation.MODES:
        lines += [f"## {mode} actions", ""]
        lines += [
            f"| method | seeds | last point | final {what} (mean ± 95 % CI) | final {what} per seed | "
            f"steps to {args.threshold:g} "
            "per seed | seeds at threshold at the end | points below the reference's interval |",
            "|---|---|---|---|---|---|---|---|",
        ]
        ref = summary.get((args.reference, mode)) if args.reference else None
        for label in labels:
            s = summary.get((label, mode))
            if s is None:
                continue
            final = s["values"][-1]
            reach = [steps_to(s["values"][:, k], s["timesteps"], args.threshold) for k in range(s["n_seeds"])]
            below = "-"
            if ref is not None and label != args.reference:
                common = np.intersect1d(s["timesteps"], ref["timesteps"])
                mean = dict(zip(s["timesteps"], s["mean"], strict=True))
                low = dict(zip(ref["timesteps"], ref["low"], strict=True))
                bad = [int(t) for t in common if mean[t] < low[t]]
                below = ", ".join(f"{t // 1000}k" for t in bad) or "none"
            lines.append(
                f"| {label} | {s['n_seeds']} | {s['timesteps'][-1] / 1000:.0f}k | {_ci(final, digits)} | "
                f"{' / '.join(f'{v:.{digits}f}' for v in final)} | "
                f"{' / '.join('never' if math.isnan(r) else f'{r / 1000:.0f}k' for r in reach)} | "
                f"{int((final >= args.threshold).sum())}/{s['n_seeds']} | {below} |"
            )
        lines.append("")
    (out / "curves.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()

"""Per-seed results of several ``rirl compare`` folders as one table: mean ± 95 % interval over seeds, and
each method's difference from ``--reference`` with Welch's 95 % interval.

Each ``LABEL=FOLDER:ALGO`` adds the seeds of ``ALGO`` in a compare folder to ``LABEL`` (repeat a label to
pool the seeds of several folders). A seed's value is read from the folder's ``evaluation.csv`` (its final
test; ``--metric finished`` is the full-scan %, any other numeric column its mean over the test episodes;
a single run's artefacts, ``eval_episodes.csv`` beside ``trained.json``, are read as well;
``ALGO@best``: the test of its best models on validation, ``evaluation_best.csv`` of ``--best-episodes``),
or, with ``--metric train_finished``, from its Monitor file(s) (or its ``training.csv``): the % of the training episodes that ended
in ``(--from, --to]`` env steps before ``--limit`` steps (on the store an episode ends early only by scanning
every tag).

    python benchmarks/seed_table.py --reference IADRL \\
        --runs RIRL=runs/m_a:rirl RIRL=runs/m_b:rirl IADRL=runs/m_a:iadrl IADRL=runs/m_b:iadrl
    python benchmarks/seed_table.py --metric train_finished --limit 1650 --from 2000000 --to 3000000 --runs ...
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from collections import defaultdict
from pathlib import Path

import numpy as np
from training_finish_rate import seed_episodes

from sb3_rirl.experiments import evaluation, report

TRAIN_FINISHED = "train_finished"
RUN_EPISODES = "eval_episodes.csv"  # one run's final test, beside its trained.json


def final_test_values(folder: Path, algo: str, metric: str) -> dict[tuple[str, int], float]:
    """``{(mode, seed): value}`` of ``algo``'s final tests in ``folder``'s ``evaluation.csv`` (``algo@best``:
    of its best models on validation, in ``evaluation_best.csv``)."""
    algo, best, _ = algo.partition("@best")
    name = report.BEST_EVALUATION if best else "evaluation.csv"
    path = folder / name
    if not best and not path.is_file() and (folder / RUN_EPISODES).is_file():
        return run_test_values(folder, algo, metric)
    if not path.is_file():
        hint = "was it run with --best-episodes?" if best else "is the comparison finished?"
        raise SystemExit(f"{path}: no {name} ({hint})")
    per: dict[tuple[str, int], list[float]] = defaultdict(list)
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            if row["algo"] != algo:
                continue
            per[(row["mode"], int(row["train_seed"]))].append(_value(row, metric, path))
    return {key: float(np.mean(v)) for key, v in per.items()}


def _value(row: dict[str, str], metric: str, path: Path) -> float:
    """One test episode's ``metric`` (``finished``: 100 or 0)."""
    if metric not in row:
        raise SystemExit(f"{path} has no column {metric!r}")
    return 100.0 * (row[metric] == "True") if metric == "finished" else float(row[metric])


def run_test_values(folder: Path, algo: str, metric: str) -> dict[tuple[str, int], float]:
    """The same from one run's artefacts (``eval_episodes.csv`` and ``trained.json``, as a run folder of
    ``rirl compare`` holds them): ``{(mode, seed): value}`` of the seed named in ``trained.json``."""
    spec = json.loads((folder / "trained.json").read_text())["spec"]
    if spec["algo"] != algo:
        raise SystemExit(f"{folder}: a run of {spec['algo']!r}, not {algo!r}")
    per: dict[str, list[float]] = defaultdict(list)
    with open(folder / RUN_EPISODES, newline="") as f:
        for row in csv.DictReader(f):
            per[row["mode"]].append(_value(row, metric, folder / RUN_EPISODES))
    return {(mode, int(spec["seed"])): float(np.mean(v)) for mode, v in per.items()}


def training_values(folder: Path, algo: str, limit: int, low: int, high: int) -> dict[tuple[str, int], float]:
    """``{("training", seed): %}`` of ``algo``'s training episodes ending in ``(low, high]`` env steps
    that finished before ``limit`` steps."""
    out = {}
    for seed, (lengths, ends) in seed_episodes(folder, algo).items():
        inside = (ends > low) & (ends <= high)
        if inside.any():
            out[("training", seed)] = 100.0 * float(np.mean(lengths[inside] < limit))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--runs", nargs="+", required=True, help="LABEL=FOLDER:ALGO")
    parser.add_argument(
        "--metric",
        default="finished",
        help="finished (default), a numeric evaluation.csv column, or train_finished",
    )
    parser.add_argument("--reference", default=None, help="the label the others are compared with")
    parser.add_argument("--limit", type=int, default=None, help="train_finished: the env's step limit")
    parser.add_argument(
        "--from", dest="low", type=int, default=0, help="train_finished: first env step (excl.)"
    )
    parser.add_argument("--to", dest="high", type=int, default=None, help="train_finished: last env step")
    args = parser.parse_args()
    if args.metric == TRAIN_FINISHED and (args.limit is None or args.high is None):
        parser.error("--metric train_finished needs --limit and --to")

    values: dict[str, dict[tuple[str, int], float]] = defaultdict(dict)
    for item in args.runs:
        label, _, target = item.partition("=")
        folder, _, algo = target.partition(":")
        if not (label and folder and algo):
            parser.error(f"{item!r}: expected LABEL=FOLDER:ALGO")
        if args.metric == TRAIN_FINISHED:
            found = training_values(Path(folder), algo, args.limit, args.low, args.high)
        else:
            found = final_test_values(Path(folder), algo, args.metric)
        if not found:
            raise SystemExit(f"no {args.metric} values for {item}")
        clash = set(found) & set(values[label])
        if clash:
            raise SystemExit(f"{item}: seed {sorted(clash)[0][1]} of {label!r} is already in another folder")
        values[label].update(found)
    if args.reference is not None and args.reference not in values:
        parser.error(f"--reference {args.reference!r} is none of the labels {list(values)}")

    seen = {mode for v in values.values() for mode, _ in v}
    modes = [m for m in (*evaluation.MODES, "training") if m in seen]
    head = "| method | seeds | " + " | ".join(
        f"{m}{f' (− {args.reference}, Welch)' if args.reference else ''}" for m in modes
    )
    lines = [f"{args.metric}: mean ± 95 % t-interval over seeds (per seed)", "", head + " |"]
    lines.append("|---|---|" + "---|" * len(modes))
    for label, per in values.items():
        seeds = sorted({s for _, s in per})
        cells = []
        for mode in modes:
            v = [per[(mode, s)] for s in seeds if (mode, s) in per]
            if not v:
                cells.append("-")
                continue
            mean, half = report.mean_interval(v)
            cell = f"{mean:.1f}" + (f" ± {half:.1f}" if len(v) > 1 else "")
            cell += f" ({' / '.join(f'{x:.1f}' for x in v)})"
            ref = values.get(args.reference or "", {})
            r = [ref[k] for k in sorted(ref) if k[0] == mode]
            if label != args.reference and len(v) > 1 and len(r) > 1:
                diff, dhalf, dof = report.welch_interval(v, r)
                cell += f"; {diff:+.1f} ± {dhalf:.1f}" + (f" (df {dof:.1f})" if math.isfinite(dof) else "")
            cells.append(cell)
        lines.append(f"| {label} | {', '.join(map(str, seeds))} | " + " | ".join(cells) + " |")
    print("\n".join(lines))


if __name__ == "__main__":
    main()

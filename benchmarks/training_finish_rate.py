"""Share of training episodes that finish before the step limit, per bin of env steps, from Monitor CSVs.

A smoother signal than 20-episode curve points on the store, where an episode ends early only by scanning
every tag: each ``LABEL=FOLDER:ALGO`` reads the Monitor file(s) of every seed of ``ALGO`` in a ``rirl
compare`` folder (finished or not; a folder without them, such as the artefacts copied to ``docs/results/``,
is read from its merged ``training.csv``) and prints, per bin of ``--bin`` env steps, the percentage of the
episodes that ended before ``--limit`` steps (and how many episodes the bin holds).

    python benchmarks/training_finish_rate.py --limit 1650 --bin 500000 \\
        --runs RIRL=runs/medium:rirl_tuned IADRL=runs/medium:iadrl
"""

from __future__ import annotations

import argparse
import csv
from collections import defaultdict
from pathlib import Path

import numpy as np
from stable_baselines3.common.monitor import load_results


def read_monitor(folder: Path) -> tuple[np.ndarray, np.ndarray]:
    """Episode lengths of a run folder's Monitor file(s) in time order (SB3's ``load_results``), and the
    env steps at each episode's end."""
    lengths = load_results(str(folder))["l"].to_numpy(dtype=np.int64)
    return lengths, np.cumsum(lengths)


def seed_episodes(folder: Path, algo: str) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """``{seed: (lengths, ends)}`` of ``algo``'s training episodes in a compare folder: from its Monitor
    files, or from its merged ``training.csv`` (same order and step count) where there are none."""
    runs = sorted({p.parent for p in folder.glob(f"runs/{algo}/seed_*/zoo/{algo}/*/*monitor.csv")})
    if runs:
        return {int(run.parents[2].name.split("_")[1]): read_monitor(run) for run in runs}
    merged = folder / "training.csv"
    if not merged.is_file():
        raise SystemExit(f"{folder}: no monitor.csv of {algo!r} and no training.csv")
    rows: dict[int, list[tuple[int, int]]] = defaultdict(list)
    with open(merged, newline="") as f:
        for row in csv.DictReader(f):
            if row["algo"] == algo:
                rows[int(row["train_seed"])].append((int(row["length"]), int(row["timesteps"])))
    if not rows:
        raise SystemExit(f"{merged} holds no episodes of {algo!r}")
    out = {}
    for seed, pairs in rows.items():
        table = np.array(pairs, dtype=np.int64)
        out[seed] = (table[:, 0], table[:, 1])
    return out


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--runs", nargs="+", required=True, help="LABEL=FOLDER:ALGO")
    parser.add_argument("--limit", type=int, required=True, help="the env's step limit")
    parser.add_argument("--bin", type=int, default=500_000, help="env steps per bin")
    args = parser.parse_args()
    for item in args.runs:
        label, _, target = item.partition("=")
        folder, _, algo = target.partition(":")
        for seed, (lengths, ends) in sorted(seed_episodes(Path(folder), algo).items()):
            cells = []
            for low in range(0, int(ends[-1]), args.bin):
                inside = (ends > low) & (ends <= low + args.bin)
                if inside.any():
                    share = 100.0 * float(np.mean(lengths[inside] < args.limit))
                    cells.append(
                        f"{low // 1000}-{(low + args.bin) // 1000}k: {share:.1f} % ({int(inside.sum())})"
                    )
            print(f"{label} (seed_{seed}): " + " | ".join(cells))


if __name__ == "__main__":
    main()

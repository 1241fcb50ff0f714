"""Share of training episodes that finish before the step limit, per bin of env steps, from Monitor CSVs.

A smoother signal than 20-episode curve points on the store, where an episode ends early only by scanning
every tag: each ``LABEL=FOLDER:ALGO`` reads the Monitor file(s) of every seed of ``ALGO`` in a ``rirl
compare`` folder (finished or not) and prints, per bin of ``--bin`` env steps, the percentage of the
episodes that ended before ``--limit`` steps (and how many episodes the bin holds).

    python benchmarks/training_finish_rate.py --limit 1650 --bin 500000 \\
        --runs RIRL=runs/medium:rirl_tuned IADRL=runs/medium:iadrl
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from stable_baselines3.common.monitor import load_results


def read_monitor(folder: Path) -> tuple[np.ndarray, np.ndarray]:
    """Episode lengths of a run folder's Monitor file(s) in time order (SB3's ``load_results``), and the
    env steps at each episode's end."""
    lengths = load_results(str(folder))["l"].to_numpy(dtype=np.int64)
    return lengths, np.cumsum(lengths)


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
        runs = sorted({p.parent for p in Path(folder).glob(f"runs/{algo}/seed_*/zoo/{algo}/*/*monitor.csv")})
        if not runs:
            raise SystemExit(f"no monitor.csv for {item}")
        for run in runs:
            seed = run.parents[2].name
            lengths, ends = read_monitor(run)
            cells = []
            for low in range(0, int(ends[-1]), args.bin):
                inside = (ends > low) & (ends <= low + args.bin)
                if inside.any():
                    share = 100.0 * float(np.mean(lengths[inside] < args.limit))
                    cells.append(
                        f"{low // 1000}-{(low + args.bin) // 1000}k: {share:.1f} % ({int(inside.sum())})"
                    )
            print(f"{label} ({seed}): " + " | ".join(cells))


if __name__ == "__main__":
    main()

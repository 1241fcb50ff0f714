"""Behaviour cloning alone, from the privileged (``scripted``) or the observation-consistent (``explorer``)
store expert: the packaged ``rirl`` policy (LSTM) warm-started on N demonstration episodes, no RL step.

Same policy, same number of demonstration episodes, same BC settings (``bc_warm_start`` defaults: 50
epochs over whole episodes, 8 per batch, lr 1e-3); only the expert that recorded the demonstrations
differs. Test: the comparisons' episodes (seeds ``eval_seed ..``), both modes::

    python benchmarks/bc_alone.py --env RFIDStoreSmall-v0 --experts scripted explorer --seeds 0 1 2 \\
        --demo-episodes 50 --eval-episodes 200 --out docs/results/bc_alone

Any other id with a registered expert works too (the NoVel ids' twin expert is ``scripted``), on plain
``make_vec_env`` envs: ``learn(0)`` collects nothing, so an entry's VecNormalize would keep identity
statistics, and the observations are used raw in BC and in the test alike::

    python benchmarks/bc_alone.py --env CartPoleNoVel-v1 --experts scripted --seeds 0 1 2 \\
        --demo-episodes 20 --eval-episodes 50 --out docs/results/bc_alone_cartpole

Or from demonstration files (``--demos LABEL=PATH ...``, e.g. the expert with and without action noise and
DART-style labels, ``rirl demos --noise S --store-action intended``); the table's first column is then the
label::

    python benchmarks/bc_alone.py --env RFIDStoreMediumCoverage-v0 --seeds 0 1 2 --eval-episodes 50 \
        --demos clean=demos_noise0.npz executed=demos_noise0.6.npz intended=demos_noise0.6_intended.npz

Writes ``OUT/bc_alone.csv`` (one row per expert, seed, mode, with the demonstrations' NLL under the cloned
policy: ``ln(n_actions)`` is chance for a discrete action) and prints a markdown table (mean ± 95 %
interval over seeds).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
import time
import types
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import train_speed  # noqa: E402  (a sibling script: the packaged entry, processed as rl-zoo3 does)


def _number(value: object) -> float:
    """A row's value as a float; NaN where the row lacks it (rows written before the key existed)."""
    return math.nan if value is None or value == "" else float(value)  # type: ignore[arg-type]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="RFIDStoreSmall-v0")
    parser.add_argument("--experts", nargs="+", default=["scripted", "explorer"])
    parser.add_argument(
        "--demos",
        nargs="+",
        default=None,
        metavar="LABEL=PATH",
        help="clone saved demonstration files instead of recording the experts' (replaces --experts)",
    )
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--demo-episodes", type=int, default=50)
    parser.add_argument("--eval-episodes", type=int, default=200)
    parser.add_argument("--eval-seed", type=int, default=10_000)
    parser.add_argument("--out", default="runs/bc_alone")
    args = parser.parse_args()
    torch.set_num_threads(1)
    files: dict[str, str] = {}
    for item in args.demos or []:
        label, sep, file = item.partition("=")
        if not sep or not label or not os.path.isfile(file):
            parser.error(f"--demos takes LABEL=PATH of an existing file, got {item!r}")
        files[label] = file
    sources = list(files) if files else args.experts

    from stable_baselines3.common.env_util import make_vec_env

    from sb3_rirl.cloning.losses import demo_nll
    from sb3_rirl.envs import make_store_vec_env
    from sb3_rirl.experiments import evaluation, zoo
    from sb3_rirl.experiments.report import mean_interval
    from sb3_rirl.rirl import RIRL

    zoo.register()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "bc_alone.csv"
    done = {}
    if path.is_file():  # resumable: finished (expert, seed) pairs are kept
        with open(path) as f:
            for row in csv.DictReader(f):
                done.setdefault((row["expert"], int(row["seed"])), []).append(row)
    rows = [r for v in done.values() for r in v]
    options = types.SimpleNamespace(
        env=args.env, n_steps=None, batch_size=None, n_epochs=None, demo_episodes=args.demo_episodes,
        discriminator_kwargs=None,
    )  # fmt: skip
    policy, hp = train_speed.packaged_hyperparams("rirl", options)
    is_store = args.env.startswith("RFIDStore")
    for expert in sources:
        for seed in args.seeds:
            if (expert, seed) in done:
                continue
            env = (
                make_store_vec_env(args.env, n_envs=8, seed=seed)
                if is_store
                else make_vec_env(args.env, n_envs=8, seed=seed)
            )
            source = {"demonstrations": files[expert]} if files else {"demo_expert": expert}
            model = RIRL(policy, env, seed=seed, bc_warm_start=True, verbose=0, **{**hp, **source})
            start = time.time()
            model.learn(0)  # _setup_learn records the demonstrations and runs the warm start; no rollout
            bc_s = time.time() - start
            assert model.expert_demonstrations is not None
            nll = demo_nll(model.policy, model.expert_demonstrations, model.device)
            _, summaries = evaluation.evaluate(
                model, args.env, args.eval_episodes, args.eval_seed, with_expert=True
            )
            for mode in evaluation.MODES:
                s = summaries[mode]
                rows.append(
                    {
                        "expert": expert,
                        "seed": seed,
                        "mode": mode,
                        "full_scan_rate": s["full_scan_rate"],
                        "mean_unscanned_pct": s["mean_unscanned_pct"],
                        "median_steps": s["median_steps"],
                        "efficiency_vs_expert": s["efficiency_vs_expert"],
                        "collisions_per_1000_steps": s["collisions_per_1000_steps"],
                        "mean_return": s["mean_return"],
                        "demo_nll": nll,
                        "bc_seconds": round(bc_s, 1),
                    }
                )
            with open(path, "w", newline="") as f:
                writer = csv.DictWriter(f, fieldnames=list(dict.fromkeys(k for r in rows for k in r)))
                writer.writeheader()
                writer.writerows(rows)
            print(json.dumps(rows[-2:]), flush=True)
            env.close()
    print(
        "\n| demonstrations from | mode | seeds | full-scan % | mean unscanned % | median steps | collisions / 1k "
        "| test return | demonstrations' NLL |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for expert in sources:
        for mode in evaluation.MODES:
            mine = [r for r in rows if r["expert"] == expert and r["mode"] == mode]
            if not mine:
                continue

            def cell(key: str, scale: float = 1.0, rows=mine) -> str:
                v = np.array([_number(r.get(key)) for r in rows]) * scale
                if np.isnan(v).all():
                    return "-"
                mean, half = mean_interval(v)
                mean_digits, seed_digits = (3, 3) if key == "demo_nll" else (1, 0)
                per_seed = " / ".join(f"{x:.{seed_digits}f}" for x in v)
                return f"{mean:.{mean_digits}f} ± {half:.{mean_digits}f} ({per_seed})"

            print(
                f"| {expert} | {mode} | {len(mine)} | {cell('full_scan_rate', 100)} | {cell('mean_unscanned_pct')} "
                f"| {cell('median_steps')} | {cell('collisions_per_1000_steps')} | {cell('mean_return')} "
                f"| {cell('demo_nll')} |"
            )


if __name__ == "__main__":
    main()

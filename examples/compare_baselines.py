"""Baseline comparison: PPO, RecurrentPPO, GAIL, IADRL and RIRL on one store, same budget and settings.

    python examples/compare_baselines.py                        # 3 seeds x 5 algorithms x 200k steps
    python examples/compare_baselines.py --timesteps 2048 --seeds 1 --eval-episodes 4 --tiny   # smoke run

Equivalent to ``rirl compare --env RFIDStoreSmall-v0 --algos ppo ppo_lstm gail iadrl rirl --seeds 3
--timesteps 200000 --out runs/compare_small``; rerunning skips finished runs, and ``rirl plot OUT``
redraws the figures from the CSVs.
"""

from __future__ import annotations

import argparse

from sb3_rirl.experiments import compare, report

# Shrinks every run for a smoke test (the same overrides for every algorithm).
TINY = {
    "n_envs": 2,
    "n_steps": 64,
    "batch_size": 64,
    "n_epochs": 1,
    "policy_kwargs": "dict(net_arch=[16])",
    "demonstrations": {"expert": "scripted", "episodes": 2},
    "discriminator_kwargs": {"net_arch": [16]},
}


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--env", default="RFIDStoreSmall-v0")
    parser.add_argument("--algos", nargs="+", default=["ppo", "ppo_lstm", "gail", "iadrl", "rirl"])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--timesteps", type=int, default=200_000)
    parser.add_argument("--eval-episodes", type=int, default=200)
    parser.add_argument("--jobs", type=int, default=None, help="parallel runs (default: CPU cores)")
    parser.add_argument("--out", default="runs/compare_small")
    parser.add_argument("--tiny", action="store_true", help="tiny networks and rollouts (smoke test)")
    parser.add_argument("--demonstrations", default=None, help="a saved Demonstrations file for every run")
    args = parser.parse_args()

    params = dict(TINY) if args.tiny else {}
    if args.demonstrations:
        params["demonstrations"] = args.demonstrations
    paths = compare.compare(
        args.env,
        args.algos,
        args.out,
        seeds=args.seeds,
        timesteps=args.timesteps,
        jobs=args.jobs,
        params=params,
        eval_episodes=args.eval_episodes,
    )
    print(paths[report.TABLE].read_text())
    for name, path in paths.items():
        print(f"{name}: {path}")


if __name__ == "__main__":
    main()

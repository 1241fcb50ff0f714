"""``python -m sb3_rirl.demos``: record demonstrations with an env's registered expert and save them."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

import gymnasium as gym

import sb3_rirl  # noqa: F401  (registers the store environments)
from sb3_rirl.demos import record
from sb3_rirl.demos.record import STORE_ACTIONS
from sb3_rirl.experiments import zoo
from sb3_rirl.experiments.args import POSITIVE, SEED, add_env_kwargs, check_out_folder
from sb3_rirl.experts import DEFAULT_EXPERT, expert_names, get_expert, registered_experts


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m sb3_rirl.demos",
        description="Record demonstrations of an env's registered expert, print their summary and save them (.npz).",
    )
    parser.add_argument(
        "--env", required=True, help="gymnasium env id with a registered expert, e.g. RFIDStoreSmall-v0"
    )
    parser.add_argument("--episodes", type=POSITIVE, default=20, help="number of episodes (default 20)")
    parser.add_argument("--seed", type=SEED, default=0, help="episode i is reset with seed + i (default 0)")
    parser.add_argument(
        "--out", default=None, help="output .npz path (written atomically; omitted: just print the summary)"
    )
    parser.add_argument("--noise", type=float, default=0.0, help="action noise of the expert (default 0)")
    parser.add_argument(
        "--store-action",
        choices=STORE_ACTIONS,
        default="executed",
        help="with --noise: store the noisy action the env executed (default) or the expert's own before the "
        "noise (intended: DART-style labels for the states the noise leads to)",
    )
    parser.add_argument(
        "--expert",
        default=DEFAULT_EXPERT,
        help="which registered expert: scripted (privileged planner, the default) or explorer (acts on the "
        "robot's own observations only)",
    )
    add_env_kwargs(parser)
    parser.add_argument("--force", action="store_true", help="overwrite an existing --out file")
    parser.add_argument("--progress", action="store_true", help="show a progress bar")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    zoo.register_envs()  # the NoVel ids and their twin experts too
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.out and os.path.exists(args.out) and not args.force:
        parser.error(f"--out {args.out} exists; pass --force to overwrite it")
    try:
        check_out_folder(args.out)
    except ValueError as exc:
        parser.error(str(exc))
    if args.env not in gym.registry:
        parser.error(
            f"unknown env id {args.env!r}; ids with a registered expert: {', '.join(registered_experts()) or 'none'}"
        )
    if get_expert(args.env, args.expert) is None:
        parser.error(
            f"no expert {args.expert!r} registered for {args.env!r}; its experts: "
            f"{', '.join(expert_names(args.env)) or 'none'}; ids with a {args.expert!r} expert: "
            f"{', '.join(registered_experts(args.expert)) or 'none'}"
        )
    if args.episodes < 1:
        parser.error(f"--episodes must be positive, got {args.episodes}")
    env_kwargs = args.env_kwargs or None
    try:
        demos = record(
            args.env,
            expert=args.expert,
            n_episodes=args.episodes,
            seed=args.seed,
            noise=args.noise,
            store_action=args.store_action,
            progress=args.progress,
            env_kwargs=env_kwargs,
        )
    except (ValueError, TypeError) as exc:  # bad env settings or expert options: one line, no traceback
        parser.error(str(exc))
    summary = demos.summary()
    width = max(map(len, summary))
    for key, value in summary.items():
        print(f"{key:>{width}}: {value:.4g}" if isinstance(value, float) else f"{key:>{width}}: {value}")
    if args.out:
        demos.save(args.out)
        print(f"saved {demos.n_episodes} episodes ({len(demos)} steps) to {args.out}")
    sys.stdout.flush()
    return 0


__all__ = ["build_parser", "main"]

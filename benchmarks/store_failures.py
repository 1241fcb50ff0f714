"""Why a trained policy fails to finish store episodes: what is left unread, and when it stopped reading.

    python benchmarks/store_failures.py runs/small_1m/runs/rirl/seed_0/zoo/rirl/RFIDStoreSmall-v0_1/RFIDStoreSmall-v0.zip \
        --algo rirl --env RFIDStoreSmall-v0 --episodes 100

For the unfinished test episodes (seeds ``--eval-seed`` + i, as ``rirl compare``) it prints the step of the
last newly read tag, how many racks were never read at all and how many only partly, the unread tags, and a
histogram of unread tags per episode. A histogram peaked at ``tags_per_rack`` means whole racks are missed
(exploration / memory); one peaked at 1-2 means racks are passed without dwelling long enough.

Stalls: an episode *stalls* when the robot is blocked by an obstacle ``--stall`` steps in a row (it keeps
driving into it; a blocked step is one the env counts as a collision). ``--stop-at-stall`` ends such an
episode there (it is counted unfinished), which saves replaying a stuck policy to the step limit.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
import torch as th

import sb3_rirl.experiments.zoo as zoo
from sb3_rirl.experiments.args import int_at_least


def episode_record(
    model: object,
    env: gym.Env,
    seed: int,
    deterministic: bool,
    stall: int = 1000,
    stop_at_stall: bool = False,
) -> dict[str, float]:
    """One test episode: finished, steps, step of the last new tag, unread/partial racks, unread tags,
    collisions, the longest run of blocked steps and where the first ``stall``-step run began (-1: none)."""
    obs, _ = env.reset(seed=seed)
    state, start, steps, last_new = None, np.ones(1, bool), 0, 0
    base = env.unwrapped
    read_before, collisions_before, run, longest, stalled_at = 0, 0, 0, 0, -1
    while True:
        action, state = model.predict(obs, state=state, episode_start=start, deterministic=deterministic)
        obs, _, terminated, truncated, info = env.step(action)
        start[:], steps = False, steps + 1
        if info["tags_read"] > read_before:
            read_before, last_new = info["tags_read"], steps
        run = run + 1 if info["collisions"] > collisions_before else 0
        collisions_before, longest = info["collisions"], max(longest, run)
        if run == stall and stalled_at < 0:
            stalled_at = steps - stall + 1
        if terminated or truncated or (stop_at_stall and stalled_at >= 0):
            break
    tags_read = base.snapshot().tags_read  # (racks, tags per rack)
    per_rack, full = tags_read.sum(axis=1), tags_read.shape[1]
    return {
        "finished": float(terminated),
        "steps": float(steps),
        "last_new_tag_step": float(last_new),
        "unread_racks": float((per_rack == 0).sum()),
        "partial_racks": float(((per_rack > 0) & (per_rack < full)).sum()),
        "unread_tags": float(per_rack.size * full - per_rack.sum()),
        "collisions": float(info["collisions"]),
        "longest_blocked_run": float(longest),
        "stalled_at_step": float(stalled_at),
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("model")
    parser.add_argument("--algo", default="rirl")
    parser.add_argument("--env", default="RFIDStoreSmall-v0")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--eval-seed", type=int, default=10_000)
    parser.add_argument("--deterministic", action="store_true")
    parser.add_argument(
        "--stall", type=int_at_least(1), default=1000, help="blocked steps in a row that make a stall"
    )
    parser.add_argument("--stop-at-stall", action="store_true", help="end a stalled episode there")
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    zoo.register_envs()
    model = zoo.get_algo(args.algo).load(args.model, device="cpu")
    env = gym.make(args.env)
    rows = [
        episode_record(model, env, args.eval_seed + i, args.deterministic, args.stall, args.stop_at_stall)
        for i in range(args.episodes)
    ]
    failed = [r for r in rows if not r["finished"]]
    done = [r["steps"] for r in rows if r["finished"]]
    print(
        f"{args.model}: {len(done)}/{len(rows)} finished",
        f"(median {np.median(done):.0f} steps)" if done else "",
    )
    stalled = [r["stalled_at_step"] for r in rows if r["stalled_at_step"] >= 0]
    runs = np.array([r["longest_blocked_run"] for r in rows])
    print(
        f"  stalled ({args.stall} blocked steps in a row): {len(stalled)}/{len(rows)}",
        f"(first stall from step {min(stalled):.0f}, median {np.median(stalled):.0f})" if stalled else "",
    )
    print(f"  longest blocked run per episode: median {np.median(runs):.0f}, max {runs.max():.0f}")
    if failed:
        keys = (
            "last_new_tag_step",
            "unread_racks",
            "partial_racks",
            "unread_tags",
            "collisions",
            "longest_blocked_run",
        )
        for key in keys:
            values = np.array([r[key] for r in failed])
            print(f"  unfinished: {key} median {np.median(values):.1f}, mean {values.mean():.2f}")
        hist = np.bincount(np.array([r["unread_tags"] for r in failed], dtype=int))
        nonzero = {k: n for k, n in enumerate(hist.tolist()) if n}
        print(f"  unfinished: episodes by unread tags {nonzero}")


if __name__ == "__main__":
    main()

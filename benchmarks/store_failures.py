"""Why a trained policy fails to finish store episodes: what is left unread, and when it stopped reading.

    python benchmarks/store_failures.py runs/small_1m/runs/rirl/seed_0/zoo/rirl/RFIDStoreSmall-v0_1/RFIDStoreSmall-v0.zip \
        --algo rirl --env RFIDStoreSmall-v0 --episodes 100

For the unfinished test episodes (seeds ``--eval-seed`` + i, as ``rirl compare``) it prints the step of the
last newly read tag, how many racks were never read at all and how many only partly, the unread tags, and a
histogram of unread tags per episode. A histogram peaked at ``tags_per_rack`` means whole racks are missed
(exploration / memory); one peaked at 1-2 means racks are passed without dwelling long enough.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
import torch as th

import sb3_rirl.experiments.zoo as zoo


def episode_record(model: object, env: gym.Env, seed: int, deterministic: bool) -> dict[str, float]:
    """One test episode: finished, steps, step of the last new tag, unread/partial racks, unread tags."""
    obs, _ = env.reset(seed=seed)
    state, start, steps, last_new = None, np.ones(1, bool), 0, 0
    base = env.unwrapped
    read_before = 0
    while True:
        action, state = model.predict(obs, state=state, episode_start=start, deterministic=deterministic)
        obs, _, terminated, truncated, info = env.step(action)
        start[:], steps = False, steps + 1
        if info["tags_read"] > read_before:
            read_before, last_new = info["tags_read"], steps
        if terminated or truncated:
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
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("model")
    parser.add_argument("--algo", default="rirl")
    parser.add_argument("--env", default="RFIDStoreSmall-v0")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--eval-seed", type=int, default=10_000)
    parser.add_argument("--deterministic", action="store_true")
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    zoo.register_envs()
    model = zoo.get_algo(args.algo).load(args.model, device="cpu")
    env = gym.make(args.env)
    rows = [episode_record(model, env, args.eval_seed + i, args.deterministic) for i in range(args.episodes)]
    failed = [r for r in rows if not r["finished"]]
    done = [r["steps"] for r in rows if r["finished"]]
    print(
        f"{args.model}: {len(done)}/{len(rows)} finished",
        f"(median {np.median(done):.0f} steps)" if done else "",
    )
    if failed:
        for key in ("last_new_tag_step", "unread_racks", "partial_racks", "unread_tags", "collisions"):
            values = np.array([r[key] for r in failed])
            print(f"  unfinished: {key} median {np.median(values):.1f}, mean {values.mean():.2f}")
        hist = np.bincount(np.array([r["unread_tags"] for r in failed], dtype=int))
        print(f"  unfinished: episodes by unread tags {dict(enumerate(hist.tolist()))}")


if __name__ == "__main__":
    main()

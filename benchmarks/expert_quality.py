"""Quality of a registered store expert: success, steps to finish, collisions and wall time per preset.

    python benchmarks/expert_quality.py --presets RFIDStoreSmall-v0 RFIDStoreMedium-v0 --episodes 100 --seed 0
    python benchmarks/expert_quality.py --expert explorer --presets RFIDStoreSmall-v0 --episodes 100

``--expert`` picks the registered expert by name: ``scripted`` (the default, privileged) or ``explorer``
(observations only). Episode ``k`` of a preset resets the env with ``seed + k`` (the expert's noise generator
gets the same seed), so every figure can be re-measured exactly. Slow steps are those where the expert
commands a speed below ``store_failures.SLOW`` of v_max (it turns in place), with the mean |omega| there.
Wall times depend on the machine and its load.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import sb3_rirl  # noqa: F401  (registers the store ids)
from sb3_rirl.experts import DEFAULT_EXPERT, ExpertFactory, expert_names, get_expert

sys.path.insert(0, str(Path(__file__).resolve().parent))
from store_failures import is_slow  # noqa: E402  (one threshold for "slow" in every benchmark)

DEFAULT_PRESETS = ["RFIDStoreSmall-v0", "RFIDStoreMedium-v0", "RFIDStore-v0", "RFIDStoreDynamic-v0"]


def run_episode(
    env: gym.Env, seed: int, noise: float, factory: ExpertFactory | None = None
) -> dict[str, Any]:
    """One seeded expert episode: steps, success, collisions, tag fraction, wall and expert seconds, and the
    slow steps (``store_failures.is_slow``: turning in place) with their summed |omega|.

    ``factory``: the expert factory (default: the env id's ``scripted`` expert).
    """
    if factory is None:
        factory = _factory(env.spec.id if env.spec else None, DEFAULT_EXPERT)
    expert = factory(env, seed=seed, noise=noise)
    obs, info = env.reset(seed=seed)
    start = time.perf_counter()
    expert_time = 0.0
    steps, done, slow, slow_omega = 0, False, 0, 0.0
    while not done:
        t0 = time.perf_counter()
        action, _ = expert.predict(obs, episode_start=np.array([steps == 0]))
        expert_time += time.perf_counter() - t0
        if is_slow(action):
            slow, slow_omega = slow + 1, slow_omega + abs(float(np.asarray(action).reshape(-1)[1]))
        obs, _, terminated, truncated, info = env.step(action)
        steps += 1
        done = terminated or truncated
    return {
        "seed": seed,
        "steps": steps,
        "success": bool(info["is_success"]),
        "collisions": int(info["collisions"]),
        "tag_fraction": float(info["tags_read"]) / float(info["tags_total"]),
        "wall_s": time.perf_counter() - start,
        "expert_s": expert_time,
        "slow_steps": slow,
        "slow_abs_omega": slow_omega,
    }


def _factory(env_id: str | None, name: str) -> ExpertFactory:
    factory = get_expert(env_id, name)
    if factory is None:
        raise ValueError(f"no expert {name!r} registered for {env_id!r} (names: {expert_names(env_id)})")
    return factory


def summarise(
    env_id: str, episodes: list[dict[str, Any]], max_steps: int, expert: str = DEFAULT_EXPERT
) -> dict[str, Any]:
    """Aggregate figures of one preset's episodes."""
    steps = np.array([e["steps"] for e in episodes])
    success = np.array([e["success"] for e in episodes])
    finish = steps[success] if success.any() else np.array([np.nan])
    total_steps = int(steps.sum())
    slow = sum(e["slow_steps"] for e in episodes)
    return {
        "env_id": env_id,
        "expert": expert,
        "episodes": len(episodes),
        "max_steps": max_steps,
        "success_rate": float(success.mean()),
        "median_steps": float(np.median(finish)),
        "p95_steps": float(np.percentile(finish, 95)),
        "max_finish_steps": float(finish.max()),
        "mean_tag_fraction": float(np.mean([e["tag_fraction"] for e in episodes])),
        "collisions": int(sum(e["collisions"] for e in episodes)),
        "collisions_per_1000_steps": 1000.0 * sum(e["collisions"] for e in episodes) / max(total_steps, 1),
        "steps_total": total_steps,
        "wall_s": float(sum(e["wall_s"] for e in episodes)),
        "wall_s_per_episode": float(np.mean([e["wall_s"] for e in episodes])),
        "expert_us_per_step": 1e6 * sum(e["expert_s"] for e in episodes) / max(total_steps, 1),
        "slow_fraction": slow / max(total_steps, 1),
        "slow_mean_abs_omega": sum(e["slow_abs_omega"] for e in episodes) / max(slow, 1),
        "proposed_limit_3.5x": int(round(3.5 * float(np.median(finish)) / 50.0) * 50),
    }


def print_table(rows: list[dict[str, Any]]) -> None:
    """A Markdown table of the summaries."""
    header = (
        "| preset | expert | episodes | all tags read | median steps | p95 steps | max steps | collisions / 1k steps "
        "| slow steps (mean abs omega) | wall s / episode | expert us / step |"
    )
    print(header)
    print("|---" * (header.count("|") - 1) + "|")
    for r in rows:
        print(
            f"| {r['env_id']} | {r.get('expert', DEFAULT_EXPERT)} | {r['episodes']} | {100 * r['success_rate']:.0f}% | {r['median_steps']:.0f} "
            f"| {r['p95_steps']:.0f} | {r['max_finish_steps']:.0f} | {r['collisions_per_1000_steps']:.2f} "
            f"| {100 * r['slow_fraction']:.1f}% ({r['slow_mean_abs_omega']:.2f}) "
            f"| {r['wall_s_per_episode']:.2f} | {r['expert_us_per_step']:.0f} |"
        )


def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--presets", nargs="+", default=DEFAULT_PRESETS, help="registered store ids")
    parser.add_argument("--episodes", type=int, default=100, help="episodes per preset")
    parser.add_argument("--seed", type=int, default=0, help="episode k uses seed + k")
    parser.add_argument("--noise", type=float, default=0.0, help="expert action-noise std")
    parser.add_argument(
        "--expert",
        default=DEFAULT_EXPERT,
        help=f"registered expert name (default {DEFAULT_EXPERT!r}; the store ids also have 'explorer')",
    )
    parser.add_argument("--json", default=None, help="also write the summaries and episodes to this file")
    parser.add_argument("--progress", action="store_true", help="print one line per episode")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error("--episodes must be >= 1")
    rows, details = [], {}
    for env_id in args.presets:
        try:
            factory = _factory(env_id, args.expert)
        except ValueError as exc:
            parser.error(str(exc))
        env = gym.make(env_id)
        episodes = []
        for k in range(args.episodes):
            episodes.append(run_episode(env, args.seed + k, args.noise, factory))
            if args.progress:
                e = episodes[-1]
                print(
                    f"{env_id} seed {e['seed']}: steps {e['steps']} success {e['success']} "
                    f"collisions {e['collisions']} wall {e['wall_s']:.2f}s",
                    flush=True,
                )
        env.close()
        rows.append(summarise(env_id, episodes, env.spec.max_episode_steps if env.spec else -1, args.expert))
        details[env_id] = episodes
        if args.json:  # rewritten after every preset so a long run leaves partial results
            with open(args.json, "w") as f:
                json.dump({"args": vars(args), "summaries": rows, "episodes": details}, f, indent=1)
    print_table(rows)
    return rows


if __name__ == "__main__":
    main()

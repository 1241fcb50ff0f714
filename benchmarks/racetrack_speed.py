"""Single-env steps/s of ``RacetrackNoVel-v0`` with random actions and with the scripted expert.

Usage: ``python benchmarks/racetrack_speed.py --steps 3000``. Resets (frequent with random actions, which
leave the road within a few dozen steps) are included in the timing, as a learner would see them. For
comparison it also times highway-env's default ``racetrack-v1`` (OccupancyGrid, steering only) unless
``--no-baseline``. Timings on a shared machine are noisy: rerun to compare.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np

from sb3_rirl.envs.racetrack import ENV_ID, register
from sb3_rirl.experts import get_expert


def steps_per_second(
    env: gym.Env, policy: Callable[[np.ndarray], np.ndarray], steps: int, seed: int
) -> tuple[float, int]:
    """(steps/s, episodes finished) of ``steps`` env steps under ``policy``, resets included."""
    obs, _ = env.reset(seed=seed)
    episodes = 0
    start = time.perf_counter()
    for _ in range(steps):
        obs, _, terminated, truncated, _ = env.step(policy(obs))
        if terminated or truncated:
            obs, _ = env.reset()
            episodes += 1
    return steps / (time.perf_counter() - start), episodes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-baseline", action="store_true", help="skip highway-env's default racetrack-v1")
    args = parser.parse_args()
    register()
    env = gym.make(ENV_ID)
    env.action_space.seed(args.seed)
    sps, episodes = steps_per_second(env, lambda obs: env.action_space.sample(), args.steps, args.seed)
    print(f"{ENV_ID} random actions: {sps:8.1f} steps/s ({episodes} episodes ended)")
    expert = get_expert(ENV_ID)(env, seed=args.seed)
    sps, episodes = steps_per_second(env, lambda obs: expert.predict(obs)[0], args.steps, args.seed)
    print(f"{ENV_ID} expert:         {sps:8.1f} steps/s ({episodes} episodes ended)")
    if not args.no_baseline:
        import highway_env

        gym.register_envs(highway_env)
        base = gym.make("racetrack-v1")
        base.action_space.seed(args.seed)
        sps, episodes = steps_per_second(base, lambda obs: base.action_space.sample(), args.steps, args.seed)
        print(
            f"racetrack-v1 (highway-env default) random actions: {sps:8.1f} steps/s ({episodes} episodes ended)"
        )


if __name__ == "__main__":
    main()

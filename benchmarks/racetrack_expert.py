"""Evaluate the scripted racetrack expert on seeded episodes of ``RacetrackNoVel-v0``.

Usage: ``python benchmarks/racetrack_expert.py --episodes 100 --seed 0`` (episode ``i`` is reset with seed
``seed + i``). Prints one line per episode and a summary: crash rate, off-road rate, success rate, mean return,
mean distance driven, mean episode length and steps/s.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

from sb3_rirl.envs.racetrack import ENV_ID, HORIZON, register
from sb3_rirl.experts import get_expert


def evaluate(
    episodes: int,
    seed: int,
    noise: float,
    horizon: int,
    other_vehicles: int | None = None,
    verbose: bool = True,
) -> dict[str, float]:
    """Run the expert for ``episodes`` seeded episodes; returns the summary statistics."""
    register()
    config = None if other_vehicles is None else {"other_vehicles": other_vehicles}
    env = gym.make(ENV_ID, horizon=horizon, config=config)
    expert = get_expert(ENV_ID)(env, seed=seed, noise=noise)
    returns, distances, lengths, crashed, off_road, success = [], [], [], [], [], []
    start, steps = time.perf_counter(), 0
    for i in range(episodes):
        obs, info = env.reset(seed=seed + i)
        episode_return, length, done = 0.0, 0, False
        while not done:
            action, _ = expert.predict(obs)
            obs, reward, terminated, truncated, info = env.step(action)
            episode_return += float(reward)
            length += 1
            done = terminated or truncated
        steps += length
        returns.append(episode_return)
        distances.append(info["distance"])
        lengths.append(length)
        crashed.append(info["crashed"])
        off_road.append(not info["on_road"])
        success.append(info["is_success"])
        if verbose:
            print(
                f"episode {i:3d} seed {seed + i:4d}: length {length:4d} return {episode_return:7.1f} "
                f"distance {info['distance']:7.1f} m crashed {info['crashed']} on_road {info['on_road']}",
                flush=True,
            )
    elapsed = time.perf_counter() - start
    env.close()
    return {
        "episodes": episodes,
        "crash_rate": float(np.mean(crashed)),
        "off_road_rate": float(np.mean(off_road)),
        "success_rate": float(np.mean(success)),
        "mean_return": float(np.mean(returns)),
        "std_return": float(np.std(returns)),
        "mean_distance": float(np.mean(distances)),
        "std_distance": float(np.std(distances)),
        "mean_length": float(np.mean(lengths)),
        "steps_per_second": steps / elapsed,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0, help="episode i is reset with seed + i")
    parser.add_argument("--noise", type=float, default=0.0, help="std of Gaussian action noise")
    parser.add_argument("--horizon", type=int, default=HORIZON)
    parser.add_argument(
        "--other-vehicles",
        type=int,
        default=None,
        help="highway-env other_vehicles (1 front car + up to N-1 random ones); default: the env's 1",
    )
    parser.add_argument("--quiet", action="store_true", help="print only the summary")
    args = parser.parse_args()
    summary = evaluate(
        args.episodes, args.seed, args.noise, args.horizon, args.other_vehicles, verbose=not args.quiet
    )
    print(
        "summary "
        + " ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in summary.items())
    )


if __name__ == "__main__":
    main()

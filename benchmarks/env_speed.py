"""Microseconds per env-step of the RFID store: single env, StoreVecEnv at several B, DummyVecEnv reference.

Also times the single ``RacetrackNoVel-v0`` env (highway-env benchmark; no batched version), which
``benchmarks/racetrack_speed.py`` measures in more detail (expert, highway-env's default for comparison).

Random actions (pre-drawn), auto-resets included. Each figure is the best of ``--repeats`` timed runs (the
most stable statistic on a shared machine), both wall-clock and this process's CPU time; on a machine shared
with other jobs the CPU-time figure is the better estimate of the speed on a dedicated core.

    python benchmarks/env_speed.py                       # all presets, 2000 steps per run
    python benchmarks/env_speed.py --presets RFIDStore-v0 --steps 5000 --batch-sizes 1 16 64
    python benchmarks/env_speed.py --presets RFIDStoreMedium-v0 --env-kwargs coverage_sectors:8   # with a sensor
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

import sb3_rirl  # noqa: F401  (registers the ids)
from sb3_rirl.envs import ENV_IDS, make_store_vec_env
from sb3_rirl.envs.racetrack import ENV_ID as RACETRACK_ID
from sb3_rirl.experiments.args import add_env_kwargs

TIMED_IDS = [*sorted(ENV_IDS), RACETRACK_ID]


def _time(run: Callable[[], None], repeats: int) -> tuple[float, float]:
    """Best wall-clock and best CPU seconds of ``repeats`` calls of ``run``."""
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        run()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return min(wall), min(cpu)


def single_env(env_id: str, steps: int, repeats: int, **kwargs: Any) -> tuple[float, float]:
    """us per step of ``gym.make(env_id, **kwargs)`` (with gymnasium's default wrappers)."""
    env = gym.make(env_id, **kwargs)
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, size=(steps, 2)).astype(np.float32)

    def run() -> None:
        for a in actions:
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()

    wall, cpu = _time(run, repeats)
    return wall / steps * 1e6, cpu / steps * 1e6


def vec_env(venv: VecEnv, steps: int, repeats: int) -> tuple[float, float]:
    """us per env-step of ``venv``."""
    n_envs = venv.num_envs
    venv.reset()
    actions = np.random.default_rng(0).uniform(-1, 1, size=(steps, n_envs, 2)).astype(np.float32)

    def run() -> None:
        for a in actions:
            venv.step(a)

    wall, cpu = _time(run, repeats)
    return wall / (steps * n_envs) * 1e6, cpu / (steps * n_envs) * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--presets", nargs="+", default=TIMED_IDS, help="registered ids to time")
    parser.add_argument("--steps", type=int, default=2000, help="steps per timed run")
    parser.add_argument("--batch-sizes", nargs="+", type=int, default=[1, 16, 64], help="StoreVecEnv sizes")
    parser.add_argument(
        "--repeats", type=int, default=3, help="timed runs per figure (best and median shown)"
    )
    parser.add_argument(
        "--dummy", type=int, default=16, help="also time a DummyVecEnv of this many envs (0: skip)"
    )
    add_env_kwargs(parser)
    args = parser.parse_args()
    kw = args.env_kwargs or {}
    unknown = [p for p in args.presets if p not in TIMED_IDS]
    if unknown:
        parser.error(f"unknown presets {unknown}; choose from {TIMED_IDS}")

    print("us per env-step (best of --repeats runs); env-steps/s from the CPU time")
    print(f"{'preset':22s} {'what':24s} {'wall us':>9s} {'CPU us':>9s} {'env-steps/s':>12s}")
    for env_id in args.presets:
        rows = [("single env (gym.make)", single_env(env_id, args.steps, args.repeats, **kw))]
        for b in args.batch_sizes if env_id in ENV_IDS else []:
            venv = make_store_vec_env(env_id, b, seed=0, **kw)
            rows.append((f"StoreVecEnv B={b}", vec_env(venv, max(args.steps // b, 50), args.repeats)))
        if args.dummy and env_id in ENV_IDS:
            dummy = DummyVecEnv([lambda env_id=env_id: gym.make(env_id, **kw)] * args.dummy)
            rows.append(
                (
                    f"DummyVecEnv x{args.dummy}",
                    vec_env(dummy, max(args.steps // args.dummy, 50), args.repeats),
                )
            )
        for what, (wall, cpu) in rows:
            print(f"{env_id:22s} {what:24s} {wall:9.1f} {cpu:9.1f} {1e6 / cpu:12,.0f}", flush=True)


if __name__ == "__main__":
    main()

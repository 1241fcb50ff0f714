"""Soak test: a long RIRL run on RFIDStoreDynamic-v0 that prints peak RSS every ``--every`` steps and checks
the logged values for NaN/inf.

    python benchmarks/soak.py                       # 200k steps, 16 envs (the reliability check)
    python benchmarks/soak.py --timesteps 20000     # a short look

It fails (exit 1) if peak RSS grows by more than ``--max-growth`` (10 %) after the first ``--settle`` steps
(20k), or if any logged value is not finite.
"""

from __future__ import annotations

import argparse
import math
import resource
import sys

import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import KVWriter, Logger

from sb3_rirl.envs import make_store_vec_env
from sb3_rirl.rirl import RIRL


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


class NonFinite(KVWriter):
    """Collects every logged key whose value is a non-finite number."""

    def __init__(self) -> None:
        self.bad: list[tuple[str, float]] = []

    def write(self, key_values: dict, key_excluded: dict, step: int = 0) -> None:
        for key, value in key_values.items():
            if isinstance(value, (int, float)) and not math.isfinite(value):
                self.bad.append((key, float(value)))


class RssProbe(BaseCallback):
    def __init__(self, every: int) -> None:
        super().__init__()
        self.every, self.next, self.points = every, every, []

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.next:
            self.points.append((self.num_timesteps, peak_rss_mib()))
            print(f"{self.num_timesteps:>8} steps: peak RSS {self.points[-1][1]:.0f} MiB", flush=True)
            self.next += self.every
        return True


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--timesteps", type=int, default=200_000)
    parser.add_argument("--n-envs", type=int, default=16)
    parser.add_argument("--every", type=int, default=10_000)
    parser.add_argument("--settle", type=int, default=20_000)
    parser.add_argument("--max-growth", type=float, default=0.10)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    th.set_num_threads(1)
    env = make_store_vec_env("RFIDStoreDynamic-v0", n_envs=args.n_envs, seed=args.seed)
    model = RIRL("MlpLstmPolicy", env, n_steps=256, batch_size=512, n_epochs=5, seed=args.seed)
    writer = NonFinite()
    model.set_logger(Logger(folder=None, output_formats=[writer]))
    probe = RssProbe(args.every)
    model.learn(args.timesteps, callback=probe)
    settled = [rss for steps, rss in probe.points if steps >= args.settle]
    growth = (settled[-1] - settled[0]) / settled[0] if len(settled) > 1 else 0.0
    print(f"peak RSS after {args.settle} steps: {settled[0] if settled else float('nan'):.0f} MiB -> "
          f"{settled[-1] if settled else float('nan'):.0f} MiB ({100 * growth:+.1f} %); "
          f"non-finite logged values: {len(writer.bad)}")  # fmt: skip
    ok = growth <= args.max_growth and not writer.bad
    print("OK" if ok else f"FAILED: {writer.bad[:5]}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

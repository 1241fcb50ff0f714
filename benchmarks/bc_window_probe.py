"""BC window length / start for the BC auxiliary loss (small nets, RFIDStoreSmall-v0; docs/tuning.md Study 3).

    python benchmarks/bc_window_probe.py VARIANT SEED STEPS ['{"bc_window_length": 128, "bc_batch_size": 4}']

``"episode_starts": true`` in the JSON overrides makes every demonstration window start at an episode's
first step (whole episodes when the window is at least as long), instead of uniformly over all steps.
Prints one JSON line: training seconds and, per mode, tags read, full-scan rate, median steps, collisions.
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np
import torch

import sb3_rirl.cloning as bcm
from sb3_rirl.envs import make_store_vec_env
from sb3_rirl.experiments.evaluation import evaluate
from sb3_rirl.rirl import RIRL

BASE = dict(
    n_steps=128,
    batch_size=256,
    n_epochs=4,
    learning_rate=3e-4,
    n_demo_episodes=50,
    policy_kwargs=dict(lstm_hidden_size=64, net_arch=dict(pi=[128, 128], vf=[128, 128])),
    discriminator_kwargs=dict(lstm_hidden_size=64, net_arch=[64, 64]),
    bc_coef=3.0,
    bc_n_updates=16,
)


def episode_start_windows(demos, n, length, rng, obs_fn=lambda o: o, returns=None) -> bcm.SequenceBatch:
    """``bcm.demo_windows`` with every window starting at the first step of a random episode."""
    ends = np.cumsum(demos.episode_lengths)
    first = (ends - demos.episode_lengths)[rng.integers(0, len(ends), size=int(n))]
    index = first[:, None] + np.arange(int(length))[None, :]
    mask = index < ends[np.searchsorted(ends, first, side="right")][:, None]
    index = np.where(mask, index, 0)
    return bcm._demo_batch(demos, index, mask, np.ones(int(n), np.float32), returns, obs_fn)


def main() -> None:
    torch.set_num_threads(1)
    variant, seed, steps = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    extra = json.loads(sys.argv[4]) if len(sys.argv) > 4 else {}
    if extra.pop("episode_starts", False):
        bcm.demo_windows = episode_start_windows
    env = make_store_vec_env("RFIDStoreSmall-v0", n_envs=8, seed=seed)
    model = RIRL("MlpLstmPolicy", env, seed=seed, **{**BASE, **extra})
    start = time.time()
    model.learn(steps)
    out = {"variant": variant, "seed": seed, "steps": steps, "extra": sys.argv[4:] or None}
    out["train_seconds"] = round(time.time() - start, 1)
    _, summaries = evaluate(model, "RFIDStoreSmall-v0", n_episodes=50, seed=900000, n_envs=10)
    for mode, s in summaries.items():
        out[mode] = {
            "tags_read": round(1 - s["mean_unscanned_pct"] / 100, 3),
            "full_scan": s["full_scan_rate"],
            "median_steps": s["median_steps"],
            "coll_per_1000": round(s["collisions_per_1000_steps"], 1),
        }
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()

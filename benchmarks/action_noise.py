"""How much does a trained policy's test score rest on its action noise? Its sampled test episodes with the
Gaussian's standard deviation scaled down.

    python benchmarks/action_noise.py runs/X/runs/rirl/seed_0/zoo/rirl/RFIDStoreMediumCoverage-v0_1 \\
        --env RFIDStoreMediumCoverage-v0 --episodes 50 --scales 1 0.5 0.25 0

Runs the test episodes of ``rirl compare`` (seeds ``--eval-seed`` + i,
:func:`sb3_rirl.experiments.evaluation.evaluate_model`) once per scale ``s``: sampled actions from the
policy's Gaussian with its state-independent ``log_std`` moved by ``log s`` (``s = 1``: the policy as tested
sampled; ``s = 0``: the mean action, as tested deterministic). Prints the policy's standard deviation
and, per scale, the full-scan rate, the median steps of finished episodes and the episodes stuck against an
obstacle (more than 500 collisions). Box actions with a state-independent ``log_std`` only (no gSDE).
"""

from __future__ import annotations

import argparse
import contextlib
import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import torch as th

from sb3_rirl.experiments.args import int_at_least
from sb3_rirl.experiments.evaluation import evaluate_model, load_model, summarize


@contextlib.contextmanager
def noise_scaled(model: Any, scale: float) -> Iterator[None]:
    """``model``'s policy with its action standard deviation multiplied by ``scale`` > 0, restored after."""
    log_std = getattr(model.policy, "log_std", None)
    if not isinstance(log_std, th.nn.Parameter) or getattr(model, "use_sde", False):
        raise ValueError("action_noise needs a Gaussian policy with a state-independent log_std (no gSDE)")
    if not scale > 0:
        raise ValueError(f"the noise scale must be > 0 (0 is the mean action), got {scale}")
    saved = log_std.detach().clone()
    with th.no_grad():
        log_std.add_(math.log(scale))
    try:
        yield
    finally:
        with th.no_grad():
            log_std.copy_(saved)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("model", help="a saved model (zip) or an rl-zoo3 run folder")
    parser.add_argument("--env", required=True)
    parser.add_argument("--algo", default=None, help="default: named by the rl-zoo3 path")
    parser.add_argument("--episodes", type=int_at_least(1), default=50)
    parser.add_argument("--eval-seed", type=int_at_least(0), default=10_000)
    parser.add_argument("--scales", type=float, nargs="+", default=[1.0, 0.5, 0.25, 0.0])
    parser.add_argument("--n-envs", type=int_at_least(1), default=8)
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    model, normalize = load_model(args.model, args.env, args.algo)
    std = np.exp(model.policy.log_std.detach().cpu().numpy())
    print(
        f"{args.model} on {args.env}: {args.episodes} test episodes from seed {args.eval_seed}; std {std.round(3)}"
    )
    print(
        f"{'std scale':>9s} {'full-scan %':>11s} {'median steps (finished)':>23s} {'> 500 collisions':>16s}"
    )
    for scale in args.scales:
        deterministic = scale == 0
        with contextlib.nullcontext() if deterministic else noise_scaled(model, scale):
            episodes = evaluate_model(
                model,
                args.env,
                args.episodes,
                args.eval_seed,
                deterministic,
                args.n_envs,
                normalize_obs=normalize,
            )
        s = summarize(episodes)
        median = s["median_steps_finished"]
        print(
            f"{scale:9.2f} {100 * s['full_scan_rate']:11.1f} {'-' if math.isnan(median) else f'{median:.0f}':>23s} "
            f"{sum(e.collisions > 500 for e in episodes):16d}",
            flush=True,
        )


if __name__ == "__main__":
    main()

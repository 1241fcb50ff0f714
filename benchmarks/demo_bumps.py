"""What store demonstrations do on their bumped steps: the expert's answer to a collision.

    rirl demos --env RFIDStoreMediumCoverage-v0 --episodes 50 --seed 0 --noise 0.6 --out demos_noise0.6.npz
    python benchmarks/demo_bumps.py demos_noise0.6.npz [more.npz ...]

A bumped step is one whose observation carries the env's bump flag (the last move was blocked). For each
file it prints the steps, the bumped steps per 1,000 steps, what the stored action does on them in the
classes of ``store_failures.recovery`` (back off / turn / push on, the figures that script prints for a
policy's mean action), and how often the step after a bumped one is bumped again. The noise-free scripted
expert never bumps; with action noise its episodes show collisions and its answers to them.
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np
from store_failures import RECOVERIES, recovery

from sb3_rirl.demos import Demonstrations
from sb3_rirl.envs.world import ObservationLayout


def bump_figures(demos: Demonstrations) -> dict[str, Any]:
    """Bumped-step figures of one store dataset (its recorded ``env_config`` says where the bump flag is)."""
    config = demos.metadata.get("env_config") or {}
    fields = ("n_rays", "odometry", "coverage_sectors", "coverage_far")
    if not all(k in config for k in fields):
        raise ValueError(
            f"the demonstrations' env_config lacks {[k for k in fields if k not in config]}: not recorded from a store env"
        )
    layout = ObservationLayout(*(config[k] for k in fields))
    env_id = demos.metadata.get("env_id")
    obs, actions = demos.transitions()
    if obs.ndim != 2 or obs.shape[1] != layout.size:
        raise ValueError(f"observations of shape {obs.shape[1:]}, {env_id}'s have ({layout.size},)")
    bumped = obs[:, layout.bump] > 0.5
    last = np.zeros(len(obs), dtype=bool)
    for s in demos.episode_slices:
        last[s.stop - 1] = True
    after = np.flatnonzero(bumped & ~last) + 1
    kinds = [recovery(a) for a in actions[bumped]]
    n = int(bumped.sum())
    return {
        "steps": len(obs),
        "bumped": n,
        "bumped_per_1k": 1000.0 * n / len(obs),
        **{kind: (kinds.count(kind) / n if n else float("nan")) for kind in RECOVERIES},
        "bumped_again": float(bumped[after].mean()) if after.size else float("nan"),
    }


def _share(x: float) -> str:
    return "-" if np.isnan(x) else f"{x:.0%}"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("demos", nargs="+", help="saved Demonstrations (.npz) of a store env")
    args = parser.parse_args(argv)
    print("| file | noise | steps | bumped steps (per 1k) | back / turn / push | bumped again next step |")
    print("|---|---|---|---|---|---|")
    for path in args.demos:
        demos = Demonstrations.load(path)
        f = bump_figures(demos)
        shares = " / ".join(_share(f[k]) for k in RECOVERIES)
        print(
            f"| {path} | {demos.metadata.get('noise', 0.0)} | {f['steps']} | {f['bumped']} ({f['bumped_per_1k']:.1f}) "
            f"| {shares} | {_share(f['bumped_again'])} |"
        )


if __name__ == "__main__":
    main()

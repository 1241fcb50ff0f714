"""Does a trained recurrent policy use its memory? Its test episodes with the LSTM state reset every k steps.

    python benchmarks/memory_ablation.py runs/medium_3m_C/runs/rirl/seed_0/zoo/rirl/RFIDStoreMedium-v0_1 \\
        --env RFIDStoreMedium-v0 --episodes 50 --resets 0 256 64 16 4 1

Runs the test episodes of ``rirl compare`` (seeds ``--eval-seed`` + i, 8 envs side by side,
:func:`sb3_rirl.experiments.evaluation.evaluate_model`) once per ``--resets`` value ``k``: the policy's
LSTM state is zeroed at every k-th step of each episode, exactly as SB3 zeroes it at an episode start
(``episode_start=True`` in ``predict``), so a step sees at most the last ``k`` steps of its episode
(``0``: never reset, the policy as it was tested). ``k = 1`` leaves a memoryless policy: each action from
the current observation alone. If the full-scan rate holds up to small ``k``, the policy does not use
what its LSTM could remember beyond ``k`` steps; if it falls, the memory carries what it needs.

``--reset-on-bump`` adds a row per mode with the state zeroed instead at every step whose observation has
the store's bump flag set (the move before was blocked): during a blocked run the policy then acts from
the state it starts an episode with, as a memoryless policy would. If its stalls against obstacles go,
they come from the states its LSTM reaches in a long blocked run.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

import numpy as np
import torch as th

from sb3_rirl.envs.world import OBS_BUMP
from sb3_rirl.experiments.args import int_at_least
from sb3_rirl.experiments.evaluation import evaluate_model, load_model, summarize


class _StateResets:
    """``model`` whose recurrent state is zeroed in ``predict`` at episode starts and wherever
    :meth:`resets` says (it passes ``episode_start=True`` there); everything else is the model's."""

    def __init__(self, model: Any) -> None:
        self.model = model

    def resets(self, observation: Any, start: np.ndarray) -> np.ndarray:
        """The envs whose state is zeroed at this step, given the ones that start an episode."""
        raise NotImplementedError

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, Any]:
        n_envs = (
            len(observation) if not isinstance(observation, dict) else len(next(iter(observation.values())))
        )
        start = np.ones(n_envs, bool) if episode_start is None else np.asarray(episode_start, bool).copy()
        reset = self.resets(observation, start)
        return self.model.predict(observation, state=state, episode_start=reset, deterministic=deterministic)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.model, name)


class ResetEvery(_StateResets):
    """The state zeroed at every ``k``-th step of each env's episode.

    Counts the steps per env from the ``episode_start`` flags it is given (a flag restarts the count), and
    resets where the count reaches a multiple of ``k``.
    """

    def __init__(self, model: Any, k: int) -> None:
        if k < 1:
            raise ValueError(f"reset interval k must be >= 1, got {k}")
        super().__init__(model)
        self.k = k
        self._steps: np.ndarray | None = None

    def resets(self, observation: Any, start: np.ndarray) -> np.ndarray:
        if self._steps is None or len(self._steps) != len(start):
            self._steps = np.zeros(len(start), dtype=int)
        self._steps[start] = 0
        reset = start | ((self._steps > 0) & (self._steps % self.k == 0))
        self._steps += 1
        return reset


class ResetOnBump(_StateResets):
    """The state zeroed at every step whose observation has the bump flag set (index ``OBS_BUMP`` of the
    flat store observation, or of its ``"obs"`` key), and at episode starts."""

    def __init__(self, model: Any, index: int = OBS_BUMP) -> None:
        super().__init__(model)
        self.index = index

    def resets(self, observation: Any, start: np.ndarray) -> np.ndarray:
        flat = observation["obs"] if isinstance(observation, dict) else observation
        return start | (np.asarray(flat)[:, self.index] > 0.5)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("model", help="a saved model (zip) or an rl-zoo3 run folder")
    parser.add_argument("--env", default="RFIDStoreMedium-v0")
    parser.add_argument("--algo", default=None, help="default: named by the rl-zoo3 path")
    parser.add_argument("--episodes", type=int_at_least(1), default=50)
    parser.add_argument("--eval-seed", type=int_at_least(0), default=10_000)
    parser.add_argument(
        "--resets", type=int_at_least(0), nargs="+", default=[0, 256, 64, 16, 4, 1], help="k; 0: never"
    )
    parser.add_argument("--modes", nargs="+", choices=["stochastic", "deterministic"], default=["stochastic"])
    parser.add_argument("--n-envs", type=int_at_least(1), default=8)
    parser.add_argument(
        "--reset-on-bump",
        action="store_true",
        help="also: the state zeroed at every bumped step (store envs)",
    )
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    th.set_num_threads(1)
    model, normalize = load_model(args.model, args.env, args.algo)
    if not hasattr(model.policy, "lstm_actor"):
        raise SystemExit(f"{args.model}: not a recurrent policy (no LSTM state to reset)")
    print(f"{args.model} on {args.env}: {args.episodes} test episodes from seed {args.eval_seed}")
    print(
        f"{'reset every':>11s} {'mode':13s} {'full-scan %':>11s} {'mean unscanned %':>16s} {'median steps (finished)':>23s}"
        f" {'> 500 collisions':>16s}"
    )
    for mode in args.modes:
        for k in [*args.resets, *(["bump"] if args.reset_on_bump else [])]:
            policy = model if k == 0 else ResetOnBump(model) if k == "bump" else ResetEvery(model, int(k))
            episodes = evaluate_model(
                policy, args.env, args.episodes, args.eval_seed, mode == "deterministic", args.n_envs,
                normalize_obs=normalize,
            )  # fmt: skip
            s = summarize(episodes)
            median = s["median_steps_finished"]
            print(
                f"{'never' if k == 0 else 'on bump' if k == 'bump' else k:>11} {mode:13s} {100 * s['full_scan_rate']:11.1f} "
                f"{s['mean_unscanned_pct']:16.1f} {'-' if math.isnan(median) else f'{median:.0f}':>23s} "
                f"{sum(e.collisions > 500 for e in episodes):16d}",
                flush=True,
            )


if __name__ == "__main__":
    main()

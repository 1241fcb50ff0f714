"""A policy on the expert's own states: drive the store with the registered expert and ask a trained policy,
step by step, what it would do there (teacher forcing), split by the expert's slow and driving steps.

    python benchmarks/teacher_forcing.py MODEL.zip --algo rirl_tuned --env RFIDStore-v0 --episodes 5

The policy sees the expert's observations with its own recurrent state carried through the episode, so the
figures say how well it imitates the expert where the expert goes, not where the policy itself would go
(``store_failures.py`` measures that). A slow step has |v| < ``store_failures.SLOW`` (0.05 v_max). On the
expert's turns (|omega| > ``store_failures.TURN``) the script counts how often the policy's omega has the
expert's sign. Episode ``k`` resets with ``eval_seed + k`` and the expert gets the same seed, as in
``expert_quality.py``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th

from sb3_rirl.experiments import zoo
from sb3_rirl.experts import DEFAULT_EXPERT, ExpertFactory, env_id, expert_names, get_expert

sys.path.insert(0, str(Path(__file__).resolve().parent))
from store_failures import SLOW, TURN  # noqa: E402  (one threshold for "slow" in every benchmark)


def expert_factory(env: str | None, expert: str) -> ExpertFactory:
    """The factory of ``env``'s registered expert ``expert``; a clear error naming the registered ones if none."""
    factory = get_expert(env, name=expert)
    if factory is None:
        raise ValueError(f"{env} has no registered expert {expert!r}; registered: {expert_names(env)}")
    return factory


def forced_episode(
    model: Any, env: gym.Env, seed: int, expert: str = DEFAULT_EXPERT, deterministic: bool = True
) -> np.ndarray:
    """One expert-driven episode: rows ``(expert v, expert omega, policy v, policy omega)`` per step, where
    the policy's action is its answer to the expert's observation (it never acts)."""
    teacher = expert_factory(env_id(env), expert)(env, seed=seed, noise=0.0)
    obs, _ = env.reset(seed=seed)
    state, start, rows = None, np.ones(1, bool), []
    while True:
        taught, _ = teacher.predict(obs, episode_start=start.copy())
        own, state = model.predict(obs, state=state, episode_start=start, deterministic=deterministic)
        rows.append(np.r_[np.asarray(taught, float).reshape(-1), np.asarray(own, float).reshape(-1)])
        obs, _, terminated, truncated, _ = env.step(taught)
        start[:] = False
        if terminated or truncated:
            return np.asarray(rows)


def _mean(values: np.ndarray) -> float:
    return float(np.mean(values)) if len(values) else float("nan")


def summarise(rows: np.ndarray) -> dict[str, dict[str, float]]:
    """Per kind of expert step (``slow``, ``driving``): steps, the expert's mean v and |omega|, the policy's
    mean v, share of slow steps and |omega|, sign agreement on the expert's turns, the correlation of the
    two omegas and their mean absolute difference (NaN where a kind has too few steps)."""
    out = {}
    slow = np.abs(rows[:, 0]) < SLOW
    for kind, mask in (("slow", slow), ("driving", ~slow)):
        v_e, w_e, v_p, w_p = rows[mask].T
        turn = np.abs(w_e) > TURN
        both_vary = len(w_e) > 1 and np.std(w_e) > 0 and np.std(w_p) > 0
        out[kind] = {
            "steps": float(mask.sum()),
            "expert_v": _mean(v_e),
            "expert_abs_omega": _mean(np.abs(w_e)),
            "policy_v": _mean(v_p),
            "policy_slow_share": _mean(np.abs(v_p) < SLOW),
            "policy_abs_omega": _mean(np.abs(w_p)),
            "expert_turns": float(turn.sum()),
            "turn_sign_agreement": _mean(np.sign(w_p[turn]) == np.sign(w_e[turn])),
            "omega_corr": float(np.corrcoef(w_e, w_p)[0, 1]) if both_vary else float("nan"),
            "omega_abs_error": _mean(np.abs(w_p - w_e)),
        }
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("model", help="a saved model .zip")
    parser.add_argument("--algo", default="rirl", help="the zoo algo name that loads the model")
    parser.add_argument("--env", default="RFIDStoreSmall-v0")
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--eval-seed", type=int, default=10_000)
    parser.add_argument("--expert", default=DEFAULT_EXPERT, help="the registered expert that drives")
    parser.add_argument("--sampled", action="store_true", help="the policy's sampled actions, not its mean")
    parser.add_argument("--json", type=Path, help="also write the figures here")
    args = parser.parse_args(argv)
    zoo.register_envs()
    try:
        expert_factory(args.env, args.expert)
    except ValueError as err:
        parser.error(f"--expert: {err}")
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    th.set_num_threads(1)
    model = zoo.get_algo(args.algo).load(args.model, device="cpu")
    env = gym.make(args.env)
    rows = np.concatenate(
        [
            forced_episode(model, env, args.eval_seed + k, args.expert, not args.sampled)
            for k in range(args.episodes)
        ]
    )
    figures = summarise(rows)
    print(
        f"{args.model}: {'sampled' if args.sampled else 'mean'} action on {args.expert}'s states, {args.episodes} episodes"
    )
    print(
        "| expert steps | steps | expert v | expert abs omega | policy v | policy slow | policy abs omega "
        "| turn sign agrees | omega corr | omega abs error |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for kind, f in figures.items():
        print(
            f"| {kind} | {f['steps']:.0f} | {f['expert_v']:.3f} | {f['expert_abs_omega']:.3f} | {f['policy_v']:.3f} "
            f"| {f['policy_slow_share']:.1%} | {f['policy_abs_omega']:.3f} | {f['turn_sign_agreement']:.1%} "
            f"(of {f['expert_turns']:.0f}) | {f['omega_corr']:.2f} | {f['omega_abs_error']:.3f} |"
        )
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()

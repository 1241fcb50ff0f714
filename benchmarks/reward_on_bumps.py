"""How an adversarial model's discriminator scores collisions: the imitation reward ``r_im`` of its own sampled
steps on the store, split by what each step does about a blocked move.

    python benchmarks/reward_on_bumps.py MODEL.zip --algo rirl --env RFIDStoreMediumCoverage-v0 --rollouts 6

The model collects ``--rollouts`` rollouts (its ``n_steps`` on ``--n-envs`` batched stores seeded ``--seed``)
through its own ``learn()`` with the policy and D frozen, and D scores each rollout as in training (its reward
form; no running normalisation or clipping). A step ``t`` is classed by the bump flag of its observation
(the move before was blocked) and of the next one (its own move was blocked):

- ``hit``: unbumped, its move blocked (the step that runs into an obstacle);
- ``pushed on``: bumped, and its move blocked again (the answer that stalls);
- ``freed``: bumped, its move not blocked (the answer that gets away);
- ``other``: neither.

The last step of each rollout and episode has no next observation and is left out.
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np
import torch as th

from sb3_rirl.envs import make_store_vec_env
from sb3_rirl.envs import world as W
from sb3_rirl.experiments import zoo
from sb3_rirl.experiments.args import add_env_kwargs, int_at_least
from sb3_rirl.gail_recurrent import imitation_reward

KINDS = ("hit", "pushed on", "freed", "other")


def classify(bump: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """Per step ``(n_steps, n_envs)``: the index into ``KINDS``, or -1 where step ``t + 1`` is missing or a reset."""
    kind = np.full(bump.shape, -1, dtype=np.int64)
    now, nxt = bump[:-1], bump[1:]
    classed = np.select([~now & nxt, now & nxt, now & ~nxt], [0, 1, 2], default=3)
    kind[:-1] = np.where(starts[1:], -1, classed)
    return kind


def score_steps(model: Any, rollouts: int) -> tuple[np.ndarray, np.ndarray]:
    """``(r_im, kind)`` of every step of ``rollouts`` frozen rollouts of ``model`` (flattened, in step order)."""
    scored: list[tuple[np.ndarray, np.ndarray]] = []
    score_rollout = model.score_rollout

    def score(buffer: Any) -> np.ndarray:
        logits = score_rollout(buffer)
        bump = buffer.observations[..., W.OBS_BUMP] > 0.5
        kind = classify(bump, buffer.episode_starts.astype(bool))
        scored.append((imitation_reward(logits, model.reward_form), kind))
        return logits

    # frozen: no PPO update, no D update (the rollouts are still relabelled and their returns computed)
    model.score_rollout, model.train, model.train_discriminator = score, lambda: None, lambda buffer: {}
    try:
        steps = rollouts * model.n_steps * model.n_envs
        model.learn(total_timesteps=steps, reset_num_timesteps=False)
    finally:
        for name in ("score_rollout", "train", "train_discriminator"):
            del model.__dict__[name]
    return np.concatenate([r.reshape(-1) for r, _ in scored]), np.concatenate(
        [k.reshape(-1) for _, k in scored]
    )


def summarise(r_im: np.ndarray, kind: np.ndarray) -> dict[str, dict[str, float]]:
    """Per kind: how many steps, their mean and median ``r_im``."""
    out = {}
    for i, name in enumerate(KINDS):
        r = r_im[kind == i]
        out[name] = {
            "steps": float(r.size),
            "mean": float(r.mean()) if r.size else float("nan"),
            "median": float(np.median(r)) if r.size else float("nan"),
        }
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("model")
    parser.add_argument("--algo", default="rirl")
    parser.add_argument("--env", default="RFIDStoreSmall-v0")
    parser.add_argument("--rollouts", type=int_at_least(1), default=6)
    parser.add_argument("--n-envs", type=int_at_least(1), default=8)
    parser.add_argument("--seed", type=int, default=123)
    add_env_kwargs(parser)
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    zoo.register_envs()
    env = make_store_vec_env(args.env, n_envs=args.n_envs, seed=args.seed, **(args.env_kwargs or {}))
    model = zoo.get_algo(args.algo).load(args.model, env=env, device="cpu")
    if not hasattr(model, "score_rollout"):
        parser.error(f"--algo {args.algo} has no discriminator: pass an adversarial algorithm's model")
    r_im, kind = score_steps(model, args.rollouts)
    print(f"{args.model}: {r_im.size} steps, reward form {model.reward_form}, mu {model.mu}")
    for name, f in summarise(r_im, kind).items():
        print(f"  {name:>9}: {f['steps']:6.0f} steps, r_im mean {f['mean']:7.3f}, median {f['median']:7.3f}")


if __name__ == "__main__":
    main()

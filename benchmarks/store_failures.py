"""Why a trained policy fails to finish store episodes: what is left unread, and when it stopped reading.

    python benchmarks/store_failures.py runs/small_1m/runs/rirl/seed_0/zoo/rirl/RFIDStoreSmall-v0_1/RFIDStoreSmall-v0.zip \
        --algo rirl --env RFIDStoreSmall-v0 --episodes 100

For the unfinished test episodes (seeds ``--eval-seed`` + i, as ``rirl compare``) it prints the step of the
last newly read tag, how many racks were never read at all and how many only partly, the unread tags, and a
histogram of unread tags per episode. A histogram peaked at ``tags_per_rack`` means whole racks are missed
(exploration / memory); one peaked at 1-2 means racks are passed without dwelling long enough.

Stalls: an episode *stalls* when the robot is blocked by an obstacle ``--stall`` steps in a row (it keeps
driving into it; a blocked step is one the env counts as a collision). ``--stop-at-stall`` ends such an
episode there (it is counted unfinished), which saves replaying a stuck policy to the step limit.
``--kick W`` instead answers each stall with ``--kick-steps`` steps of turning in place at omega = W (the
policy still observes them, so its LSTM state runs on) and then hands control back: whether the policy
finishes once unstuck tells a stall that costs the episode from a policy that is lost anyway.
Slow steps: those where the policy commands a speed below ``SLOW`` of v_max (turning in place, or
creeping); a kick's steps count the policy's own command, not the kick's.
Longer episodes: ``--max-steps N`` replays the test episodes with an episode limit of N steps in place of the
preset's (the observation carries no clock, so the policy cannot tell) and also counts those finished within
the preset's own limit: whether the unfinished episodes are slow ones or lost ones. ``--env-kwargs``: the env
kwargs the model was trained with (e.g. ``coverage_sectors:8``); a model whose observation does not fit the
env is refused with both shapes.
Bumped steps: those whose observation carries the env's bump flag (the last move was blocked). On them the
script records what the policy's *mean* action does (also when the episode is driven by sampled actions):
back off (v < -``SLOW``), turn (|omega| > ``TURN``) or push on (the rest): whether the policy has learned
to recover from a collision or leans on its action noise to get free.
"""

from __future__ import annotations

import argparse
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th

import sb3_rirl.experiments.zoo as zoo
from sb3_rirl.envs import get_config, make_env
from sb3_rirl.experiments.args import add_env_kwargs, int_at_least

#: a commanded |v| below this fraction of v_max is a slow step
SLOW = 0.05
#: a commanded |omega| above this (normalised) is a turn
TURN = 0.1
#: what a mean action does on a bumped step, in the order :func:`recovery` tests them
RECOVERIES = ("back", "turn", "push")


def is_slow(action: np.ndarray) -> bool:
    """Whether a store action ``(v, omega)`` (normalised) commands a speed below ``SLOW`` of v_max."""
    return abs(float(np.asarray(action).reshape(-1)[0])) < SLOW


def recovery(action: np.ndarray) -> str:
    """What a store action ``(v, omega)`` does against an obstacle: ``"back"`` off, ``"turn"`` or ``"push"`` on."""
    v, omega = (float(x) for x in np.asarray(action).reshape(-1)[:2])
    return "back" if v < -SLOW else "turn" if abs(omega) > TURN else "push"


def episode_record(
    model: object,
    env: gym.Env,
    seed: int,
    deterministic: bool,
    stall: int = 1000,
    stop_at_stall: bool = False,
    kick: float | None = None,
    kick_steps: int = 10,
) -> dict[str, float]:
    """One test episode: finished, steps, step of the last new tag, unread/partial racks, unread tags,
    collisions, the longest run of blocked steps, where the first ``stall``-step run began (-1: none),
    slow steps, the kicks given, and the bumped steps with what the mean action does on them
    (``bumped_back`` / ``bumped_turn`` / ``bumped_push``, see :func:`recovery`): with ``kick``, every stall is
    followed by ``kick_steps`` steps of ``(v, omega) = (0, kick)`` in place of the policy's action."""
    if stop_at_stall and kick is not None:
        raise ValueError("stop_at_stall ends a stalled episode, kick continues it: pass one of them")
    obs, _ = env.reset(seed=seed)
    state, start, steps, last_new = None, np.ones(1, bool), 0, 0
    base = env.unwrapped
    read_before, collisions_before, run, longest, stalled_at = 0, 0, 0, 0, -1
    slow, kicks, kicking = 0, 0, 0
    bump_at = base.obs_layout.bump
    bumped = dict.fromkeys(RECOVERIES, 0)
    while True:
        before = state
        action, state = model.predict(obs, state=state, episode_start=start, deterministic=deterministic)
        slow += is_slow(action)  # the policy's own command
        if obs[bump_at]:
            mean = action if deterministic else model.predict(obs, before, start, deterministic=True)[0]
            bumped[recovery(mean)] += 1
        if kicking:
            action, kicking = np.array([0.0, kick], dtype=np.float32), kicking - 1
        obs, _, terminated, truncated, info = env.step(action)
        start[:], steps = False, steps + 1
        if info["tags_read"] > read_before:
            read_before, last_new = info["tags_read"], steps
        run = run + 1 if info["collisions"] > collisions_before else 0
        collisions_before, longest = info["collisions"], max(longest, run)
        if run == stall:
            if stalled_at < 0:
                stalled_at = steps - stall + 1
            if kick is not None:  # a kick never collides (v = 0), so the run ends with it
                kicking, kicks = kick_steps, kicks + 1
        if terminated or truncated or (stop_at_stall and stalled_at >= 0):
            break
    tags_read = base.snapshot().tags_read  # (racks, tags per rack)
    per_rack, full = tags_read.sum(axis=1), tags_read.shape[1]
    return {
        "finished": float(terminated),
        "steps": float(steps),
        "last_new_tag_step": float(last_new),
        "unread_racks": float((per_rack == 0).sum()),
        "partial_racks": float(((per_rack > 0) & (per_rack < full)).sum()),
        "unread_tags": float(per_rack.size * full - per_rack.sum()),
        "collisions": float(info["collisions"]),
        "longest_blocked_run": float(longest),
        "stalled_at_step": float(stalled_at),
        "slow_steps": float(slow),
        "kicks": float(kicks),
        "bumped_steps": float(sum(bumped.values())),
        **{f"bumped_{kind}": float(n) for kind, n in bumped.items()},
    }


def replay_env(parser: argparse.ArgumentParser, model: Any, env_id: str, kwargs: dict[str, Any]) -> gym.Env:
    """``make_env(env_id, **kwargs)``, or a parser error naming both shapes if ``model`` observes another."""
    env = make_env(env_id, **kwargs)
    if model.observation_space.shape != env.observation_space.shape:
        parser.error(
            f"the model observes shape {model.observation_space.shape}, {env_id} with env kwargs {kwargs} "
            f"gives {env.observation_space.shape}: pass the env kwargs it was trained with (--env-kwargs)"
        )
    return env


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("model")
    parser.add_argument("--algo", default="rirl")
    parser.add_argument("--env", default="RFIDStoreSmall-v0")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--eval-seed", type=int, default=10_000)
    parser.add_argument("--deterministic", action="store_true")
    parser.add_argument(
        "--stall", type=int_at_least(1), default=1000, help="blocked steps in a row that make a stall"
    )
    after = parser.add_mutually_exclusive_group()
    after.add_argument("--stop-at-stall", action="store_true", help="end a stalled episode there")
    after.add_argument(
        "--kick", type=float, default=None, metavar="OMEGA", help="after each stall, turn in place at OMEGA"
    )
    parser.add_argument("--kick-steps", type=int_at_least(1), default=10, help="steps of each kick")
    parser.add_argument("--progress", action="store_true", help="print one line per episode")
    parser.add_argument(
        "--max-steps", type=int_at_least(1), default=None, help="episode limit in place of the preset's"
    )
    add_env_kwargs(parser)
    args = parser.parse_args(argv)
    if args.kick is not None and not -1.0 <= args.kick <= 1.0:
        parser.error(f"--kick: omega is a normalised action in [-1, 1], got {args.kick}")
    th.set_num_threads(1)
    zoo.register_envs()
    model = zoo.get_algo(args.algo).load(args.model, device="cpu")
    kwargs = dict(args.env_kwargs or {})
    if args.max_steps is not None:
        kwargs["max_steps"] = args.max_steps
    env = replay_env(parser, model, args.env, kwargs)
    rows = []
    for i in range(args.episodes):
        rows.append(
            episode_record(
                model,
                env,
                args.eval_seed + i,
                args.deterministic,
                args.stall,
                args.stop_at_stall,
                kick=args.kick,
                kick_steps=args.kick_steps,
            )
        )
        if args.progress:
            print(f"  episode {i} (seed {args.eval_seed + i}): {rows[-1]}", flush=True)
    failed = [r for r in rows if not r["finished"]]
    done = [r["steps"] for r in rows if r["finished"]]
    print(
        f"{args.model}: {len(done)}/{len(rows)} finished",
        f"(median {np.median(done):.0f} steps)" if done else "",
    )
    if args.max_steps is not None:
        limit = get_config(args.env, **(args.env_kwargs or {})).max_steps
        print(f"  finished within the preset's {limit} steps: {sum(s <= limit for s in done)}/{len(rows)}")
        if done:
            q = np.percentile(done, [10, 25, 50, 75, 90])
            print(
                "  steps of the finished episodes, percentiles 10/25/50/75/90: "
                + " / ".join(f"{x:.0f}" for x in q)
            )
    stalled = [r["stalled_at_step"] for r in rows if r["stalled_at_step"] >= 0]
    runs = np.array([r["longest_blocked_run"] for r in rows])
    print(
        f"  stalled ({args.stall} blocked steps in a row): {len(stalled)}/{len(rows)}",
        f"(first stall from step {min(stalled):.0f}, median {np.median(stalled):.0f})" if stalled else "",
    )
    print(f"  longest blocked run per episode: median {np.median(runs):.0f}, max {runs.max():.0f}")
    slow = sum(r["slow_steps"] for r in rows) / sum(r["steps"] for r in rows)
    print(f"  slow steps (the policy commands |v| < {SLOW} v_max): {slow:.1%} of all steps")
    n_bumped = sum(r["bumped_steps"] for r in rows)
    if n_bumped:
        shares = ", ".join(
            f"{kind} {sum(r[f'bumped_{kind}'] for r in rows) / n_bumped:.0%}" for kind in RECOVERIES
        )
        print(f"  bumped steps: {n_bumped:.0f}; the mean action there: {shares}")
    if args.kick is not None:
        kicks = np.array([r["kicks"] for r in rows])
        print(
            f"  kicks (omega {args.kick}, {args.kick_steps} steps each): {kicks.sum():.0f} in all, "
            f"{(kicks > 0).sum()} episodes kicked, {sum(r['finished'] for r in rows if r['kicks']):.0f} of them finished"
        )
    if failed:
        keys = (
            "last_new_tag_step",
            "unread_racks",
            "partial_racks",
            "unread_tags",
            "collisions",
            "longest_blocked_run",
        )
        for key in keys:
            values = np.array([r[key] for r in failed])
            print(f"  unfinished: {key} median {np.median(values):.1f}, mean {values.mean():.2f}")
        hist = np.bincount(np.array([r["unread_tags"] for r in failed], dtype=int))
        nonzero = {k: n for k, n in enumerate(hist.tolist()) if n}
        print(f"  unfinished: episodes by unread tags {nonzero}")


if __name__ == "__main__":
    main()

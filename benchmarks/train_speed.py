"""Training speed of stock RecurrentPPO, the fast recurrent policy, RIRL, PPO and IADRL on one config.

Every algorithm gets the same env, rollout size, minibatch size, epochs and paper-size networks
(LSTM 128 for the recurrent ones, three 512-unit layers for actor and critic), runs ``--warmup`` rollouts
untimed (demonstration recording, allocation) and then ``--rollouts`` timed ones. It prints fps, the ratio
to stock RecurrentPPO, where the time went, and a forward+backward micro-benchmark of the LSTM sequence
path (sb3-contrib's loop vs :func:`sb3_rirl.networks.recurrent.process_sequence`) on training-like minibatches.

    python benchmarks/train_speed.py                               # RFIDStoreSmall-v0, 8 envs, n_steps 256
    python benchmarks/train_speed.py --env CartPoleNoVel-v1 --rollouts 1 --algos recurrent_ppo recurrent_ppo_fast

RIRL and IADRL are included when ``sb3_rirl`` provides them. Timings on a shared machine are noisy.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import functools
import importlib
import os
import platform
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from sb3_contrib import RecurrentPPO
from sb3_contrib.common.recurrent.buffers import RecurrentRolloutBuffer
from sb3_contrib.common.recurrent.policies import (
    RecurrentActorCriticPolicy,
    RecurrentMultiInputActorCriticPolicy,
)
from sb3_contrib.common.recurrent.type_aliases import RecurrentRolloutBufferSamples
from stable_baselines3 import PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import VecEnv
from torch import nn

from sb3_rirl.experts import get_expert
from sb3_rirl.networks.policies import PAPER_POLICY_KWARGS, MlpLstmPolicy, MultiInputLstmPolicy
from sb3_rirl.networks.recurrent import (
    MaskedRecurrentDictRolloutBuffer,
    MaskedRecurrentRolloutBuffer,
    process_sequence,
    use_padding_mask,
)

ALGO_NAMES = [
    "recurrent_ppo",
    "recurrent_ppo_fast",
    "recurrent_ppo_fast_mask",
    "rirl_mu1",
    "rirl",
    "ppo",
    "iadrl",
]
BASELINE = "recurrent_ppo"


def find_algorithm(name: str) -> type[BaseAlgorithm] | None:
    """``sb3_rirl.<NAME>`` or ``sb3_rirl.<name>.<NAME>``, or None when not (yet) available."""
    for module_name, attribute in [("sb3_rirl", name.upper()), (f"sb3_rirl.{name}", name.upper())]:
        try:
            algo = getattr(importlib.import_module(module_name), attribute, None)
        except ImportError:
            continue
        if algo is not None:
            return algo
    return None


def make_env(env_id: str, n_envs: int, seed: int, max_steps: int | None = None) -> VecEnv:
    """The store VecEnv for RFID store ids, a DummyVecEnv (rl_zoo3 ids included) otherwise."""
    if env_id.startswith("RFIDStore"):
        from sb3_rirl.envs import make_store_vec_env

        overrides = {} if max_steps is None else {"max_steps": max_steps}
        return make_store_vec_env(env_id, n_envs=n_envs, seed=seed, **overrides)
    import rl_zoo3.import_envs  # noqa: F401  (registers the NoVel ids)
    from stable_baselines3.common.env_util import make_vec_env

    env_kwargs = None if max_steps is None else {"max_episode_steps": max_steps}
    return make_vec_env(env_id, n_envs=n_envs, seed=seed, env_kwargs=env_kwargs)


def build_model(name: str, env: VecEnv, args: argparse.Namespace) -> BaseAlgorithm | None:
    """The model for one benchmark entry on the shared config; None when its algorithm is missing."""
    is_dict = isinstance(env.observation_space, spaces.Dict)
    common: dict[str, Any] = {
        "n_steps": args.n_steps,
        "batch_size": args.batch_size,
        "n_epochs": args.n_epochs,
        "seed": args.seed,
        "device": "cpu",
        "verbose": 0,
    }
    recurrent_kwargs = copy.deepcopy(PAPER_POLICY_KWARGS)
    mlp_kwargs = {"net_arch": copy.deepcopy(PAPER_POLICY_KWARGS["net_arch"])}
    stock_policy = RecurrentMultiInputActorCriticPolicy if is_dict else RecurrentActorCriticPolicy
    fast_policy = MultiInputLstmPolicy if is_dict else MlpLstmPolicy
    lstm_name = "MultiInputLstmPolicy" if is_dict else "MlpLstmPolicy"
    mlp_name = "MultiInputPolicy" if is_dict else "MlpPolicy"
    if name == "recurrent_ppo":
        return RecurrentPPO(stock_policy, env, policy_kwargs=recurrent_kwargs, **common)
    if name in ("recurrent_ppo_fast", "recurrent_ppo_fast_mask"):
        model = RecurrentPPO(fast_policy, env, policy_kwargs=recurrent_kwargs, **common)
        if name.endswith("_mask"):
            use_padding_mask(model)
        return model
    if name == "ppo":
        return PPO(mlp_name, env, policy_kwargs=mlp_kwargs, **common)
    algo = find_algorithm(name.removesuffix("_mu1"))
    if algo is None:
        print(f"{name:24s} skipped: not importable from sb3_rirl")
        return None
    if get_expert(args.env) is None:
        print(f"{name:24s} skipped: no registered expert for {args.env} to record demonstrations with")
        return None
    if name in ("rirl_mu1", "rirl"):
        mu = {"mu": 1.0} if name == "rirl_mu1" else {}
        model = algo(lstm_name, env, policy_kwargs=recurrent_kwargs, **mu, **common)
        if args.mask_rirl:
            use_padding_mask(model)
        return model
    if name == "iadrl":
        return algo(mlp_name, env, policy_kwargs=mlp_kwargs, **common)
    raise ValueError(f"unknown algorithm {name!r}; choose from {ALGO_NAMES}")


# CPU seconds of this process: with one torch thread this is the run's own cost, much less disturbed than
# wall time when other jobs share the cores.
clock = time.process_time


class PhaseTimer:
    """CPU seconds in the model's collect_rollouts, the base class's collection inside it, and train."""

    def __init__(self) -> None:
        self.seconds = {"collect": 0.0, "base_collect": 0.0, "train": 0.0}

    def wrap(self, key: str, fn: Callable) -> Callable:
        @functools.wraps(fn)
        def timed(*args: Any, **kwargs: Any) -> Any:
            start = clock()
            try:
                return fn(*args, **kwargs)
            finally:
                self.seconds[key] += clock() - start

        return timed

    @contextlib.contextmanager
    def attach(self, model: BaseAlgorithm) -> Iterator[PhaseTimer]:
        """Time the outer ``collect_rollouts`` and ``train`` of ``model`` and its base class's collection.

        The difference between the outer and the base collection is what an algorithm adds after the
        environment steps (for RIRL/IADRL: discriminator training, scoring and relabelling).
        """
        base = RecurrentPPO if isinstance(model, RecurrentPPO) else OnPolicyAlgorithm
        original = base.__dict__["collect_rollouts"]
        base.collect_rollouts = self.wrap("base_collect", original)
        model.collect_rollouts = self.wrap("collect", model.collect_rollouts)
        model.train = self.wrap("train", model.train)
        try:
            yield self
        finally:
            base.collect_rollouts = original
            del model.collect_rollouts, model.train


def discriminator_seconds(model: BaseAlgorithm) -> float | None:
    """Discriminator wall seconds reported by the model itself, if it keeps such a counter."""
    for attribute in ("disc_seconds_total", "discriminator_seconds", "discriminator_time"):
        value = getattr(model, attribute, None)
        if isinstance(value, (int, float)):
            return float(value)
    return None


def benchmark_algorithm(name: str, args: argparse.Namespace) -> dict[str, Any] | None:
    env = make_env(args.env, args.n_envs, args.seed, args.max_steps)
    model = build_model(name, env, args)
    if model is None:
        env.close()
        return None
    rollout_steps = args.n_steps * args.n_envs
    start = time.perf_counter()
    model.learn(args.warmup * rollout_steps)
    warmup = time.perf_counter() - start
    disc_before = discriminator_seconds(model)
    timer = PhaseTimer()
    with timer.attach(model):
        start, start_cpu = time.perf_counter(), clock()
        model.learn(args.rollouts * rollout_steps, reset_num_timesteps=False)
        wall, cpu = time.perf_counter() - start, clock() - start_cpu
    disc_after = discriminator_seconds(model)
    env.close()
    seconds = timer.seconds
    return {
        "name": name,
        "fps": args.rollouts * rollout_steps / cpu,
        "wall_fps": args.rollouts * rollout_steps / wall,
        "cpu": cpu,
        "wall": wall,
        "warmup": warmup,
        "env_collect": seconds["base_collect"],
        "added_after_collect": seconds["collect"] - seconds["base_collect"],
        "train": seconds["train"],
        "disc": None if disc_after is None or disc_before is None else disc_after - disc_before,
        "mask": isinstance(
            model.rollout_buffer, MaskedRecurrentRolloutBuffer | MaskedRecurrentDictRolloutBuffer
        ),
    }


def training_like_batches(
    args: argparse.Namespace, obs_dim: int, hidden: int, episode_length: int
) -> list[RecurrentRolloutBufferSamples]:
    """One epoch of minibatches from sb3-contrib's own buffer, filled with random data whose episodes last
    ``episode_length`` steps, each env at its own phase (as in a long run, envs out of step)."""
    rng = np.random.default_rng(args.seed)
    n_steps, n_envs = args.n_steps, args.n_envs
    buffer = RecurrentRolloutBuffer(
        n_steps,
        spaces.Box(-1.0, 1.0, (obs_dim,)),
        spaces.Box(-1.0, 1.0, (2,)),
        (n_steps, 1, n_envs, hidden),
        "cpu",
        n_envs=n_envs,
    )
    buffer.observations = rng.standard_normal(buffer.observations.shape).astype(np.float32)
    phase = rng.integers(episode_length, size=n_envs)
    buffer.episode_starts = ((np.arange(n_steps)[:, None] + phase) % episode_length == 0).astype(np.float32)
    for name in ("hidden_states_pi", "cell_states_pi", "hidden_states_vf", "cell_states_vf"):
        setattr(buffer, name, rng.standard_normal(buffer.hidden_state_shape).astype(np.float32))
    buffer.full = True
    set_random_seed(args.seed)  # the buffer draws its split point from the global numpy RNG
    return list(buffer.get(args.batch_size))


def micro_benchmark(
    args: argparse.Namespace, obs_dim: int, hidden: int, episode_length: int
) -> dict[str, float]:
    """CPU seconds per epoch of LSTM forward+backward over training-like minibatches, stock vs fast."""
    th.manual_seed(args.seed)
    lstm = nn.LSTM(obs_dim, hidden)
    batches = training_like_batches(args, obs_dim, hidden, episode_length)
    results: dict[str, float] = {}
    for label, fn in [("stock", RecurrentActorCriticPolicy._process_sequence), ("fast", process_sequence)]:
        best = float("inf")
        for _ in range(args.micro_repeats):
            start = clock()
            for batch in batches:
                output, (h_n, c_n) = fn(batch.observations, batch.lstm_states.pi, batch.episode_starts, lstm)
                (output.sum() + h_n.sum() + c_n.sum()).backward()
            best = min(best, clock() - start)
        results[label] = best
    results["with_reset"] = sum(bool(b.episode_starts.any()) for b in batches) / len(batches)
    results["n_batches"] = len(batches)
    return results


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--env", default="RFIDStoreSmall-v0", help="env id (RFIDStore* uses make_store_vec_env)"
    )
    parser.add_argument(
        "--max-steps", type=int, default=None, help="episode limit override (short episodes: more resets)"
    )
    parser.add_argument("--n-envs", type=int, default=8)
    parser.add_argument("--n-steps", type=int, default=256)
    parser.add_argument("--batch-size", type=int, default=128, help="minibatch size (RecurrentPPO's default)")
    parser.add_argument("--n-epochs", type=int, default=10)
    parser.add_argument("--warmup", type=int, default=1, help="untimed rollouts before timing")
    parser.add_argument("--rollouts", type=int, default=2, help="timed rollouts per algorithm")
    parser.add_argument("--algos", nargs="+", default=ALGO_NAMES, choices=ALGO_NAMES)
    parser.add_argument("--micro-repeats", type=int, default=3, help="0 skips the micro-benchmark")
    parser.add_argument(
        "--mask-rirl",
        action="store_true",
        help="apply sb3_rirl.networks.recurrent.use_padding_mask to the RIRL models",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    return parser.parse_args()


def main() -> None:
    args = parse_args()
    th.set_num_threads(args.threads)
    print(
        f"env={args.env} max_steps={args.max_steps or 'default'} n_envs={args.n_envs} n_steps={args.n_steps} batch_size={args.batch_size} "
        f"n_epochs={args.n_epochs} warmup={args.warmup} rollouts={args.rollouts} torch_threads={args.threads}\n"
        f"torch {th.__version__}, {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, "
        f"load average at start {os.getloadavg()[0]:.2f}"
    )
    results = []
    for name in args.algos:
        result = benchmark_algorithm(name, args)
        if result is None:
            continue
        results.append(result)
        print(
            f"{name:24s} {result['fps']:8.1f} fps (CPU), {result['wall_fps']:8.1f} fps (wall), "
            f"warm-up {result['warmup']:.1f} s",
            flush=True,
        )

    base_fps = next((r["fps"] for r in results if r["name"] == BASELINE), None)
    print(
        f"\n{'algorithm':24s} {'fps':>7s} {'x stock':>7s} {'wall fps':>8s} {'env s':>6s} {'after s':>7s} "
        f"{'train s':>7s} {'after %':>7s} {'D wall %':>8s} {'mask':>4s}"
    )
    for r in results:
        ratio = f"{r['fps'] / base_fps:7.2f}" if base_fps else f"{'-':>7s}"
        after_share = 100 * r["added_after_collect"] / r["cpu"]
        disc_share = f"{100 * r['disc'] / r['wall']:7.1f}%" if r["disc"] is not None else f"{'-':>8s}"
        print(
            f"{r['name']:24s} {r['fps']:7.1f} {ratio} {r['wall_fps']:8.1f} {r['env_collect']:6.1f} "
            f"{r['added_after_collect']:7.1f} {r['train']:7.1f} {after_share:6.1f}% {disc_share} "
            f"{'yes' if r['mask'] else 'no':>4s}"
        )
    print(
        "fps: timed env steps per CPU second of this process; wall fps: per wall second. env s / after s / train s:\n"
        "CPU seconds in the base class's collect_rollouts, in what the algorithm adds after it (discriminator\n"
        "training, scoring, relabelling) and in train(). after %: after s / total CPU s. D wall %: the model's own\n"
        "discriminator timer (disc_seconds_total) / wall s. mask: padded steps skipped in the MLP heads."
    )

    if args.micro_repeats > 0:
        env = make_env(args.env, 1, args.seed, args.max_steps)
        obs_dim = int(np.prod(env.observation_space.shape or (0,)))
        max_steps = args.max_steps or getattr(getattr(env, "config", None), "max_steps", None)
        if max_steps is None and hasattr(env, "envs"):
            max_steps = getattr(env.envs[0].spec, "max_episode_steps", None)
        env.close()
        hidden = PAPER_POLICY_KWARGS["lstm_hidden_size"]
        print(
            f"\nprocess_sequence forward+backward, LSTM {obs_dim}->{hidden}, one epoch of "
            f"{args.n_envs}x{args.n_steps} steps in minibatches of {args.batch_size} (CPU ms, best of "
            f"{args.micro_repeats}):"
        )
        for episode_length in sorted({int(max_steps or 400), 100, 25}, reverse=True):
            micro = micro_benchmark(args, obs_dim, hidden, episode_length)
            print(
                f"  episodes of {episode_length:4d} steps ({100 * micro['with_reset']:3.0f}% of minibatches "
                f"with a reset): sb3-contrib {1000 * micro['stock']:7.1f}, sb3_rirl {1000 * micro['fast']:6.1f}, "
                f"speed-up {micro['stock'] / micro['fast']:5.1f}x"
            )


if __name__ == "__main__":
    main()

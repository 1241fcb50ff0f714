"""Training speed of stock RecurrentPPO, the fast recurrent policy, RIRL, PPO and IADRL on one config.

Every algorithm gets the same env, rollout size, minibatch size, epochs and paper-size networks
(LSTM 128 for the recurrent ones, three 512-unit layers for actor and critic), runs ``--warmup`` rollouts
untimed (demonstration recording, allocation) and then ``--rollouts`` timed ones. It prints fps, the ratio
to stock RecurrentPPO, where the time went, and a forward+backward micro-benchmark of the LSTM sequence
path (sb3-contrib's loop vs :func:`sb3_rirl.recurrent.process_sequence`) on real training minibatches.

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
from sb3_contrib.common.recurrent.policies import (
    RecurrentActorCriticPolicy,
    RecurrentMultiInputActorCriticPolicy,
)
from stable_baselines3 import PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import VecEnv

from sb3_rirl.policies import PAPER_POLICY_KWARGS, MlpLstmPolicy, MultiInputLstmPolicy
from sb3_rirl.recurrent import (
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


def make_env(env_id: str, n_envs: int, seed: int) -> VecEnv:
    """The store VecEnv for RFID store ids, a DummyVecEnv (rl_zoo3 ids included) otherwise."""
    if env_id.startswith("RFIDStore"):
        from sb3_rirl.envs import make_store_vec_env

        return make_store_vec_env(env_id, n_envs=n_envs, seed=seed)
    import rl_zoo3.import_envs  # noqa: F401  (registers the NoVel ids)
    from stable_baselines3.common.env_util import make_vec_env

    return make_vec_env(env_id, n_envs=n_envs, seed=seed)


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


class PhaseTimer:
    """Seconds spent in the model's collect_rollouts, the base class's collection inside it, and train."""

    def __init__(self) -> None:
        self.seconds = {"collect": 0.0, "base_collect": 0.0, "train": 0.0}

    def wrap(self, key: str, fn: Callable) -> Callable:
        @functools.wraps(fn)
        def timed(*args: Any, **kwargs: Any) -> Any:
            start = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.seconds[key] += time.perf_counter() - start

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
    """Discriminator time reported by the model itself, if it keeps such a counter."""
    for attribute in ("disc_seconds_total", "discriminator_seconds", "discriminator_time"):
        value = getattr(model, attribute, None)
        if isinstance(value, (int, float)):
            return float(value)
    return None


def benchmark_algorithm(name: str, args: argparse.Namespace) -> dict[str, Any] | None:
    env = make_env(args.env, args.n_envs, args.seed)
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
        start = time.perf_counter()
        model.learn(args.rollouts * rollout_steps, reset_num_timesteps=False)
        wall = time.perf_counter() - start
    disc_after = discriminator_seconds(model)
    env.close()
    seconds = timer.seconds
    return {
        "name": name,
        "fps": args.rollouts * rollout_steps / wall,
        "wall": wall,
        "warmup": warmup,
        "env_collect": seconds["base_collect"],
        "added_after_collect": seconds["collect"] - seconds["base_collect"],
        "train": seconds["train"],
        "disc": None if disc_after is None or disc_before is None else disc_after - disc_before,
        "mask": isinstance(
            model.rollout_buffer, MaskedRecurrentRolloutBuffer | MaskedRecurrentDictRolloutBuffer
        ),
        "model": model,
    }


def micro_benchmark(model: RecurrentPPO, repeats: int) -> dict[str, float]:
    """Seconds per training epoch of LSTM forward+backward over the model's real buffer minibatches."""
    lstm = model.policy.lstm_actor
    set_random_seed(0)  # the buffer draws its split point from the global numpy RNG
    batches = list(model.rollout_buffer.get(model.batch_size))
    inputs = [
        (
            model.policy.extract_features(b.observations, model.policy.pi_features_extractor),
            b.lstm_states.pi,
            b.episode_starts,
        )
        for b in batches
    ]
    results = {}
    for label, fn in [("stock", RecurrentActorCriticPolicy._process_sequence), ("fast", process_sequence)]:
        best = float("inf")
        for _ in range(repeats):
            start = time.perf_counter()
            for features, states, starts in inputs:
                output, (h_n, c_n) = fn(features.detach(), states, starts, lstm)
                (output.sum() + h_n.sum() + c_n.sum()).backward()
            best = min(best, time.perf_counter() - start)
        results[label] = best
    lstm.zero_grad()
    results["n_batches"] = len(inputs)
    results["mean_seq_len"] = float(np.mean([b.mask.numel() / b.lstm_states.pi[0].shape[1] for b in batches]))
    return results


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--env", default="RFIDStoreSmall-v0", help="env id (RFIDStore* uses make_store_vec_env)"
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
        help="apply sb3_rirl.recurrent.use_padding_mask to the RIRL models",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    return parser.parse_args()


def main() -> None:
    args = parse_args()
    th.set_num_threads(args.threads)
    print(
        f"env={args.env} n_envs={args.n_envs} n_steps={args.n_steps} batch_size={args.batch_size} "
        f"n_epochs={args.n_epochs} warmup={args.warmup} rollouts={args.rollouts} torch_threads={args.threads}\n"
        f"torch {th.__version__}, {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, "
        f"load average at start {os.getloadavg()[0]:.2f}"
    )
    results = []
    for name in args.algos:
        result = benchmark_algorithm(name, args)
        if result is None:
            print(f"{name:24s} skipped: not importable from sb3_rirl")
            continue
        results.append(result)
        print(f"{name:24s} {result['fps']:8.1f} fps  (warm-up {result['warmup']:.1f} s)", flush=True)

    base_fps = next((r["fps"] for r in results if r["name"] == BASELINE), None)
    print(
        f"\n{'algorithm':20s} {'fps':>8s} {'x stock':>8s} {'env s':>7s} {'after s':>8s} {'train s':>8s} {'D share':>8s}"
    )
    for r in results:
        ratio = f"{r['fps'] / base_fps:8.2f}" if base_fps else f"{'-':>8s}"
        disc = r["disc"] if r["disc"] is not None else r["added_after_collect"]
        share = (
            f"{100 * disc / r['wall']:7.1f}%" if r["name"] in ("rirl", "rirl_mu1", "iadrl") else f"{'-':>8s}"
        )
        print(
            f"{r['name']:24s} {r['fps']:8.1f} {ratio} {r['env_collect']:7.1f} {r['added_after_collect']:8.1f} "
            f"{r['train']:8.1f} {share} {'yes' if r['mask'] else 'no':>5s}"
        )
    print(
        "env s: the base class's collect_rollouts; after s: what the algorithm adds after it (discriminator "
        "training, scoring, relabelling); D share: the model's own discriminator timer if it has one, else 'after s', "
        "as a share of the timed wall time; mask: padded steps skipped in the MLP heads (use_padding_mask)"
    )

    recurrent = [r for r in results if isinstance(r["model"], RecurrentPPO)]
    if args.micro_repeats > 0 and recurrent:
        micro = micro_benchmark(recurrent[0]["model"], args.micro_repeats)
        print(
            f"\nprocess_sequence forward+backward, one epoch of real minibatches ({micro['n_batches']} batches, "
            f"mean padded sequence length {micro['mean_seq_len']:.1f}), best of {args.micro_repeats}:\n"
            f"  sb3-contrib {1000 * micro['stock']:.1f} ms, sb3_rirl {1000 * micro['fast']:.1f} ms, "
            f"speed-up {micro['stock'] / micro['fast']:.1f}x"
        )


if __name__ == "__main__":
    main()

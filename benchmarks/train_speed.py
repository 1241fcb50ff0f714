"""Training speed of stock RecurrentPPO, the fast recurrent policy, RIRL, PPO and IADRL on one config.

Every algorithm gets the same env, rollout size, minibatch size, epochs and paper-size networks
(LSTM 128 for the recurrent ones, three 512-unit layers for actor and critic), runs ``--warmup`` rollouts
untimed (demonstration recording, allocation) and then ``--rollouts`` timed ones. It prints fps, the ratio
to stock RecurrentPPO, where the time went, and a forward+backward micro-benchmark of the LSTM sequence
path (sb3-contrib's loop vs :func:`sb3_rirl.networks.recurrent.process_sequence`) on training-like minibatches.

    python benchmarks/train_speed.py                               # RFIDStoreSmall-v0, 8 envs, n_steps 256
    python benchmarks/train_speed.py --env CartPoleNoVel-v1 --rollouts 1 --algos recurrent_ppo recurrent_ppo_fast

RIRL and IADRL are included when ``sb3_rirl`` provides them. Timings on a shared machine are noisy.

``--packaged``: the packaged configurations side by side instead of one hand-set config. Every algorithm
is built from its packaged YAML entry for ``--env`` (``sb3_rirl.hyperparams.load_hyperparams``, adversarial
keys through ``translate_adversarial``, ``policy_kwargs`` eval'd and schedules made as rl-zoo3 does;
n_timesteps / normalize / n_envs are dropped, the policy is the entry's), on
``make_store_vec_env(env_id, n_envs=N, seed=seed)`` for every N of ``--n-envs-list``. ``recurrent_ppo_stock``
is sb3-contrib's own RecurrentPPO with sb3-contrib's own ``MlpLstmPolicy`` and the hyperparameters of the
packaged ``ppo_lstm`` entry: the reference of the "x stock" column. Each (algo, n_envs) runs in a fresh
``spawn`` process (``--no-subprocess`` runs them in this one): ``--warmup`` untimed rollouts (they record the
demonstrations), then ``--rollouts`` timed rollouts+updates; fps = env steps / wall seconds of the timed
part (CPU fps beside it). ``--rss`` adds each measurement's peak RSS. ``--n-steps`` / ``--batch-size`` /
``--n-epochs`` / ``--demo-episodes`` override the YAML (smoke tests only: the figures are then not the
packaged configuration's).

    python benchmarks/train_speed.py --packaged --env RFIDStoreMedium-v0 --algos recurrent_ppo_stock ppo_lstm rirl rirl_tuned iadrl --n-envs-list 8 16 32 64 --rollouts 2
    python benchmarks/train_speed.py --packaged --env RFIDStore-v0 --algos rirl --n-envs-list 16 --rollouts 1 --rss
    python benchmarks/train_speed.py --packaged --env RFIDStoreSmall-v0 --algos recurrent_ppo_stock rirl iadrl --n-envs-list 2 --warmup 1 --rollouts 1 --n-steps 32 --batch-size 32 --demo-episodes 2 --rss  # smoke test
"""

from __future__ import annotations

import argparse
import concurrent.futures
import contextlib
import copy
import functools
import importlib
import json
import multiprocessing
import os
import platform
import resource
import sys
import time
import traceback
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

from sb3_rirl import recurrent_ppo
from sb3_rirl.algos import ADVERSARIAL_ALGOS, get_algo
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

#: ``--packaged``: the packaged configurations; ``recurrent_ppo_stock`` is sb3-contrib's RecurrentPPO + policy
#: with the ``ppo_lstm`` entry's hyperparameters
PACKAGED_ALGO_NAMES = ["recurrent_ppo_stock", "ppo_lstm", "rirl", "rirl_tuned", "iadrl"]
PACKAGED_BASELINE = "recurrent_ppo_stock"
#: the packaged entry each benchmark name reads
PACKAGED_SOURCE = {"recurrent_ppo_stock": "ppo_lstm"}
#: entry keys that are not constructor arguments (the policy is passed positionally)
PACKAGED_DROPPED_KEYS = ("n_timesteps", "normalize", "n_envs", "policy")
#: the issue's targets, on wall fps at the same n_envs
RIRL_VS_STOCK_TARGET = 3.0
RIRL_VS_IADRL_TARGET = 0.6
RSS_TARGET_MIB = 2048.0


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
    """CPU seconds in the model's collect_rollouts, the base class's collection inside it, and train (and the
    auxiliary behaviour-cloning updates inside train, for models that have them)."""

    def __init__(self) -> None:
        self.seconds = {"collect": 0.0, "base_collect": 0.0, "train": 0.0, "bc": 0.0}
        #: episode starts in the rollouts collected (the steps where the stock LSTM loop is triggered)
        self.episode_starts = 0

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
        timed_collect = self.wrap("collect", model.collect_rollouts)

        def collect(env: VecEnv, callback: Any, rollout_buffer: Any, n_rollout_steps: int) -> bool:
            complete = timed_collect(env, callback, rollout_buffer, n_rollout_steps)
            self.episode_starts += int(np.sum(rollout_buffer.episode_starts))
            return complete

        model.collect_rollouts = collect
        model.train = self.wrap("train", model.train)
        has_bc = hasattr(model, "train_behavior_cloning")
        if has_bc:
            model.train_behavior_cloning = self.wrap("bc", model.train_behavior_cloning)
        try:
            yield self
        finally:
            base.collect_rollouts = original
            del model.collect_rollouts, model.train
            if has_bc:
                del model.train_behavior_cloning


def discriminator_seconds(model: BaseAlgorithm) -> float | None:
    """Discriminator wall seconds reported by the model itself, if it keeps such a counter."""
    for attribute in ("disc_seconds_total", "discriminator_seconds", "discriminator_time"):
        value = getattr(model, attribute, None)
        if isinstance(value, (int, float)):
            return float(value)
    return None


def timed_learning(model: BaseAlgorithm, rollout_steps: int, warmup: int, rollouts: int) -> dict[str, Any]:
    """``warmup`` untimed rollouts+updates (``model.learn``), then ``rollouts`` timed ones (``learn`` continued
    with ``reset_num_timesteps=False``): CPU/wall fps of the timed part and where its time went."""
    start = time.perf_counter()
    model.learn(warmup * rollout_steps)
    warmup_wall = time.perf_counter() - start
    disc_before = discriminator_seconds(model)
    timer = PhaseTimer()
    with timer.attach(model):
        start, start_cpu = time.perf_counter(), clock()
        model.learn(rollouts * rollout_steps, reset_num_timesteps=False)
        wall, cpu = time.perf_counter() - start, clock() - start_cpu
    disc_after = discriminator_seconds(model)
    seconds = timer.seconds
    return {
        "fps": rollouts * rollout_steps / cpu,
        "wall_fps": rollouts * rollout_steps / wall,
        "cpu": cpu,
        "wall": wall,
        "warmup": warmup_wall,
        "env_collect": seconds["base_collect"],
        "added_after_collect": seconds["collect"] - seconds["base_collect"],
        "train": seconds["train"],
        "bc": seconds["bc"],
        "episode_starts": timer.episode_starts,
        "disc": None if disc_after is None or disc_before is None else disc_after - disc_before,
        "mask": isinstance(
            model.rollout_buffer, MaskedRecurrentRolloutBuffer | MaskedRecurrentDictRolloutBuffer
        ),
    }


def benchmark_algorithm(name: str, args: argparse.Namespace) -> dict[str, Any] | None:
    env = make_env(args.env, args.n_envs, args.seed, args.max_steps)
    model = build_model(name, env, args)
    if model is None:
        env.close()
        return None
    result = {"name": name, **timed_learning(model, args.n_steps * args.n_envs, args.warmup, args.rollouts)}
    env.close()
    return result


# ---------------------------------------------------------------------------------------------- --packaged
def packaged_hyperparams(name: str, args: argparse.Namespace) -> tuple[Any, dict[str, Any]]:
    """The policy and constructor keywords of benchmark entry ``name`` from its packaged YAML entry for
    ``args.env``, processed as rl-zoo3 + ``sb3_rirl.experiments.zoo`` do, with the command-line overrides."""
    import rl_zoo3.exp_manager as zoo_exp_manager
    from rl_zoo3.utils import get_class_by_name

    from sb3_rirl.experiments.zoo import translate_adversarial
    from sb3_rirl.hyperparams import load_hyperparams

    source = PACKAGED_SOURCE.get(name, name)
    hyperparams = translate_adversarial(source, load_hyperparams(source, args.env))
    policy = hyperparams.get("policy")
    if policy is None:
        raise ValueError(f"the packaged {source} entry for {args.env} names no policy")
    if isinstance(policy, str) and "." in policy:  # rl-zoo3: a dotted name is imported
        policy = get_class_by_name(policy)
    if isinstance(hyperparams.get("policy_kwargs"), str):  # rl-zoo3 evals it in its exp_manager's namespace
        hyperparams["policy_kwargs"] = eval(hyperparams["policy_kwargs"], dict(vars(zoo_exp_manager)))  # noqa: S307
    hyperparams = zoo_exp_manager.ExperimentManager._preprocess_schedules(hyperparams)
    if hyperparams.get("normalize"):
        print(f"note: {source} on {args.env} normalizes (VecNormalize) in its YAML; this benchmark does not")
    for key in PACKAGED_DROPPED_KEYS:
        hyperparams.pop(key, None)
    for key in ("n_steps", "batch_size", "n_epochs"):
        if getattr(args, key) is not None:
            hyperparams[key] = getattr(args, key)
    if (
        args.demo_episodes is not None
        and source in ADVERSARIAL_ALGOS
        and hyperparams.get("demonstrations") is None
    ):
        hyperparams["n_demo_episodes"] = args.demo_episodes
    # ours, not the reference: the models the --sequence-length / --policy-kwargs overrides apply to
    ours = name != PACKAGED_BASELINE and issubclass(get_algo(source), recurrent_ppo.RecurrentPPO)
    # read with getattr: the benchmarks that reuse this function pass only some of the options
    sequence_length, policy_kwargs = (
        getattr(args, "sequence_length", None),
        getattr(args, "policy_kwargs", None),
    )
    if ours and sequence_length is not None:
        hyperparams["sequence_length"] = sequence_length
    if ours and policy_kwargs:
        hyperparams["policy_kwargs"] = {
            **(hyperparams.get("policy_kwargs") or {}),
            **json.loads(policy_kwargs),
        }
    if args.discriminator_kwargs and source in ADVERSARIAL_ALGOS:
        hyperparams["discriminator_kwargs"] = {
            **(hyperparams.get("discriminator_kwargs") or {}),
            **json.loads(args.discriminator_kwargs),
        }
    return policy, hyperparams


def build_packaged_model(name: str, env: VecEnv, args: argparse.Namespace) -> BaseAlgorithm:
    """The packaged configuration of ``name`` on ``env``; ``recurrent_ppo_stock``: sb3-contrib's RecurrentPPO
    and its own LSTM policy with the ``ppo_lstm`` entry's hyperparameters."""
    policy, hyperparams = packaged_hyperparams(name, args)
    if name == PACKAGED_BASELINE:
        algo: type[BaseAlgorithm] = RecurrentPPO
        is_dict = isinstance(env.observation_space, spaces.Dict)
        policy = RecurrentMultiInputActorCriticPolicy if is_dict else RecurrentActorCriticPolicy
    else:
        algo = get_algo(name)
    return algo(policy, env, seed=args.seed, device=args.device, verbose=0, **hyperparams)


def peak_rss_mib() -> float:
    """Peak resident set size of this process so far, MiB (``ru_maxrss`` is KiB on Linux, bytes on macOS)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 2**20 if sys.platform == "darwin" else peak / 2**10


def measure_packaged(name: str, n_envs: int, args: argparse.Namespace) -> dict[str, Any]:
    """One (algo, n_envs) measurement of ``--packaged`` (the body of its subprocess)."""
    th.set_num_threads(args.threads)
    rss_start = peak_rss_mib()
    env = make_env(args.env, n_envs, args.seed, args.max_steps)
    try:
        model = build_packaged_model(name, env, args)
        n_steps = int(model.n_steps)
        result = timed_learning(model, n_steps * n_envs, args.warmup, args.rollouts)
        result.update(
            name=name,
            n_envs=n_envs,
            n_steps=n_steps,
            policy=f"{type(model.policy).__module__}.{type(model.policy).__name__}",
            rss_start=rss_start,
            rss=peak_rss_mib(),
        )
    finally:
        env.close()
    return result


def run_measurement(name: str, n_envs: int, args: argparse.Namespace) -> dict[str, Any]:
    """``measure_packaged`` in a fresh spawn process (its own peak RSS, no state from earlier measurements),
    or in this process with ``--no-subprocess``."""
    if args.no_subprocess:
        return measure_packaged(name, n_envs, args)
    context = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(max_workers=1, mp_context=context) as pool:
        return pool.submit(measure_packaged, name, n_envs, args).result()


def describe_packaged(name: str, args: argparse.Namespace) -> str:
    """One line with what the packaged configuration of ``name`` trains with (also validates the entry)."""
    policy, hp = packaged_hyperparams(name, args)
    if name == PACKAGED_BASELINE:
        policy = RecurrentActorCriticPolicy
    policy_name = policy if isinstance(policy, str) else f"{policy.__module__}.{policy.__name__}"
    keys = [
        "n_steps",
        "batch_size",
        "n_epochs",
        "sequence_length",
        "policy_kwargs",
        "mu",
        "reward_form",
        "bc_coef",
    ]
    keys += ["discriminator_kwargs", "n_demo_episodes"]
    settings = ", ".join(f"{k}={hp[k]}" for k in keys if k in hp)
    source = PACKAGED_SOURCE.get(name, name)
    return f"{name:20s} {source}.yml[{args.env}]: policy={policy_name}, {settings}"


def _ratio(value: float | None, reference: float | None) -> str:
    return f"{value / reference:6.2f}" if value is not None and reference else f"{'-':>6s}"


def main_packaged(args: argparse.Namespace) -> None:
    print(
        f"--packaged env={args.env} n_envs={args.n_envs_list} warmup={args.warmup} rollouts={args.rollouts} "
        f"torch_threads={args.threads} device={args.device} "
        f"{'in-process' if args.no_subprocess else 'one spawn process per measurement'}\n"
        f"torch {th.__version__}, {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, "
        f"load average at start {os.getloadavg()[0]:.2f}"
    )
    overrides = {
        k: getattr(args, k)
        for k in (
            "n_steps",
            "batch_size",
            "n_epochs",
            "demo_episodes",
            "max_steps",
            "sequence_length",
            "policy_kwargs",
        )
    }
    overrides = {k: v for k, v in overrides.items() if v is not None}
    if overrides:
        print(f"overrides of the packaged configuration (figures are NOT the packaged ones): {overrides}")
    for name in args.algos:
        print(describe_packaged(name, args))
    started = time.perf_counter()
    results: list[dict[str, Any]] = []
    for n_envs in args.n_envs_list:
        for name in args.algos:
            try:
                r = run_measurement(name, n_envs, args)
            except Exception as err:  # one failed measurement does not lose the others
                traceback.print_exc()
                print(f"{name:20s} n_envs={n_envs:3d} FAILED: {type(err).__name__}: {err}", flush=True)
                continue
            results.append(r)
            rss = f", peak RSS {r['rss']:.0f} MiB ({r['rss_start']:.0f} after imports)" if args.rss else ""
            print(
                f"{name:20s} n_envs={n_envs:3d} {r['wall_fps']:8.1f} fps (wall), {r['fps']:8.1f} fps (CPU), "
                f"warm-up {r['warmup']:.1f} s, timed {r['wall']:.1f} s{rss}",
                flush=True,
            )

    def fps_of(name: str, n_envs: int, key: str) -> float | None:
        return next((r[key] for r in results if r["name"] == name and r["n_envs"] == n_envs), None)

    header = (
        f"\n{'algorithm':20s} {'n_envs':>6s} {'fps':>8s} {'x stock':>7s} {'/IADRL':>6s} {'CPU fps':>8s} "
        f"{'x stock':>7s} {'/IADRL':>6s} {'env %':>6s} {'train %':>7s} {'BC %':>5s} {'D %':>5s} {'starts':>6s}"
    )
    print(header + (f" {'peak RSS MiB':>12s}" if args.rss else ""))
    for r in results:
        n = r["n_envs"]
        adversarial_rirl = r["name"] in ("rirl", "rirl_tuned")
        iadrl_wall = fps_of("iadrl", n, "wall_fps") if adversarial_rirl else None
        iadrl_cpu = fps_of("iadrl", n, "fps") if adversarial_rirl else None
        disc = f"{100 * r['disc'] / r['wall']:5.1f}" if r["disc"] is not None else f"{'-':>5s}"
        bc = f"{100 * r['bc'] / r['cpu']:5.1f}" if r["bc"] else f"{'-':>5s}"
        line = (
            f"{r['name']:20s} {n:6d} {r['wall_fps']:8.1f} "
            f"{_ratio(r['wall_fps'], fps_of(PACKAGED_BASELINE, n, 'wall_fps')):>7s} {_ratio(r['wall_fps'], iadrl_wall)} "
            f"{r['fps']:8.1f} {_ratio(r['fps'], fps_of(PACKAGED_BASELINE, n, 'fps')):>7s} {_ratio(r['fps'], iadrl_cpu)} "
            f"{100 * r['env_collect'] / r['cpu']:6.1f} {100 * r['train'] / r['cpu']:7.1f} {bc} {disc} "
            f"{r['episode_starts']:6d}"
        )
        print(line + (f" {r['rss']:12.0f}" if args.rss else ""))
    print(
        "fps: timed env steps per wall second (the issue's measure); CPU fps: per CPU second of the measuring\n"
        f"process. x stock: over {PACKAGED_BASELINE} (sb3-contrib RecurrentPPO + MlpLstmPolicy, ppo_lstm.yml's\n"
        "hyperparameters) at the same n_envs; /IADRL: rirl / rirl_tuned over iadrl at the same n_envs. env % /\n"
        "train %: CPU share of the base class's collect_rollouts / of train() (BC %: the auxiliary BC updates\n"
        "inside train). D %: the model's discriminator timer (disc_seconds_total: D training, scoring,\n"
        "relabelling, GAE) over the timed wall seconds. starts: episode starts in the timed rollouts (0: no\n"
        "minibatch has a reset, so sb3-contrib's per-step LSTM loop never runs and stock ~ fast path; lower\n"
        "--max-steps or more --warmup rollouts to time the regime with resets)."
        + (
            "\npeak RSS: ru_maxrss of the measuring process (warm-up, demonstration recording and timed part)"
            + (" - in-process: the peak of all measurements so far" if args.no_subprocess else "")
            if args.rss
            else ""
        )
    )

    print("\nTargets (wall fps, same n_envs):")
    n_checks = 0
    for n_envs in args.n_envs_list:
        stock, iadrl = fps_of(PACKAGED_BASELINE, n_envs, "wall_fps"), fps_of("iadrl", n_envs, "wall_fps")
        for name in ("rirl", "rirl_tuned"):
            fps = fps_of(name, n_envs, "wall_fps")
            if fps is None:
                continue
            checks = []
            if stock:
                met = "met" if fps / stock >= RIRL_VS_STOCK_TARGET else "NOT met"
                checks.append(f"{fps / stock:.2f}x stock (>= {RIRL_VS_STOCK_TARGET}x: {met})")
            if iadrl:
                met = "met" if fps / iadrl >= RIRL_VS_IADRL_TARGET else "NOT met"
                checks.append(f"{fps / iadrl:.2f}x IADRL (>= {RIRL_VS_IADRL_TARGET}x: {met})")
            if checks:
                n_checks += 1
                print(f"  {name:10s} n_envs={n_envs:3d}: " + ", ".join(checks))
    if n_checks == 0:
        print(f"  none to check: they need rirl / rirl_tuned beside {PACKAGED_BASELINE} and/or iadrl")
    if args.rss:
        for r in results:
            if r["name"] in ("rirl", "rirl_tuned") and r["n_envs"] == 16 and args.env == "RFIDStore-v0":
                met = "met" if r["rss"] <= RSS_TARGET_MIB else "NOT met"
                print(
                    f"  {r['name']:10s} n_envs= 16 RFIDStore-v0 peak RSS {r['rss']:.0f} MiB (<= 2 GiB: {met})"
                )
    print(f"\ntotal {time.perf_counter() - started:.0f} s wall")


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
    parser.add_argument(
        "--n-steps",
        type=int,
        default=None,
        help="rollout length per env (default 256; --packaged: the YAML's)",
    )
    parser.add_argument(
        "--batch-size",
        type=int,
        default=None,
        help="minibatch size (default 128, RecurrentPPO's; --packaged: the YAML's)",
    )
    parser.add_argument("--n-epochs", type=int, default=None, help="default 10; --packaged: the YAML's")
    parser.add_argument("--warmup", type=int, default=1, help="untimed rollouts before timing")
    parser.add_argument("--rollouts", type=int, default=2, help="timed rollouts per algorithm")
    parser.add_argument(
        "--algos",
        nargs="+",
        default=None,
        choices=sorted(set(ALGO_NAMES) | set(PACKAGED_ALGO_NAMES)),
        help=f"default: {' '.join(ALGO_NAMES)}; --packaged: {' '.join(PACKAGED_ALGO_NAMES)}",
    )
    parser.add_argument(
        "--packaged",
        action="store_true",
        help="build every algorithm from its packaged YAML entry for --env (see the module docstring)",
    )
    parser.add_argument(
        "--n-envs-list",
        type=int,
        nargs="+",
        default=None,
        help="--packaged: measure every algorithm at each of these n_envs (default: --n-envs)",
    )
    parser.add_argument(
        "--demo-episodes",
        type=int,
        default=None,
        help="--packaged: override the demonstration episodes the adversarial entries record (smoke tests)",
    )
    parser.add_argument(
        "--discriminator-kwargs",
        default=None,
        help="--packaged: a JSON object merged into the adversarial entries' discriminator_kwargs, e.g. "
        "'{\"gradient_penalty_interval\": 1}'",
    )
    parser.add_argument(
        "--policy-kwargs",
        default=None,
        help="--packaged: a JSON object merged into the policy_kwargs of the ppo_lstm / rirl / rirl_tuned "
        'models (not recurrent_ppo_stock), e.g. \'{"shared_lstm": true, "enable_critic_lstm": false}\'',
    )
    parser.add_argument(
        "--sequence-length",
        type=int,
        default=None,
        help="--packaged: sequence_length (truncated BPTT) of the ppo_lstm / rirl / rirl_tuned models "
        "(not recurrent_ppo_stock, the reference)",
    )
    parser.add_argument(
        "--rss", action="store_true", help="print the peak RSS (MiB) of each measurement (--packaged) or run"
    )
    parser.add_argument(
        "--no-subprocess",
        action="store_true",
        help="--packaged: measure in this process instead of one fresh spawn process per measurement",
    )
    parser.add_argument("--device", default="cpu", help="--packaged: torch device of the models")
    parser.add_argument("--micro-repeats", type=int, default=3, help="0 skips the micro-benchmark")
    parser.add_argument(
        "--mask-rirl",
        action="store_true",
        help="apply sb3_rirl.networks.recurrent.use_padding_mask to the RIRL models",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    args = parser.parse_args()
    if args.packaged:
        args.algos = args.algos or PACKAGED_ALGO_NAMES
        unknown = [a for a in args.algos if a not in PACKAGED_ALGO_NAMES]
        if unknown:
            parser.error(f"--packaged measures {', '.join(PACKAGED_ALGO_NAMES)}; not {', '.join(unknown)}")
        args.n_envs_list = args.n_envs_list or [args.n_envs]
    else:
        args.algos = args.algos or ALGO_NAMES
        unknown = [a for a in args.algos if a not in ALGO_NAMES]
        if unknown:
            parser.error(f"without --packaged choose from {', '.join(ALGO_NAMES)}; not {', '.join(unknown)}")
        packaged_only = ["n_envs_list", "demo_episodes", "discriminator_kwargs", "policy_kwargs"]
        given = [f"--{k.replace('_', '-')}" for k in packaged_only if getattr(args, k) is not None]
        if args.no_subprocess:
            given.append("--no-subprocess")
        if given:
            parser.error(f"only with --packaged: {', '.join(given)}")
        args.n_steps = 256 if args.n_steps is None else args.n_steps
        args.batch_size = 128 if args.batch_size is None else args.batch_size
        args.n_epochs = 10 if args.n_epochs is None else args.n_epochs
    return args


def main() -> None:
    args = parse_args()
    th.set_num_threads(args.threads)
    if args.packaged:
        main_packaged(args)
        return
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
    if args.rss:
        print(f"\npeak RSS of this process (all algorithms above): {peak_rss_mib():.0f} MiB")


if __name__ == "__main__":
    main()

"""imitation's own GAIL (``imitation.algorithms.adversarial.gail.GAIL``) on our demonstrations and budget.

The side-by-side partner of ``rirl compare --algos gail``: the generator is SB3 PPO with the settings of the
packaged ``gail.yml`` entry of the env (n_envs, n_steps, batch size, epochs, learning rate, gamma, GAE,
clip range, policy_kwargs), the reward net is imitation's ``BasicRewardNet`` (state, action) with the hidden
sizes of our discriminator and imitation's recommended ``RunningNorm`` input normalisation, and the
discriminator gets the same learning rate, updates per rollout and batch size as ours. The differences that
remain are imitation's own design: its reward is ``-log(1 - D)`` (ours: the packaged ``reward_form``), it
trains D on a replay buffer of the last rollout, and its generator sees no ``VecNormalize`` (imitation's
demonstrations are raw observations; our GAIL normalises both sides with the VecNormalize statistics).

imitation pins SB3 2.2 / gymnasium 0.29, so it is installed with ``pip install --no-deps imitation`` (plus
``tensorboard``, which its adversarial module imports); ``make install`` does that.

    python benchmarks/imitation_gail.py --env RFIDStoreSmall-v0 --demos runs/small_demos.npz \
        --seeds 3 --timesteps 200000 --eval-episodes 100 --out runs/imitation_gail_small

Our baseline on the same demonstrations: ``rirl compare --env RFIDStoreSmall-v0 --algos gail --seeds 3
--timesteps 200000 -params demonstrations:"'runs/small_demos.npz'" ...``. Prints one JSON line per seed
and a mean +- std line per metric; writes ``summary.json`` and ``episodes.csv`` per seed under ``--out``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from rl_zoo3.utils import linear_schedule
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

import sb3_rirl
import sb3_rirl.experiments.zoo
from sb3_rirl.demos import Demonstrations, record
from sb3_rirl.envs import make_store_vec_env
from sb3_rirl.experiments.evaluation import evaluate, write_results

PPO_KEYS = (
    "n_steps",
    "batch_size",
    "n_epochs",
    "gamma",
    "gae_lambda",
    "ent_coef",
    "vf_coef",
    "max_grad_norm",
)


def packaged_settings(env_id: str) -> dict[str, Any]:
    """The packaged ``gail.yml`` entry of ``env_id``."""
    path = sb3_rirl.experiments.zoo.hyperparams_path("gail")
    entries = sb3_rirl.experiments.zoo.read_hyperparams_file(path)
    if env_id not in entries:
        raise ValueError(f"{env_id} has no entry in {path}; known: {sorted(entries)}")
    return dict(entries[env_id])


def _schedule(value: Any) -> Any:
    if isinstance(value, str) and value.startswith("lin_"):
        return linear_schedule(float(value[4:]))
    return float(value)


def make_generator(env_id: str, venv: Any, settings: dict[str, Any], seed: int) -> PPO:
    """SB3 PPO with the YAML entry's settings (rl-zoo3 conventions for ``lin_`` and ``policy_kwargs``)."""
    kwargs = {k: settings[k] for k in PPO_KEYS if k in settings}
    kwargs["learning_rate"] = _schedule(settings.get("learning_rate", 3e-4))
    kwargs["clip_range"] = _schedule(settings.get("clip_range", 0.2))
    policy_kwargs = settings.get("policy_kwargs", "dict()")
    policy_kwargs = (
        eval(policy_kwargs, {"dict": dict, "nn": th.nn}) if isinstance(policy_kwargs, str) else policy_kwargs
    )
    return PPO(
        settings.get("policy", "MlpPolicy"), venv, policy_kwargs=policy_kwargs, seed=seed, verbose=0, **kwargs
    )


def make_venv(env_id: str, n_envs: int, seed: int) -> Any:
    if env_id.startswith("RFIDStore"):
        return make_store_vec_env(env_id, n_envs=n_envs, seed=seed)
    return make_vec_env(env_id, n_envs=n_envs, seed=seed)


def train_imitation_gail(
    env_id: str, demos: Demonstrations, seed: int, timesteps: int, log_dir: str | os.PathLike[str]
) -> tuple[PPO, float]:
    """Train imitation's GAIL for ``timesteps`` generator steps; returns the generator and the wall time."""
    from imitation.algorithms.adversarial.gail import GAIL
    from imitation.rewards.reward_nets import BasicRewardNet
    from imitation.util import logger as imit_logger
    from imitation.util.networks import RunningNorm

    settings = packaged_settings(env_id)
    disc = dict(settings.get("discriminator_kwargs") or {})
    n_envs = int(settings.get("n_envs", 1))
    th.manual_seed(seed)
    venv = make_venv(env_id, n_envs, seed)
    demos.check_compatible(venv)
    generator = make_generator(env_id, venv, settings, seed)
    reward_net = BasicRewardNet(
        venv.observation_space,
        venv.action_space,
        hid_sizes=tuple(disc.get("net_arch", (128, 128))),
        normalize_input_layer=RunningNorm,
    )
    rollout = generator.n_steps * n_envs
    trainer = GAIL(
        demonstrations=demos.to_imitation(),
        demo_batch_size=int(disc.get("batch_size") or 512),
        gen_replay_buffer_capacity=rollout,
        n_disc_updates_per_round=int(disc.get("n_updates", 4)),
        disc_opt_kwargs={"lr": float(disc.get("learning_rate", 3e-4))},
        venv=venv,
        gen_algo=generator,
        reward_net=reward_net,
        allow_variable_horizon=True,
        custom_logger=imit_logger.configure(str(log_dir), format_strs=["csv"]),
    )
    start = time.perf_counter()
    trainer.train(int(timesteps))
    return generator, time.perf_counter() - start


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", required=True)
    parser.add_argument(
        "--demos", required=True, help="a Demonstrations .npz; recorded by the env's expert if missing"
    )
    parser.add_argument(
        "--demo-episodes", type=int, default=50, help="episodes to record when --demos is missing"
    )
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--timesteps", type=int, required=True)
    parser.add_argument("--eval-episodes", type=int, default=100)
    parser.add_argument("--eval-seed", type=int, default=10_000)
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    sb3_rirl.experiments.zoo.register_envs()
    if not os.path.exists(args.demos):
        record(args.env, n_episodes=args.demo_episodes, seed=0).save(args.demos)
        print(f"recorded {args.demo_episodes} expert episodes on {args.env} -> {args.demos}")
    demos = Demonstrations.load(args.demos)
    rows = []
    for seed in range(args.seeds):
        out = Path(args.out) / f"seed{seed}"
        generator, seconds = train_imitation_gail(
            args.env, demos, seed, args.timesteps, out / "imitation_log"
        )
        episodes, summaries = evaluate(
            generator, args.env, n_episodes=args.eval_episodes, seed=args.eval_seed
        )
        write_results(out, episodes, summaries)
        row = {"seed": seed, "train_seconds": round(seconds, 1), **summaries}
        rows.append(row)
        print(json.dumps(row, default=float), flush=True)
    for mode in rows[0]:
        if mode in ("seed", "train_seconds"):
            continue
        for key in rows[0][mode]:
            values = np.array([r[mode][key] for r in rows], dtype=float)
            print(f"{mode} {key}: {values.mean():.3f} +- {values.std():.3f}  {np.round(values, 3).tolist()}")


if __name__ == "__main__":
    main()

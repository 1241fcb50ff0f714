"""Bring your own environment and demonstrations: RIRL on CartPoleNoVel-v1 (rl-zoo3's velocity-masked
CartPole) from demonstrations of an SB3 expert trained on the fully observed CartPole-v1.

    python examples/cartpole_novel_own_demos.py
    python examples/cartpole_novel_own_demos.py --expert-timesteps 2000 --timesteps 512 --episodes 2   # smoke

1. train PPO on CartPole-v1 (rl-zoo3's tuned settings, from our ppo.yml);
2. record it on CartPole-v1 with the observations stored *through the velocity mask*, so they are what a
   CartPoleNoVel-v1 agent sees (``obs_transform`` + ``store_env_id``);
3. train RIRL on CartPoleNoVel-v1 with those demonstrations (rl-zoo3's ppo_lstm settings) and compare it
   with the expert's return.
Any env works the same way: an SB3 model (or any object with ``predict``) as the expert, ``record`` to get
``Demonstrations``, ``demonstrations=`` (object or saved path) for RIRL, IADRL or GAIL.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from rl_zoo3.wrappers import MaskVelocityWrapper
from stable_baselines3.common.env_util import make_vec_env

from sb3_rirl import demos
from sb3_rirl.experiments import evaluation, zoo
from sb3_rirl.experts import twin
from sb3_rirl.rirl import RIRL


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--expert-timesteps", type=int, default=100_000)
    parser.add_argument("--timesteps", type=int, default=100_000)
    parser.add_argument("--episodes", type=int, default=20, help="demonstration episodes")
    parser.add_argument("--eval-episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="runs/cartpole_novel")
    args = parser.parse_args()
    torch.set_num_threads(1)
    zoo.register_envs()  # rl-zoo3's NoVel ids
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    # 1. the expert, on the fully observed twin
    expert_path = twin.train_twin_expert(
        "CartPole-v1", seed=args.seed, n_timesteps=args.expert_timesteps, path=out / "expert.zip"
    )
    from stable_baselines3 import PPO

    expert = PPO.load(expert_path, device="cpu")

    # 2. demonstrations: the expert acts on full observations; what is stored is the masked observation
    mask = MaskVelocityWrapper(gym.make("CartPole-v1"))
    demonstrations = demos.record(
        "CartPole-v1",
        expert=expert,
        n_episodes=args.episodes,
        seed=args.seed,
        obs_transform=mask.observation,
        store_env_id="CartPoleNoVel-v1",
    )
    demonstrations.save(out / "demos.npz")
    print(
        f"recorded {demonstrations.n_episodes} episodes, mean length {np.mean(demonstrations.episode_lengths):.0f}"
    )

    # 3. RIRL on the partially observed env (rl-zoo3's ppo_lstm CartPoleNoVel-v1 settings, constant lr, no VecNormalize)
    env = make_vec_env("CartPoleNoVel-v1", n_envs=8, seed=args.seed)
    model = RIRL(
        "MlpLstmPolicy",
        env,
        demonstrations=str(out / "demos.npz"),
        mu=0.5,
        n_steps=32,
        batch_size=256,
        gae_lambda=0.8,
        gamma=0.98,
        n_epochs=20,
        ent_coef=0.0,
        learning_rate=1e-3,
        policy_kwargs=dict(
            ortho_init=False,
            activation_fn=torch.nn.ReLU,
            lstm_hidden_size=64,
            net_arch=dict(pi=[64], vf=[64]),
        ),
        discriminator_kwargs=dict(window_length=16),
        seed=args.seed,
        verbose=0,
    )
    model.learn(args.timesteps)
    model.save(out / "rirl.zip")

    for name, policy in (("rirl", model),):
        for mode in ("stochastic", "deterministic"):
            run = evaluation.evaluate_model(
                policy,
                "CartPoleNoVel-v1",
                args.eval_episodes,
                seed=10_000,
                deterministic=mode == "deterministic",
            )
            print(f"{name} {mode}: mean return {np.mean([e.episode_return for e in run]):.1f}")
    twin_episodes = evaluation.evaluate_model(
        expert, "CartPole-v1", args.eval_episodes, seed=10_000, deterministic=True
    )
    print(f"expert on CartPole-v1: mean return {np.mean([e.episode_return for e in twin_episodes]):.1f}")


if __name__ == "__main__":
    main()

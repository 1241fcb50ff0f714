"""Non-finite values are caught where they enter, with the env index and step, and never saved."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from adversarial_fixtures import TINY_POLICY, TINY_RECURRENT_D, cartpole_demos
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_rirl.common.checks import VecCheckFinite, check_finite_parameters
from sb3_rirl.rirl import RIRL


class Poison(gym.Wrapper):
    """NaN in the observation or the reward at step ``at``."""

    def __init__(self, env: gym.Env, what: str, at: int) -> None:
        super().__init__(env)
        self.what, self.at, self.t = what, at, 0

    def reset(self, **kwargs):
        self.t = 0
        return self.env.reset(**kwargs)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.t += 1
        if self.t == self.at:
            if self.what == "observation":
                obs = np.full_like(obs, np.nan)
            else:
                reward = float("nan")
        return obs, reward, terminated, truncated, info


def _venv(what: str, poisoned: int = 1, at: int = 3) -> DummyVecEnv:
    def make(i: int):
        return lambda: Poison(gym.make("CartPole-v1"), what, at if i == poisoned else -1)

    return DummyVecEnv([make(i) for i in range(3)])


@pytest.mark.parametrize(("what", "name"), [("observation", "observations"), ("reward", "rewards")])
def test_vec_check_finite_names_the_env_index_and_step(what, name):
    env = VecCheckFinite(_venv(what))
    env.reset()
    for _ in range(2):
        env.step(np.zeros(3, dtype=np.int64))
    with pytest.raises(ValueError, match=rf"found nan in {name} of env index\(es\) \[1\] at step 3"):
        env.step(np.zeros(3, dtype=np.int64))


def test_rirl_refuses_nan_rewards_at_the_step_they_enter():
    model = RIRL("MlpLstmPolicy", _venv("reward", at=5), demonstrations=cartpole_demos(), n_steps=16, batch_size=16,
                 policy_kwargs=TINY_POLICY, discriminator_kwargs=TINY_RECURRENT_D, seed=0)  # fmt: skip
    with pytest.raises(
        ValueError, match=r"non-finite env reward \[nan\] from env index\(es\) \[1\] at step 4"
    ):
        model.learn(64)


def test_a_nan_model_is_refused_before_saving():
    model = PPO("MlpPolicy", "CartPole-v1", n_steps=16, batch_size=16)
    check_finite_parameters(model)
    with th.no_grad():
        next(model.policy.parameters())[0] = float("nan")
    with pytest.raises(ValueError, match="is not finite .* the model is not saved"):
        check_finite_parameters(model)


def test_zoo_runs_check_their_envs(tmp_path):
    """rl-zoo3 runs built by our ExperimentManager get the check below VecNormalize."""
    import argparse

    from sb3_rirl.experiments import zoo

    zoo.register()
    manager = zoo.experiment_manager_class()(
        argparse.Namespace(), "ppo", "CartPoleNoVel-v1", str(tmp_path), n_timesteps=64,
        hyperparams={"n_envs": 1, "n_steps": 32, "batch_size": 32}, seed=0, config=str(zoo.hyperparams_path("ppo")),
    )  # fmt: skip
    model, _ = manager.setup_experiment()
    env, wrappers = model.get_env(), []
    while hasattr(env, "venv"):
        wrappers.append(type(env).__name__)
        env = env.venv
    assert wrappers.index("VecCheckFinite") > wrappers.index("VecNormalize")

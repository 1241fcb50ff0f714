"""benchmarks/action_noise.py: the policy's action noise scaled for the test episodes, and restored."""

from __future__ import annotations

import pytest
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env


@pytest.fixture
def action_noise(benchmark_module):
    return benchmark_module("action_noise")


def test_noise_is_scaled_inside_and_restored_after_even_on_error(action_noise):
    model = PPO("MlpPolicy", make_vec_env("Pendulum-v1", n_envs=1, seed=0), n_steps=16, batch_size=16, seed=0)
    before = model.policy.log_std.detach().clone()
    obs = th.zeros(1, 3)
    with action_noise.noise_scaled(model, 0.5):
        std = model.policy.get_distribution(obs).distribution.stddev
        assert th.allclose(std, 0.5 * before.exp(), atol=1e-6)
    assert th.equal(model.policy.log_std.detach(), before)
    with pytest.raises(RuntimeError, match="boom"), action_noise.noise_scaled(model, 0.25):
        raise RuntimeError("boom")
    assert th.equal(model.policy.log_std.detach(), before)
    with pytest.raises(ValueError, match=r"noise scale must be > 0 \(0 is the mean action\), got 0"):
        with action_noise.noise_scaled(model, 0.0):
            pass


def test_a_policy_without_log_std_is_refused(action_noise):
    model = PPO("MlpPolicy", make_vec_env("CartPole-v1", n_envs=1, seed=0), n_steps=16, batch_size=16, seed=0)
    with pytest.raises(ValueError, match="state-independent log_std"):
        with action_noise.noise_scaled(model, 0.5):
            pass

"""Shared test set-up: one torch thread (small networks are several times faster on 2 cores), shared envs."""

import os

os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")

import torch  # noqa: E402

torch.set_num_threads(1)

import gymnasium as gym  # noqa: E402
import pytest  # noqa: E402
from stable_baselines3.common.env_util import make_vec_env  # noqa: E402


@pytest.fixture
def cartpole_dict_env():
    """One CartPole-v1 env whose observations are ``{"x": obs}`` (a Dict space)."""
    space = gym.spaces.Dict({"x": gym.make("CartPole-v1").observation_space})
    return make_vec_env(
        lambda: gym.wrappers.TransformObservation(gym.make("CartPole-v1"), lambda obs: {"x": obs}, space),
        n_envs=1,
    )

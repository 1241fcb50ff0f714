"""Shared test set-up: one torch thread (small networks are several times faster on 2 cores), shared envs."""

import importlib
import os
from pathlib import Path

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


@pytest.fixture
def benchmark_module(monkeypatch):
    """``import_module`` for the scripts of ``benchmarks/`` (the folder on ``sys.path`` for the test only)."""
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "benchmarks"))
    return importlib.import_module

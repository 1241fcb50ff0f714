"""DART-style demonstrations: the expert's noise drives the episodes, its own actions are stored."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

from sb3_rirl import demos
from sb3_rirl.demos import Demonstrations
from sb3_rirl.experts import get_expert
from sb3_rirl.experts.twin import TwinExpert

torch.set_num_threads(1)

ENV = "RFIDStoreSmall-v0"


def _pair(env_or_id, **kwargs):
    executed = demos.record(env_or_id, n_episodes=2, seed=0, noise=0.5, **kwargs)
    intended = demos.record(env_or_id, n_episodes=2, seed=0, noise=0.5, store_action="intended", **kwargs)
    return executed, intended


def test_intended_actions_are_the_noise_free_experts_on_the_noisy_episodes():
    executed, intended = _pair(ENV)
    assert executed.metadata["store_action"] == "executed" and intended.metadata["store_action"] == "intended"
    # the same episodes: the noise alone drives them, whatever is stored
    np.testing.assert_array_equal(executed.observations, intended.observations)
    np.testing.assert_array_equal(executed.rewards, intended.rewards)
    np.testing.assert_array_equal(executed.episode_lengths, intended.episode_lengths)
    assert np.abs(executed.actions - intended.actions).mean() > 0.1
    # replay the executed actions; a noise-free expert on the same states gives the stored ones
    env = gym.make(ENV)
    clean = get_expert(ENV)(env, seed=0, noise=0.0)
    for i, sl in enumerate(intended.episode_slices):
        obs, _ = env.reset(seed=i)
        for t, (stored, done) in enumerate(zip(intended.actions[sl], executed.actions[sl], strict=True)):
            np.testing.assert_array_equal(obs, intended.observations[sl][t])
            action, _ = clean.predict(obs, episode_start=np.array([t == 0]))
            np.testing.assert_array_equal(action, stored)
            obs, *_ = env.step(done)
    env.close()


def test_intended_actions_from_a_vec_env_and_the_explorer():
    venv = make_vec_env(ENV, n_envs=2, seed=0)
    executed, intended = _pair(venv)
    np.testing.assert_array_equal(executed.observations, intended.observations)
    assert not np.array_equal(executed.actions, intended.actions)
    executed, intended = _pair(ENV, expert="explorer")
    np.testing.assert_array_equal(executed.observations, intended.observations)
    assert np.abs(intended.actions).max() <= 1.0 and not np.array_equal(executed.actions, intended.actions)


def test_intended_without_noise_stores_the_executed_actions():
    a = demos.record(ENV, n_episodes=1, seed=0)
    b = demos.record(ENV, n_episodes=1, seed=0, store_action="intended")
    np.testing.assert_array_equal(a.actions, b.actions)


def test_the_twin_experts_intended_actions_are_its_models_before_the_flip():
    env = gym.make("CartPole-v1")
    model = PPO("MlpPolicy", env, seed=0, device="cpu")
    expert = TwinExpert(env, model, seed=0, noise=1.0)  # noise 1: every action redrawn uniformly
    env.reset(seed=0)
    flipped = 0
    for _ in range(40):
        action, _ = expert.predict(np.zeros(4, np.float32))
        own, _ = model.predict(np.asarray(env.unwrapped.state, np.float32)[None], deterministic=True)
        assert expert.intended_actions == own[0]
        flipped += int(action != own[0])
        _, _, terminated, truncated, _ = env.step(int(action))
        if terminated or truncated:
            env.reset()
    assert flipped > 5


def test_bad_store_action_is_named():
    with pytest.raises(
        ValueError, match=r"store_action must be one of \('executed', 'intended'\), got 'clean'"
    ):
        demos.record(ENV, n_episodes=1, store_action="clean")


def test_the_cli_stores_intended_actions(tmp_path):
    from sb3_rirl.experiments.demos_cli import main

    out = tmp_path / "dart.npz"
    argv = ["--env", ENV, "--episodes", "1", "--noise", "0.5", "--store-action", "intended", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    loaded = Demonstrations.load(out)
    assert loaded == demos.record(ENV, n_episodes=1, seed=0, noise=0.5, store_action="intended")

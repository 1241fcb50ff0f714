"""benchmarks/memory_ablation.py: the LSTM state is zeroed at every k-th step of each episode, and only there."""

from __future__ import annotations

import numpy as np
import pytest
import rl_zoo3.import_envs  # noqa: F401  (registers CartPoleNoVel-v1)
from stable_baselines3.common.env_util import make_vec_env

from sb3_rirl.recurrent_ppo import RecurrentPPO


@pytest.fixture
def ablation(benchmark_module):
    return benchmark_module("memory_ablation")


class Recorder:
    """A stand-in model that records the episode starts it is given."""

    use_sde = False

    def __init__(self) -> None:
        self.starts: list[list[bool]] = []

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        self.starts.append([bool(s) for s in episode_start])
        return np.zeros(len(observation)), state


def test_resets_fall_every_k_steps_of_each_episode(ablation):
    model = Recorder()
    policy = ablation.ResetEvery(model, 3)
    obs = np.zeros((2, 1))
    # env 0 starts an episode at step 0 only; env 1 at steps 0 and 4
    given = [[True, True], [False, False], [False, False], [False, False], [False, True], [False, False],
             [False, False], [False, False]]  # fmt: skip
    for start in given:
        policy.predict(obs, episode_start=np.array(start))
    assert model.starts == [
        [True, True], [False, False], [False, False], [True, True],  # both at their step 3
        [False, True], [False, False], [True, False], [False, True],  # env 1 restarted: its step 3 is the 8th
    ]  # fmt: skip
    assert policy.use_sde is False  # the rest is the model's


def test_reset_every_step_is_the_zero_state_policy(ablation):
    """k = 1: every step from a zero state; the state it reaches is the one a fresh episode would reach."""
    env = make_vec_env("CartPoleNoVel-v1", n_envs=2, seed=0)
    model = RecurrentPPO("MlpLstmPolicy", env, n_steps=16, seed=0, policy_kwargs=dict(lstm_hidden_size=8))
    observations = np.random.default_rng(0).normal(size=(5, 2, 4)).astype(np.float32)
    policy, state, carried = ablation.ResetEvery(model, 1), None, None
    start = np.ones(2, bool)
    for t, obs in enumerate(observations):
        _, state = policy.predict(obs, state=state, episode_start=start, deterministic=True)
        _, fresh = model.predict(obs, state=None, episode_start=np.ones(2, bool), deterministic=True)
        _, carried = model.predict(obs, state=carried, episode_start=start, deterministic=True)
        np.testing.assert_allclose(state[0], fresh[0], rtol=0, atol=1e-7)
        if t > 0:  # without the resets the state runs on from the previous steps
            assert np.abs(carried[0] - fresh[0]).max() > 1e-4
        start = np.zeros(2, bool)


def test_bad_interval_is_refused(ablation):
    with pytest.raises(ValueError, match="k must be >= 1"):
        ablation.ResetEvery(Recorder(), 0)


def test_reset_on_bump_zeroes_the_state_exactly_at_bumped_steps_and_episode_starts(ablation):
    model = Recorder()
    policy = ablation.ResetOnBump(model, index=1)
    bump = [[0, 0], [1, 0], [1, 0], [0, 1], [0, 0]]  # env 0 blocked at steps 1-2, env 1 at step 3
    starts = [[True, True], [False, False], [False, False], [False, False], [True, False]]
    for b, start in zip(bump, starts, strict=True):
        obs = np.zeros((2, 3))
        obs[:, 1] = b
        policy.predict(obs, episode_start=np.array(start))
    assert model.starts == [[True, True], [True, False], [True, False], [False, True], [True, False]]
    policy.predict({"obs": np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0]])}, episode_start=np.zeros(2, bool))
    assert model.starts[-1] == [True, False]  # a Dict observation: the flag read from its "obs" key

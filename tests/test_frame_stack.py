"""Demonstrations under VecFrameStack (rl-zoo3's frame_stack): stacked exactly as the wrapper stacks the env's."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from adversarial_fixtures import (
    TINY_MLP_D,
    TINY_MLP_POLICY,
    TINY_POLICY,
    TINY_RECURRENT_D,
    cartpole_demos,
    cartpole_env,
)
from stable_baselines3.common.vec_env import DummyVecEnv, VecFrameStack, VecNormalize

from sb3_rirl import IADRL, RIRL
from sb3_rirl.demos import record
from sb3_rirl.demos.stacking import frame_stacked

N_STACK = 3


def by_hand(obs: np.ndarray, lengths: np.ndarray, finals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each step's last N_STACK observations of its episode, oldest first, zeros before the episode."""
    steps, last = [], []
    start = 0
    for e, n in enumerate(lengths):
        episode = np.concatenate(
            [np.zeros((N_STACK - 1, obs.shape[1]), obs.dtype), obs[start : start + n], finals[e : e + 1]]
        )
        windows = [episode[t : t + N_STACK].reshape(-1) for t in range(n + 1)]
        steps.extend(windows[:-1])
        last.append(windows[-1])
        start += n
    return np.array(steps), np.array(last)


def test_stacked_as_the_wrapper_stacks():
    demos = cartpole_demos(n_episodes=3, max_steps=20)
    env = VecFrameStack(cartpole_env(2), N_STACK)
    stacked = frame_stacked(demos, env)
    stacked.check_compatible(env)
    steps, finals = by_hand(demos.observations, demos.episode_lengths, demos.final_observations)
    np.testing.assert_array_equal(stacked.observations, steps)
    np.testing.assert_array_equal(stacked.final_observations, finals)
    np.testing.assert_array_equal(stacked.actions, demos.actions)
    assert stacked.metadata["frame_stack"] == N_STACK
    # the env itself: its first observations are the first step of an episode, stacked the same way
    first = env.reset()
    assert first.shape == (2, 4 * N_STACK) and not first[:, : 4 * (N_STACK - 1)].any()


@pytest.mark.parametrize(
    "algo, policy, d_kwargs", [(IADRL, TINY_MLP_POLICY, TINY_MLP_D), (RIRL, TINY_POLICY, TINY_RECURRENT_D)]
)
def test_adversarial_algorithms_train_on_a_frame_stacked_env(algo, policy, d_kwargs):
    env = VecFrameStack(cartpole_env(2), N_STACK)
    model = algo("MlpPolicy" if algo is IADRL else "MlpLstmPolicy", env, n_steps=16, batch_size=16, n_epochs=1,
                 demonstrations=cartpole_demos(), policy_kwargs=policy, discriminator_kwargs=d_kwargs, seed=0)  # fmt: skip
    model.learn(64)
    demos = model.expert_demonstrations
    assert demos is not None and demos.observations.shape[1:] == (4 * N_STACK,)
    # recorded on the stacked env already: used as they are
    again = algo("MlpPolicy" if algo is IADRL else "MlpLstmPolicy", env, n_steps=16, batch_size=16, n_epochs=1,
                 demonstrations=demos, policy_kwargs=policy, discriminator_kwargs=d_kwargs, seed=0)  # fmt: skip
    again.learn(32)
    np.testing.assert_array_equal(again.expert_demonstrations.observations, demos.observations)


def test_frame_stack_over_normalised_observations_is_refused():
    env = VecFrameStack(VecNormalize(cartpole_env(2)), N_STACK)
    model = IADRL("MlpPolicy", env, n_steps=16, batch_size=16, n_epochs=1, demonstrations=cartpole_demos(),
                  policy_kwargs=TINY_MLP_POLICY, discriminator_kwargs=TINY_MLP_D)  # fmt: skip
    with pytest.raises(ValueError, match="VecFrameStack over a VecNormalize"):
        model.learn(32)


class TwoEntries(gym.Env):
    """Observations (x, y) with x in [-1, 1] and y in [0, 1]: bounds that differ between entries."""

    observation_space = gym.spaces.Box(np.array([-1.0, 0.0], np.float32), np.ones(2, np.float32))
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.array([-0.5, 0.5], np.float32), {}

    def step(self, action):
        return np.array([-0.5, 0.5], np.float32), 0.0, True, False, {}


def test_bounds_that_stacking_misdescribes_are_named():
    env = VecFrameStack(DummyVecEnv([TwoEntries]), 2)
    demos = record(TwoEntries(), expert=lambda obs: 0, n_episodes=2, seed=0)
    # SB3 declares the stacked low bound as [-1, -1, 0, 0]: x of the newest frame is checked against 0
    with pytest.raises(ValueError, match="declares the bounds of stacked observations with np.repeat"):
        frame_stacked(demos, env)

"""benchmarks/teacher_forcing.py: a policy's answers on the expert's own states, by kind of expert step."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import sb3_rirl  # noqa: F401  (registers the store ids)
from sb3_rirl.experts import get_expert


@pytest.fixture
def teacher_forcing(benchmark_module):
    return benchmark_module("teacher_forcing")


class _Constant:
    def __init__(self, action: tuple[float, float]) -> None:
        self.action = np.asarray(action, dtype=np.float32)

    def predict(self, obs, state=None, episode_start=None, deterministic=False):
        return self.action.copy(), state


class _Twin:
    """A second copy of the env's expert, seeded alike: the perfect imitator (it keeps its own plan)."""

    def __init__(self, env: gym.Env, seed: int) -> None:
        self.expert = get_expert(env.spec.id)(env, seed=seed, noise=0.0)

    def predict(self, obs, state=None, episode_start=None, deterministic=False):
        action, _ = self.expert.predict(obs, episode_start=np.asarray(episode_start).copy())
        return action, state


def test_the_experts_twin_agrees_everywhere(teacher_forcing):
    env = gym.make("RFIDStoreSmall-v0")
    rows = teacher_forcing.forced_episode(_Twin(env, seed=5), env, seed=5)
    np.testing.assert_allclose(rows[:, 2:], rows[:, :2])
    figures = teacher_forcing.summarise(rows)
    assert figures["slow"]["steps"] + figures["driving"]["steps"] == len(rows)
    for kind in ("slow", "driving"):
        f = figures[kind]
        assert f["turn_sign_agreement"] == 1.0 and f["omega_abs_error"] == 0.0
        assert f["policy_v"] == pytest.approx(f["expert_v"])
    assert figures["slow"]["policy_slow_share"] == 1.0 and figures["driving"]["policy_slow_share"] == 0.0


def test_the_policy_never_acts_and_a_standing_policy_is_slow_everywhere(teacher_forcing):
    env = gym.make("RFIDStoreSmall-v0")
    standing = teacher_forcing.forced_episode(_Constant((0.0, 0.0)), env, seed=5)
    driven = teacher_forcing.forced_episode(_Constant((1.0, 0.0)), env, seed=5)
    np.testing.assert_array_equal(standing[:, :2], driven[:, :2])  # the expert drives either way
    assert env.unwrapped.snapshot().tags_read.all()  # and finishes the store
    figures = teacher_forcing.summarise(standing)
    for kind in ("slow", "driving"):
        assert figures[kind]["policy_slow_share"] == 1.0 and figures[kind]["turn_sign_agreement"] == 0.0
        assert np.isnan(figures[kind]["omega_corr"])  # a constant omega has no correlation


def test_an_unknown_expert_is_refused_by_name(teacher_forcing):
    env = gym.make("RFIDStoreSmall-v0")
    with pytest.raises(ValueError, match="no registered expert 'oracle'"):
        teacher_forcing.forced_episode(_Constant((0.0, 0.0)), env, seed=5, expert="oracle")


def test_a_kind_with_no_steps_is_nan_not_an_error(teacher_forcing):
    rows = np.array([[1.0, 0.5, 1.0, 0.5], [0.9, -0.5, 0.8, -0.4]])  # the expert never slows down
    figures = teacher_forcing.summarise(rows)
    assert figures["slow"]["steps"] == 0 and np.isnan(figures["slow"]["policy_v"])
    assert figures["driving"]["turn_sign_agreement"] == 1.0 and figures["driving"][
        "omega_corr"
    ] == pytest.approx(1.0)

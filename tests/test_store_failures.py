"""benchmarks/store_failures.py: the stall measure (blocked steps in a row) on scripted "policies"."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import sb3_rirl  # noqa: F401  (registers the store ids)

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


class _Constant:
    """A stand-in model whose predict() always returns one action (SB3's predict signature)."""

    def __init__(self, action: tuple[float, float]) -> None:
        self.action = np.asarray(action, dtype=np.float32)

    def predict(self, obs, state=None, episode_start=None, deterministic=False):
        return self.action.copy(), state


@pytest.fixture
def store_failures(monkeypatch):
    monkeypatch.syspath_prepend(str(BENCH))
    import store_failures

    return store_failures


def test_driving_straight_into_a_wall_stalls_and_stop_at_stall_ends_the_episode(store_failures):
    env = gym.make("RFIDStoreSmall-v0")
    full = store_failures.episode_record(_Constant((1.0, 0.0)), env, seed=3, deterministic=True, stall=50)
    limit = env.spec.max_episode_steps or env.unwrapped.config.max_steps
    assert not full["finished"] and full["steps"] == limit
    # once blocked, straight ahead stays blocked: one run from the first collision to the step limit
    assert full["longest_blocked_run"] == full["collisions"] == limit - full["stalled_at_step"] + 1
    stopped = store_failures.episode_record(
        _Constant((1.0, 0.0)), env, seed=3, deterministic=True, stall=50, stop_at_stall=True
    )
    assert stopped["stalled_at_step"] == full["stalled_at_step"]
    assert stopped["steps"] == stopped["stalled_at_step"] + 50 - 1 and stopped["longest_blocked_run"] == 50


def test_a_robot_that_only_turns_never_collides_or_stalls(store_failures):
    env = gym.make("RFIDStoreSmall-v0")
    row = store_failures.episode_record(_Constant((0.0, 1.0)), env, seed=3, deterministic=True, stall=50)
    assert row["collisions"] == row["longest_blocked_run"] == 0 and row["stalled_at_step"] == -1

"""benchmarks/demo_bumps.py: what store demonstrations do on their bumped steps."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from sb3_rirl import demos

ENV = "RFIDStoreSmall-v0"


@pytest.fixture
def demo_bumps(benchmark_module):
    return benchmark_module("demo_bumps")


def test_bumped_steps_match_the_envs_collisions_and_are_classified(demo_bumps, benchmark_module):
    noisy = demos.record(ENV, n_episodes=2, seed=0, noise=0.8)
    f = demo_bumps.bump_figures(noisy)
    collisions = int(noisy.infos["collisions"].sum())
    # a step's bump flag tells of the move before it: an episode's last move shows only in its final obs
    assert collisions - noisy.n_episodes <= f["bumped"] <= collisions and f["bumped"] > 0
    assert f["steps"] == len(noisy) and math.isclose(f["bumped_per_1k"], 1000 * f["bumped"] / len(noisy))
    env = gym.make(ENV)
    bump_index = env.unwrapped.obs_layout.bump
    env.close()
    obs, actions = noisy.transitions()
    recovery = benchmark_module("store_failures").recovery
    kinds = [recovery(a) for a, o in zip(actions, obs, strict=True) if o[bump_index] > 0.5]
    assert len(kinds) == f["bumped"]
    for kind in ("back", "turn", "push"):
        assert math.isclose(f[kind], kinds.count(kind) / len(kinds))
    again = [
        obs[t + 1, bump_index] > 0.5
        for s in noisy.episode_slices
        for t in range(s.start, s.stop - 1)
        if obs[t, bump_index] > 0.5
    ]
    assert math.isclose(f["bumped_again"], float(np.mean(again)))


def test_the_noise_free_expert_never_bumps_and_other_envs_are_named(demo_bumps):
    clean = demos.record(ENV, n_episodes=1, seed=0)
    f = demo_bumps.bump_figures(clean)
    assert f["bumped"] == 0 and math.isnan(f["push"]) and math.isnan(f["bumped_again"])
    cart = demos.record("CartPole-v1", expert=lambda obs: 0, n_episodes=1, seed=0)
    with pytest.raises(ValueError, match="not recorded from a store env"):
        demo_bumps.bump_figures(cart)

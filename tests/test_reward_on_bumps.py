"""benchmarks/reward_on_bumps.py: D's reward on a model's own steps, classed by what they do about a collision."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from adversarial_fixtures import TINY_MLP_D, TINY_MLP_POLICY, TINY_POLICY, TINY_RECURRENT_D

from sb3_rirl import IADRL, RIRL
from sb3_rirl.envs import make_store_vec_env


@pytest.fixture
def reward_on_bumps(benchmark_module):
    return benchmark_module("reward_on_bumps")


def test_steps_are_classed_by_their_own_and_the_next_bump(reward_on_bumps):
    # one env: free, hit, pushed on, freed, free, then a reset at step 6 (step 5 has no next step)
    bump = np.array([0, 0, 1, 1, 0, 0, 1, 0], dtype=bool)[:, None]
    starts = np.array([1, 0, 0, 0, 0, 0, 1, 0], dtype=bool)[:, None]
    kind = reward_on_bumps.classify(bump, starts)[:, 0].tolist()
    names = dict(enumerate(reward_on_bumps.KINDS)) | {-1: None}
    assert [names[k] for k in kind] == ["other", "hit", "pushed on", "freed", "other", None, "freed", None]


@pytest.mark.parametrize(
    ("algo", "policy", "policy_kwargs", "d_kwargs"),
    [
        (RIRL, "MlpLstmPolicy", TINY_POLICY, TINY_RECURRENT_D),
        (IADRL, "MlpPolicy", TINY_MLP_POLICY, TINY_MLP_D),
    ],
)
def test_the_probe_scores_every_step_and_trains_nothing(
    reward_on_bumps, algo, policy, policy_kwargs, d_kwargs
):
    env = make_store_vec_env("RFIDStoreSmall-v0", n_envs=2, seed=0)
    model = algo(
        policy, env, n_demo_episodes=1, n_steps=16, batch_size=16, n_epochs=1, seed=0,
        policy_kwargs=policy_kwargs, discriminator_kwargs=d_kwargs,
    )  # fmt: skip
    before = [p.detach().clone() for p in [*model.policy.parameters(), *model.discriminator.parameters()]]
    r_im, kind = reward_on_bumps.score_steps(model, rollouts=3)
    after = [*model.policy.parameters(), *model.discriminator.parameters()]
    assert all(th.equal(a, b) for a, b in zip(before, after, strict=True))
    assert r_im.shape == kind.shape == (3 * 16 * 2,) and np.isfinite(r_im).all()
    assert (kind.reshape(3, 16, 2)[:, -1] == -1).all() and set(np.unique(kind)) <= {-1, 0, 1, 2, 3}
    assert all(name not in model.__dict__ for name in ("score_rollout", "train", "train_discriminator"))
    summary = reward_on_bumps.summarise(r_im, kind)
    assert sum(s["steps"] for s in summary.values()) == (kind >= 0).sum()

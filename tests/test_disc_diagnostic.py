"""benchmarks/disc_diagnostic.py: how far back the recurrent D looks (its memory rows)."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from adversarial_fixtures import TINY_POLICY, TINY_RECURRENT_D, cartpole_demos, cartpole_env

from sb3_rirl import RIRL


@pytest.fixture
def disc_diagnostic(benchmark_module):
    return benchmark_module("disc_diagnostic")


@pytest.fixture(scope="module")
def episode():
    demos = cartpole_demos()
    model = RIRL(
        "MlpLstmPolicy", cartpole_env(), demonstrations=demos, n_steps=16, batch_size=16, n_epochs=1, seed=0,
        policy_kwargs=TINY_POLICY, discriminator_kwargs=dict(TINY_RECURRENT_D),
    )  # fmt: skip
    ep = demos.episode(0)
    return model, {"obs": ep["observations"][:40], "actions": ep["actions"][:40]}


def test_last_k_steps_span_one_step_to_the_whole_episode(disc_diagnostic, episode):
    model, ep = episode
    n = len(ep["actions"])
    carried = model.discriminator_logits(ep["obs"], ep["actions"], context="carried")
    assert np.allclose(disc_diagnostic.last_k_logits(model, ep["obs"], ep["actions"], n), carried, atol=1e-5)
    disc = model.discriminator
    with th.no_grad():  # k = 1: every step alone, from a zero state
        features = model._features(ep["obs"], np.asarray(ep["actions"]), (n,))
        alone = disc.window_logits(features[:, None]).squeeze(1).numpy()
    one = disc_diagnostic.last_k_logits(model, ep["obs"], ep["actions"], 1)
    assert np.allclose(one, alone, atol=1e-5)
    assert not np.allclose(one[1:], carried[1:], atol=1e-4)  # the untrained LSTM does carry something
    # step j from the last 4 steps is step j of the window of steps j-3..j run alone
    four = disc_diagnostic.last_k_logits(model, ep["obs"], ep["actions"], 4)
    with th.no_grad():
        assert np.isclose(four[10], disc.window_logits(features[None, 7:11])[0, -1].item(), atol=1e-5)
        assert np.isclose(four[2], disc.window_logits(features[None, 0:3])[0, -1].item(), atol=1e-5)


def test_memory_rows_reach_the_carried_logits_at_the_episode_length(disc_diagnostic, episode):
    model, ep = episode
    rows = disc_diagnostic.memory_rows("rirl", 0, model, [ep, ep], windows=(1, 40))
    assert [r["window"] for r in rows] == [1, 40]
    assert rows[1]["mean_abs_diff"] < 1e-5 and rows[1]["corr"] == pytest.approx(1.0)
    assert rows[0]["mean_abs_diff"] > rows[1]["mean_abs_diff"]

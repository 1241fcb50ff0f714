"""benchmarks/train_speed.py --packaged: which models the command-line overrides reach."""

from __future__ import annotations

import json
import types

import pytest

ENV = "RFIDStoreMedium-v0"


@pytest.fixture
def train_speed(benchmark_module):
    return benchmark_module("train_speed")


def options(**overrides):
    """The few options bc_alone.py and disc_cost.py pass (no sequence_length, no policy_kwargs)."""
    base = dict(
        env=ENV, n_steps=None, batch_size=None, n_epochs=None, demo_episodes=None, discriminator_kwargs=None
    )
    return types.SimpleNamespace(**{**base, **overrides})


def test_policy_kwargs_reach_ours_only(train_speed):
    extra = {"shared_lstm": True, "enable_critic_lstm": False, "lstm_hidden_size": 64}
    args = options(policy_kwargs=json.dumps(extra), sequence_length=32)
    for name in ("ppo_lstm", "rirl", "rirl_tuned"):
        _, packaged = train_speed.packaged_hyperparams(name, options())
        _, hp = train_speed.packaged_hyperparams(name, args)
        # merged over the packaged keys: the heads stay, the three keys change
        assert hp["policy_kwargs"] == {**packaged["policy_kwargs"], **extra}
        assert hp["sequence_length"] == 32
    _, stock = train_speed.packaged_hyperparams("recurrent_ppo_stock", args)
    _, stock_packaged = train_speed.packaged_hyperparams("recurrent_ppo_stock", options())
    assert stock["policy_kwargs"] == stock_packaged["policy_kwargs"]  # the reference stays sb3-contrib's
    assert "sequence_length" not in stock
    _, iadrl = train_speed.packaged_hyperparams("iadrl", args)
    assert "lstm_hidden_size" not in iadrl["policy_kwargs"]  # no recurrent policy to change


def test_reusing_callers_need_no_new_options(train_speed):
    # bc_alone.py / disc_cost.py build their namespace without the later options
    _, hp = train_speed.packaged_hyperparams("rirl", options())
    assert hp["policy_kwargs"]["enable_critic_lstm"] is True
    assert "sequence_length" not in hp


def test_policy_kwargs_build_a_shared_lstm_model(train_speed):
    args = options(
        policy_kwargs=json.dumps({"shared_lstm": True, "enable_critic_lstm": False}), seed=0, device="cpu"
    )
    env = train_speed.make_env(ENV, 2, 0, 50)
    try:
        model = train_speed.build_packaged_model("ppo_lstm", env, args)
        assert model.policy.shared_lstm and model.policy.lstm_critic is None
    finally:
        env.close()

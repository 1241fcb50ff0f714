"""The recording expert's action noise: an algorithm's `demo_noise` and the YAML `demonstrations.noise`."""

from __future__ import annotations

import math

import numpy as np
import pytest
from adversarial_fixtures import TINY_POLICY, TINY_RECURRENT_D
from stable_baselines3.common.env_util import make_vec_env

from sb3_rirl import demos
from sb3_rirl.experiments import zoo
from sb3_rirl.rirl import RIRL

ENV = "RFIDStoreSmall-v0"


def _rirl(**kwargs):
    env = make_vec_env(ENV, n_envs=1, seed=0)
    return RIRL("MlpLstmPolicy", env, n_steps=16, batch_size=16, n_epochs=1, policy_kwargs=TINY_POLICY,
                discriminator_kwargs=TINY_RECURRENT_D, seed=0, **kwargs)  # fmt: skip


def test_an_algorithm_records_with_the_experts_noise_and_keeps_it(tmp_path):
    model = _rirl(demonstrations=None, n_demo_episodes=1, demo_noise=0.5)
    model.learn(16)
    recorded = model.expert_demonstrations
    assert recorded.metadata["noise"] == 0.5
    same = demos.record(ENV, n_episodes=1, seed=model._derived_seed(3), noise=0.5)
    np.testing.assert_array_equal(recorded.actions, same.actions)
    np.testing.assert_array_equal(recorded.observations, same.observations)
    clean = demos.record(ENV, n_episodes=1, seed=model._derived_seed(3))
    n = min(len(clean), len(recorded))
    assert not np.array_equal(clean.actions[:n], recorded.actions[:n])
    model.save(tmp_path / "m.zip")
    assert RIRL.load(tmp_path / "m.zip").demo_noise == 0.5
    with pytest.raises(ValueError, match="or pass demo_noise=0 with them"):
        RIRL.load(tmp_path / "m.zip", demonstrations=clean)
    again = RIRL.load(tmp_path / "m.zip", demonstrations=clean, demo_noise=0.0)
    assert again.demo_noise == 0.0 and again.demonstrations is clean


@pytest.mark.parametrize("bad", [-0.1, math.nan, math.inf, True, "0.3"])
def test_bad_demo_noise_is_named(bad):
    with pytest.raises(ValueError, match="demo_noise must be a finite number >= 0"):
        _rirl(demonstrations=None, demo_noise=bad)


def test_demo_noise_with_given_demonstrations_is_refused():
    given = demos.record(ENV, n_episodes=1, seed=0)
    with pytest.raises(ValueError, match="demo_noise is the noise of the expert that records"):
        _rirl(demonstrations=given, demo_noise=0.3)
    assert _rirl(demonstrations=given, demo_noise=0.0).demo_noise == 0.0


def test_yaml_demonstrations_noise():
    out = zoo.translate_adversarial(
        "iadrl", {"demonstrations": {"expert": "scripted", "episodes": 2, "noise": 0.3}}
    )
    assert out == {"demonstrations": None, "n_demo_episodes": 2, "demo_noise": 0.3}
    assert "demo_noise" in zoo.ADVERSARIAL_KEYS
    with pytest.raises(ValueError, match="noise once"):
        zoo.translate_adversarial("rirl", {"demonstrations": {"noise": 0.3}, "demo_noise": 0.2})
    with pytest.raises(ValueError, match="takes no other keys"):
        zoo.translate_adversarial("rirl", {"demonstrations": {"path": "d.npz", "noise": 0.3}})


def test_an_algorithm_records_intended_actions():
    model = _rirl(demonstrations=None, n_demo_episodes=1, demo_noise=0.5, demo_store_action="intended")
    model.learn(16)
    recorded = model.expert_demonstrations
    same = demos.record(ENV, n_episodes=1, seed=model._derived_seed(3), noise=0.5, store_action="intended")
    assert recorded.metadata["store_action"] == "intended"
    np.testing.assert_array_equal(recorded.actions, same.actions)
    np.testing.assert_array_equal(recorded.observations, same.observations)
    executed = demos.record(ENV, n_episodes=1, seed=model._derived_seed(3), noise=0.5)
    assert not np.array_equal(executed.actions, recorded.actions)
    with pytest.raises(ValueError, match=r"demo_store_action must be one of \('executed', 'intended'\)"):
        _rirl(demonstrations=None, demo_store_action="clean")


def test_yaml_demonstrations_store_action():
    out = zoo.translate_adversarial(
        "rirl", {"demonstrations": {"episodes": 2, "noise": 0.3, "store_action": "intended"}}
    )
    assert out == {
        "demonstrations": None,
        "n_demo_episodes": 2,
        "demo_noise": 0.3,
        "demo_store_action": "intended",
    }
    assert "demo_store_action" in zoo.ADVERSARIAL_KEYS
    with pytest.raises(ValueError, match="store_action once"):
        zoo.translate_adversarial(
            "rirl", {"demonstrations": {"store_action": "intended"}, "demo_store_action": "executed"}
        )

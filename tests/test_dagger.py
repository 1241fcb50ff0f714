"""DAgger-style relabelling: the registered expert labels the learner's own states, in buffer order, and the
labels train the policy through the BC auxiliary loss."""

from __future__ import annotations

import numpy as np
import pytest
from adversarial_fixtures import TINY_MLP_D, TINY_MLP_POLICY, TINY_POLICY, TINY_RECURRENT_D, cartpole_env
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.save_util import load_from_zip_file

from sb3_rirl import experts
from sb3_rirl.demos import record
from sb3_rirl.envs import make_store_vec_env
from sb3_rirl.iadrl import IADRL
from sb3_rirl.rirl import RIRL

N_STEPS = 16
ENV_ID = "PendulumNoVel-v1"


class PrivilegedSine:
    """A stub expert reading the true angle of each sub-env: action = 2 sin(theta), which is also 2 * obs[1]
    of the state it is asked about (so a label can be matched to its observation)."""

    def __init__(self, env, seed=None, noise=0.0) -> None:
        self.env, self.n_calls = env, 0

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        self.n_calls += 1
        theta = np.array([s[0] for s in self.env.get_attr("state")])
        return (2.0 * np.sin(theta).astype(np.float32))[:, None], state


@pytest.fixture
def pendulum_expert(monkeypatch):
    monkeypatch.setitem(experts._REGISTRY, ENV_ID, PrivilegedSine)


@pytest.fixture(scope="module")
def demos():
    return record(ENV_ID, expert=lambda obs: np.array([2.0 * obs[1]], np.float32), n_episodes=2, seed=0,
                  env_kwargs={"max_episode_steps": 30})  # fmt: skip


def pendulum_env(n_envs: int = 2):
    # episodes of 10 steps: auto-resets inside every 16-step rollout
    return make_vec_env(ENV_ID, n_envs=n_envs, seed=0, env_kwargs={"max_episode_steps": 10})


def dagger_rirl(env, demos, **kwargs):
    kwargs.setdefault("dagger", {"n_rollouts": 2, "fraction": 0.5})
    return RIRL("MlpLstmPolicy", env, demonstrations=demos, n_steps=N_STEPS, batch_size=16, n_epochs=1,
                policy_kwargs=TINY_POLICY, discriminator_kwargs=TINY_RECURRENT_D, bc_coef=1.0,
                bc_window_length=8, bc_batch_size=4, seed=0, **kwargs)  # fmt: skip


def test_labels_are_the_experts_actions_at_the_buffered_observations(pendulum_expert, demos):
    model = dagger_rirl(pendulum_env(), demos)
    model.learn(3 * 2 * N_STEPS)
    memory = model._dagger_memory
    assert len(memory) == 2  # bounded: the oldest of the 3 rollouts was dropped
    for rollout in memory.rollouts:
        obs, labels = rollout["observations"], rollout["labels"]
        assert labels.shape == (N_STEPS, 2, 1)
        # label t is the expert's action at obs t (an off-by-one would pair it with obs t +- 1)
        np.testing.assert_allclose(labels[..., 0], 2.0 * obs[..., 1], atol=1e-5)
        assert rollout["starts"][1:].any(), "episodes restart inside the rollout"
    # every state is labelled once: one query per step plus the first observation
    assert model._dagger_expert.n_calls == 3 * N_STEPS + 1
    # the LSTM states kept are those the buffer stored, for the windows' initial states
    assert rollout["state"][0].shape == (N_STEPS, 1, 2, TINY_POLICY["lstm_hidden_size"])


def test_dagger_windows_start_from_the_stored_states_and_stop_at_episode_starts(pendulum_expert, demos):
    model = dagger_rirl(pendulum_env(), demos)
    model.learn(2 * N_STEPS * 2)
    batch = model._dagger_memory.windows(64, 8, np.random.default_rng(0))
    assert batch.initial_state[0].shape == (1, 64, TINY_POLICY["lstm_hidden_size"])
    assert np.all(batch.mask[:, 0]) and not np.all(batch.mask)
    np.testing.assert_allclose(batch.actions[..., 0][batch.mask], 2.0 * batch.observations[..., 1][batch.mask],
                               atol=1e-5)  # fmt: skip
    assert np.all(batch.starts[:, 1:] == 0)


def test_dagger_runs_with_a_feed_forward_policy(pendulum_expert, demos):
    model = IADRL("MlpPolicy", pendulum_env(), demonstrations=demos, n_steps=N_STEPS, batch_size=16, n_epochs=1,
                  policy_kwargs=TINY_MLP_POLICY, discriminator_kwargs=TINY_MLP_D, bc_coef=1.0, bc_batch_size=32,
                  dagger=True, seed=0)  # fmt: skip
    model.learn(2 * 2 * N_STEPS)
    rollout = model._dagger_memory.rollouts[-1]
    np.testing.assert_allclose(rollout["labels"][..., 0], 2.0 * rollout["observations"][..., 1], atol=1e-5)
    assert "state" not in rollout


def test_save_load_with_dagger(tmp_path, pendulum_expert, demos):
    model = dagger_rirl(pendulum_env(), demos)
    model.learn(2 * 2 * N_STEPS)
    model.save(tmp_path / "m.zip")
    data, _, _ = load_from_zip_file(tmp_path / "m.zip")
    assert not {"_dagger_memory", "_dagger_expert", "_dagger_recorder"} & set(data)
    loaded = RIRL.load(tmp_path / "m.zip", env=pendulum_env(), demonstrations=demos)
    assert loaded.dagger == {"n_rollouts": 2, "fraction": 0.5} and len(loaded._dagger_memory) == 0
    loaded.learn(2 * N_STEPS, reset_num_timesteps=False)
    assert len(loaded._dagger_memory) == 1 and loaded._dagger_expert.env is loaded.env


def test_dagger_needs_a_registered_expert(demos, monkeypatch):
    # sb3_rirl.experiments.zoo registers a twin-env expert for CartPoleNoVel-v1 when it is imported by another test
    monkeypatch.delitem(experts._REGISTRY, "CartPoleNoVel-v1", raising=False)
    with pytest.raises(
        ValueError, match="dagger needs the env's registered scripted expert.*'CartPoleNoVel-v1'"
    ):
        RIRL("MlpLstmPolicy", cartpole_env(), demonstrations=None, n_steps=N_STEPS, bc_coef=1.0, dagger=True)


def test_dagger_with_the_store_expert():
    env = make_store_vec_env("RFIDStoreSmall-v0", n_envs=2, seed=0)
    model = RIRL("MlpLstmPolicy", env, n_demo_episodes=1, n_steps=8, batch_size=16, n_epochs=1,
                 policy_kwargs=TINY_POLICY, discriminator_kwargs={**TINY_RECURRENT_D, "window_length": 4},
                 bc_coef=1.0, bc_window_length=4, bc_batch_size=4, dagger=True, seed=0)  # fmt: skip
    model.learn(2 * 2 * 8)
    labels = model._dagger_memory.rollouts[-1]["labels"]
    assert labels.shape == (8, 2, 2) and np.all(np.abs(labels) <= 1.0) and np.any(labels != 0)

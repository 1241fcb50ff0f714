"""Behaviour cloning options of RIRL / IADRL: the warm start, the annealed auxiliary loss, exact
equivalence when off, save/load and validation (CartPoleNoVel, tiny networks)."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from adversarial_fixtures import (
    TINY_MLP_D,
    TINY_MLP_POLICY,
    TINY_RECURRENT_D,
    VELOCITY_MASK,
    capture_logger,
    cartpole_env,
)
from sb3_contrib import RecurrentPPO
from stable_baselines3.common.save_util import load_from_zip_file

from sb3_rirl.cloning import bc_coefficient, demo_episodes, demo_nll, discounted_returns
from sb3_rirl.demos import record
from sb3_rirl.iadrl import IADRL
from sb3_rirl.networks.policies import MlpLstmPolicy
from sb3_rirl.rirl import RIRL

N_STEPS = 16
POLICY = {"lstm_hidden_size": 16, "net_arch": [16]}
PPO_ARGS = {"n_steps": N_STEPS, "batch_size": 16, "n_epochs": 2, "seed": 3}
WARM = {"epochs": 40, "batch_size": 2, "learning_rate": 1e-2}


@pytest.fixture(scope="module")
def demos():
    """An expert that pushes towards the pole's lean: learnable from the velocity-free observation."""
    return record(
        "CartPole-v1", expert=lambda obs: int(obs[2] > 0), n_episodes=4, seed=0,
        obs_transform=lambda obs: (obs * VELOCITY_MASK).astype(np.float32),
        env_kwargs={"max_episode_steps": 60}, store_env_id="CartPoleNoVel-v1",
    )  # fmt: skip


def rirl(demos, env=None, **kwargs):
    kwargs.setdefault("policy_kwargs", POLICY)
    return RIRL(
        MlpLstmPolicy, env or cartpole_env(), demonstrations=demos, discriminator_kwargs=TINY_RECURRENT_D,
        **PPO_ARGS, **kwargs,
    )  # fmt: skip


def params_equal(a: th.nn.Module, b: th.nn.Module) -> bool:
    sa, sb = a.state_dict(), b.state_dict()
    return sa.keys() == sb.keys() and all(th.equal(sa[k], sb[k]) for k in sa)


def action_agreement(model, demos) -> float:
    """Fraction of demo steps where the model's deterministic action (run along each episode) is the expert's."""
    hits = 0
    for e in range(demos.n_episodes):
        ep = demos.episode(e)
        state, start = None, np.ones(1, dtype=bool)
        for obs, act in zip(ep["observations"], ep["actions"], strict=True):
            action, state = model.predict(obs[None], state=state, episode_start=start, deterministic=True)
            hits += int(action[0] == act)
            start = np.zeros(1, dtype=bool)
    return hits / len(demos)


# ---------------------------------------------------------------------------------------- warm start
def test_warm_start_fits_the_demonstrations_once_and_leaves_ppo_adam_alone(demos):
    model = rirl(demos, bc_warm_start=WARM)
    writer = capture_logger(model)
    nll_before, agree_before = demo_nll(model.policy, demos, model.device), action_agreement(model, demos)
    model.learn(0)  # resolves the demonstrations and warm-starts, no RL step
    nll_after, agree_after = demo_nll(model.policy, demos, model.device), action_agreement(model, demos)
    assert nll_after < nll_before - 0.2, (nll_before, nll_after)
    assert agree_after > max(agree_before, 0.8), (agree_before, agree_after)
    assert model.bc_warm_started and model.policy.optimizer.state_dict()["state"] == {}

    model.learn(2 * 2 * N_STEPS)  # no second warm start
    dumped = [r for r in writer.records if "bc/warm_start_loss" in r]
    assert len(dumped) == 1 and np.isfinite(dumped[0]["bc/warm_start_loss"])
    assert dumped[0]["bc/warm_start_gradient_steps"] == WARM["epochs"] * demos.n_episodes / WARM["batch_size"]


def test_warm_start_windows_and_critic_regression(demos):
    model = rirl(demos, mu=1.0, bc_warm_start={**WARM, "window_length": 8, "critic": True})
    returns = discounted_returns(demos.rewards, demos.episode_lengths, model.gamma).astype(np.float32)
    batch = demo_episodes(demos, np.arange(demos.n_episodes), returns=returns)
    obs = th.as_tensor(batch.observations.reshape(-1, 4))
    starts = th.as_tensor(batch.starts.reshape(-1))

    def value_error() -> float:
        zeros = th.zeros((1, demos.n_episodes, POLICY["lstm_hidden_size"]))
        with th.no_grad():
            values = model.policy.predict_values(obs, (zeros, zeros), starts).reshape(batch.mask.shape)
        return float(((values.numpy() - batch.returns) ** 2)[batch.mask].mean())

    before = value_error()
    model.learn(0)
    assert value_error() < 0.5 * before


def test_warm_start_of_a_feed_forward_policy(demos):
    model = IADRL("MlpPolicy", cartpole_env(), demonstrations=demos, policy_kwargs=TINY_MLP_POLICY,
                  discriminator_kwargs=TINY_MLP_D, bc_warm_start={**WARM, "batch_size": 1}, **PPO_ARGS)  # fmt: skip
    before = demo_nll(model.policy, demos, model.device)
    model.learn(0)
    assert demo_nll(model.policy, demos, model.device) < before - 0.1


def test_discounted_returns_restart_at_every_episode():
    out = discounted_returns(np.array([1.0, 1.0, 1.0, 2.0, 0.0]), np.array([3, 2]), 0.5)
    assert np.allclose(out, [1.75, 1.5, 1.0, 2.0, 0.0])


# ---------------------------------------------------------------------------------------- auxiliary loss
def test_bc_coefficient_schedule():
    assert [bc_coefficient(0.4, 100, t) for t in (0, 25, 50, 100, 150)] == pytest.approx(
        [0.4, 0.3, 0.2, 0.0, 0.0]
    )
    assert bc_coefficient(0.4, None, 10**9) == bc_coefficient(0.4, 0, 10**9) == 0.4


def test_auxiliary_loss_logs_its_annealed_coefficient(demos):
    anneal = 6 * 2 * N_STEPS
    model = rirl(demos, mu=1.0, bc_coef=2.0, bc_anneal_steps=anneal, bc_batch_size=4, bc_window_length=8)
    writer = capture_logger(model)
    model.learn(4 * 2 * N_STEPS)
    logged = [(r["time/total_timesteps"], r["bc/coef"]) for r in writer.records if "bc/coef" in r]
    assert len(logged) == 3  # train() of iteration k is dumped with iteration k + 1
    for steps, coef in logged:
        assert coef == pytest.approx(bc_coefficient(2.0, anneal, steps - 2 * N_STEPS))
    assert all(np.isfinite(r["bc/loss"]) for r in writer.records if "bc/loss" in r)
    assert all(
        r["bc/learning_rate"] == pytest.approx(r["bc/coef"] * model.learning_rate) for r in writer.records[1:]
    )


def test_auxiliary_loss_pulls_the_policy_towards_the_expert(demos):
    # lr_bc = 10 * 3e-4 = 3e-3, 10 steps after each of 4 PPO updates
    model = rirl(demos, mu=1.0, bc_coef=10.0, bc_n_updates=10, bc_batch_size=8, bc_window_length=16)
    model.learn(4 * 2 * N_STEPS)
    plain = rirl(demos, mu=1.0)
    plain.learn(4 * 2 * N_STEPS)
    assert demo_nll(model.policy, demos, model.device) < demo_nll(plain.policy, demos, plain.device) - 0.05


def test_options_off_or_annealed_to_zero_are_bit_identical_to_recurrent_ppo(demos):
    def trained(model):
        model.learn(3 * 2 * N_STEPS)
        return model.policy

    ppo = trained(RecurrentPPO(MlpLstmPolicy, cartpole_env(), policy_kwargs=POLICY, **PPO_ARGS))
    explicit_off = rirl(demos, mu=1.0, bc_warm_start=None, bc_coef=0.0, dagger=False)
    assert params_equal(trained(explicit_off), ppo)
    assert params_equal(trained(rirl(demos, mu=1.0, bc_coef=1.0, bc_anneal_steps=1)), ppo)  # coef 0 at once
    assert not params_equal(trained(rirl(demos, mu=1.0, bc_coef=1.0)), ppo)


# ---------------------------------------------------------------------------------------- save / load
def test_save_load_round_trip_with_the_options_on(tmp_path, demos):
    model = rirl(demos, bc_warm_start=WARM, bc_coef=0.5, bc_anneal_steps=10_000, bc_batch_size=4)
    model.learn(2 * 2 * N_STEPS)
    model.save(tmp_path / "m.zip")
    data, params, _ = load_from_zip_file(tmp_path / "m.zip")
    assert "bc_optimizer" not in data and "_dagger_memory" not in data and "demonstrations" not in data
    assert set(params) == {"policy", "policy.optimizer", "discriminator", "discriminator.optimizer"}

    loaded = RIRL.load(tmp_path / "m.zip", env=cartpole_env(), demonstrations=demos)
    assert (loaded.bc_warm_start, loaded.bc_coef, loaded.bc_anneal_steps, loaded.bc_batch_size) == (
        WARM, 0.5, 10_000, 4,
    )  # fmt: skip
    assert loaded.bc_warm_started and loaded.bc_optimizer is not None
    assert loaded._bc_rng.bit_generator.state == model._bc_rng.bit_generator.state
    assert params_equal(loaded.policy, model.policy)
    writer = capture_logger(loaded)
    loaded.learn(2 * 2 * N_STEPS, reset_num_timesteps=False)
    assert not any("bc/warm_start_loss" in r for r in writer.records)  # warm-started once only
    assert any("bc/coef" in r for r in writer.records)
    # the options can be switched on when loading a file saved without them
    plain = rirl(demos)
    plain.save(tmp_path / "plain.zip")
    switched = RIRL.load(tmp_path / "plain.zip", env=cartpole_env(), demonstrations=demos, bc_coef=0.5)
    switched.learn(2 * 2 * N_STEPS)


# ---------------------------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"bc_coef": -1.0}, ValueError, "bc_coef must be a finite number >= 0"),
        ({"bc_coef": "big"}, ValueError, "bc_coef must be"),
        ({"bc_anneal_steps": -5}, ValueError, "bc_anneal_steps must be None or an integer >= 0"),
        ({"bc_batch_size": 0}, ValueError, "bc_batch_size must be None or a positive integer"),
        ({"bc_window_length": 2.5}, ValueError, "bc_window_length must be None or a positive"),
        ({"bc_n_updates": 0}, ValueError, "bc_n_updates must be None or a positive"),
        ({"bc_warm_start": "yes"}, TypeError, "bc_warm_start must be None, a bool or a dict"),
        ({"bc_warm_start": {"epoch": 3}}, ValueError, r"unknown bc_warm_start key\(s\) \['epoch'\]"),
        ({"bc_warm_start": {"epochs": 0}}, ValueError, r"bc_warm_start\['epochs'\] must be a positive"),
        ({"bc_warm_start": {"learning_rate": 0}}, ValueError, "learning_rate'\\] must be a positive"),
        ({"bc_warm_start": {"window_length": 0}}, ValueError, "window_length'\\] must be None"),
        ({"bc_warm_start": {"critic": "no"}}, ValueError, "critic'\\] must be a bool"),
        ({"dagger": True}, ValueError, "dagger needs bc_coef > 0"),
        ({"dagger": {"fraction": 0.0}, "bc_coef": 1.0}, ValueError, r"dagger\['fraction'\] must be"),
        ({"dagger": {"n_rollouts": 0}, "bc_coef": 1.0}, ValueError, r"dagger\['n_rollouts'\] must be"),
        ({"dagger": {"beta": 0.5}, "bc_coef": 1.0}, ValueError, r"unknown dagger key\(s\) \['beta'\]"),
    ],
)
def test_invalid_options_fail_at_construction(demos, kwargs, error, match):
    with pytest.raises(error, match=match):
        rirl(demos, **kwargs)


def test_feed_forward_policies_take_no_window_length(demos):
    with pytest.raises(ValueError, match="bc_window_length must be 1"):
        IADRL(
            "MlpPolicy",
            cartpole_env(),
            demonstrations=demos,
            n_steps=N_STEPS,
            bc_coef=1.0,
            bc_window_length=4,
        )


def test_gail_takes_the_options_too(demos):
    from sb3_rirl.gail import GAIL

    model = GAIL("MlpPolicy", cartpole_env(), demonstrations=demos, policy_kwargs=TINY_MLP_POLICY,
                 discriminator_kwargs=TINY_MLP_D, bc_warm_start={**WARM, "batch_size": 1, "critic": False},
                 bc_coef=1.0, bc_batch_size=32, **PPO_ARGS)  # fmt: skip
    writer = capture_logger(model)
    model.learn(3 * 2 * N_STEPS)
    assert model.bc_warm_started and any("bc/loss" in r for r in writer.records)
    assert np.isnan(next(r for r in writer.records if "bc/warm_start_loss" in r)["bc/warm_start_value_loss"])


def test_dict_observations_and_multidiscrete_actions():
    import gymnasium as gym
    from stable_baselines3.common.env_util import make_vec_env
    from test_rirl import DictMultiDiscreteEnv

    if "DictMultiDiscreteBC-v0" not in gym.registry:
        gym.register("DictMultiDiscreteBC-v0", entry_point=DictMultiDiscreteEnv)
    dict_demos = record("DictMultiDiscreteBC-v0", expert=lambda obs: np.array([obs["target"], 1]), n_episodes=4,
                        seed=0)  # fmt: skip
    model = RIRL("MultiInputLstmPolicy", make_vec_env("DictMultiDiscreteBC-v0", n_envs=2, seed=0),
                 demonstrations=dict_demos, policy_kwargs=POLICY, discriminator_kwargs=TINY_RECURRENT_D,
                 bc_warm_start=WARM, bc_coef=1.0, **PPO_ARGS)  # fmt: skip
    before = demo_nll(model.policy, dict_demos, model.device)
    model.learn(2 * 2 * N_STEPS)
    assert demo_nll(model.policy, dict_demos, model.device) < before - 0.5

"""RIRL / IADRL / GAIL as SB3 algorithms: exact equivalence at mu=1, save/load, spaces, ALGOS."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from adversarial_fixtures import (
    TINY_MLP_D,
    TINY_MLP_POLICY,
    TINY_POLICY,
    TINY_RECURRENT_D,
    cartpole_demos,
    cartpole_env,
    make_probe,
)
from sb3_contrib import RecurrentPPO
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.vec_env import VecNormalize

from sb3_rirl.algos import ALGOS
from sb3_rirl.demos import Demonstrations, record
from sb3_rirl.gail import GAIL
from sb3_rirl.iadrl import IADRL
from sb3_rirl.networks.policies import MlpLstmPolicy, MultiInputLstmPolicy
from sb3_rirl.rirl import RIRL

N_STEPS = 16
PPO_ARGS = {"n_steps": N_STEPS, "batch_size": 16, "n_epochs": 2, "seed": 3}


@pytest.fixture(scope="module")
def demos():
    return cartpole_demos()


def params_equal(a: th.nn.Module, b: th.nn.Module) -> bool:
    sa, sb = a.state_dict(), b.state_dict()
    return sa.keys() == sb.keys() and all(th.equal(sa[k], sb[k]) for k in sa)


def test_algos_registry():
    assert set(ALGOS) == {"rirl", "rirl_tuned", "iadrl", "iadrl_tuned", "gail", "ppo", "ppo_lstm"}
    assert ALGOS["rirl"] is ALGOS["rirl_tuned"] is RIRL  # two YAML files, one class
    assert ALGOS["iadrl"] is ALGOS["iadrl_tuned"] is IADRL
    assert (ALGOS["iadrl"], ALGOS["gail"], ALGOS["ppo"]) == (IADRL, GAIL, PPO)
    # sb3-contrib's RecurrentPPO plus sequence_length, RIRL's base (tests/test_sequence_length.py)
    assert ALGOS["ppo_lstm"].__bases__ == (RecurrentPPO,) and issubclass(RIRL, ALGOS["ppo_lstm"])
    assert RIRL.policy_aliases["MlpLstmPolicy"] is MlpLstmPolicy
    assert RIRL.policy_aliases["MultiInputLstmPolicy"] is MultiInputLstmPolicy


def test_default_sizes_follow_the_paper(demos):
    model = RIRL("MlpLstmPolicy", cartpole_env(), demonstrations=demos)
    assert model.policy.lstm_actor.hidden_size == 128
    assert [m.out_features for m in model.policy.mlp_extractor.policy_net if isinstance(m, th.nn.Linear)] == [
        512
    ] * 3
    assert model.discriminator.lstm.hidden_size == 128
    assert [m.out_features for m in model.discriminator.head if isinstance(m, th.nn.Linear)] == [128, 128, 1]
    assert model._disc_config.window_length == 32 and model._disc_config.batch_size == 16
    short = RIRL(
        "MlpLstmPolicy", cartpole_env(), demonstrations=demos, n_steps=N_STEPS, policy_kwargs=TINY_POLICY
    )
    assert short._disc_config.window_length == N_STEPS  # the default window fits the rollout
    iadrl = IADRL("MlpPolicy", cartpole_env(), demonstrations=demos)
    assert [m.out_features for m in iadrl.policy.mlp_extractor.value_net if isinstance(m, th.nn.Linear)] == [
        512
    ] * 3


@pytest.mark.parametrize("context", ["window", "stored"])
def test_rirl_with_mu_one_is_exactly_recurrent_ppo(demos, context):
    env_kwargs = {"max_episode_steps": 20}  # truncations exercise the bootstrap path
    rirl = RIRL(
        MlpLstmPolicy, make_vec_env("CartPoleNoVel-v1", 2, seed=1, env_kwargs=env_kwargs), demonstrations=demos,
        mu=1.0, policy_kwargs=TINY_POLICY, discriminator_kwargs=dict(TINY_RECURRENT_D, context=context), **PPO_ARGS,
    )  # fmt: skip
    d_init = [p.detach().clone() for p in rirl.discriminator.parameters()]
    rirl.learn(3 * 2 * N_STEPS)  # each model is built and trained in turn: the seed is set at construction
    ppo = RecurrentPPO(
        MlpLstmPolicy, make_vec_env("CartPoleNoVel-v1", 2, seed=1, env_kwargs=env_kwargs),
        policy_kwargs=TINY_POLICY, **PPO_ARGS,
    )  # fmt: skip
    ppo.learn(3 * 2 * N_STEPS)
    assert params_equal(rirl.policy, ppo.policy)
    assert not params_equal(
        ppo.policy, RecurrentPPO(MlpLstmPolicy, cartpole_env(), policy_kwargs=TINY_POLICY, **PPO_ARGS).policy
    )
    assert any(not th.equal(a, b) for a, b in zip(d_init, rirl.discriminator.parameters(), strict=True)), (
        "D must still train"
    )


def test_the_recurrent_d_is_regularised_by_default_and_the_mlp_d_is_not(demos):
    rirl = RIRL(MlpLstmPolicy, cartpole_env(), demonstrations=demos, policy_kwargs=TINY_POLICY, **PPO_ARGS)
    iadrl = IADRL(
        "MlpPolicy", cartpole_env(), demonstrations=demos, policy_kwargs=TINY_MLP_POLICY, **PPO_ARGS
    )
    assert rirl._disc_config.gradient_penalty == 10.0 and iadrl._disc_config.gradient_penalty == 0.0
    assert (
        rirl._disc_config.context == "window" and rirl._disc_config.context_stride == N_STEPS // 4
    )  # window 16
    off = RIRL(MlpLstmPolicy, cartpole_env(), demonstrations=demos, policy_kwargs=TINY_POLICY,
               discriminator_kwargs={"gradient_penalty": 0.0}, **PPO_ARGS)  # fmt: skip
    assert off._disc_config.gradient_penalty == 0.0


def test_mu_one_is_exactly_recurrent_ppo_under_reward_normalisation(demos):
    """With VecNormalize(norm_reward=True) the compound reward is normalised by RIRL's own copy of
    VecNormalize's scheme: at mu=1 that must reproduce VecNormalize's rewards bit for bit."""
    env_kwargs = {"max_episode_steps": 20}

    def env():
        return VecNormalize(make_vec_env("CartPoleNoVel-v1", 2, seed=1, env_kwargs=env_kwargs), gamma=0.9)

    rirl = RIRL(
        MlpLstmPolicy, env(), demonstrations=demos, mu=1.0, policy_kwargs=TINY_POLICY,
        discriminator_kwargs=TINY_RECURRENT_D, **PPO_ARGS,
    )  # fmt: skip
    rirl.learn(3 * 2 * N_STEPS)
    ppo = RecurrentPPO(MlpLstmPolicy, env(), policy_kwargs=TINY_POLICY, **PPO_ARGS)
    ppo.learn(3 * 2 * N_STEPS)
    assert params_equal(rirl.policy, ppo.policy)
    assert rirl._compound_normalizer.ret_rms.count == ppo.get_vec_normalize_env().ret_rms.count


def test_compound_reward_is_built_from_raw_env_rewards_under_reward_normalisation(demos):
    """mu means the same with and without norm_reward: the buffer holds normalise(mu*r_env_raw + (1-mu)*r_im),
    checked against an independent float64 replay of VecNormalize's return-based scaling."""
    gamma, mu = 0.9, 0.5
    venv = VecNormalize(
        make_vec_env("CartPoleNoVel-v1", 2, seed=1, env_kwargs={"max_episode_steps": 20}), gamma=gamma
    )
    model = make_probe(RIRL)(
        MlpLstmPolicy, venv, demonstrations=demos, mu=mu, reward_form="logit", policy_kwargs=TINY_POLICY,
        discriminator_kwargs=TINY_RECURRENT_D, **PPO_ARGS,
    )  # fmt: skip
    model.learn(3 * 2 * N_STEPS)
    returns, var_rms = np.zeros(2), RunningMeanStd(shape=())
    for rec in model.records:
        raw = np.ones_like(rec["env"])  # CartPole pays 1 per step
        compound = mu * raw + (1 - mu) * np.clip(rec["logits"].astype(np.float64), -10, 10)
        dones = np.concatenate([rec["episode_starts"][1:], rec["last_dones"][None]]).astype(bool)
        expected = np.zeros_like(compound)
        for t in range(compound.shape[0]):
            returns = returns * gamma + compound[t]
            var_rms.update(returns)
            expected[t] = np.clip(compound[t] / np.sqrt(var_rms.var + 1e-8), -10, 10)
            returns[dones[t]] = 0
        bootstrap = rec["before"] - rec["env"]
        assert np.allclose(rec["after"] - bootstrap, expected, atol=1e-5)
        # and not the old mix of the normalised env reward
        r_im = np.clip(rec["logits"], -10, 10)
        assert not np.allclose(rec["after"] - bootstrap, mu * rec["env"] + (1 - mu) * r_im, atol=1e-3)


def test_iadrl_with_mu_one_is_exactly_ppo(demos):
    iadrl = IADRL(
        "MlpPolicy", cartpole_env(seed=2), demonstrations=demos, mu=1.0, policy_kwargs=TINY_MLP_POLICY,
        discriminator_kwargs=TINY_MLP_D, **PPO_ARGS,
    )  # fmt: skip
    iadrl.learn(3 * 2 * N_STEPS)
    ppo = PPO("MlpPolicy", cartpole_env(seed=2), policy_kwargs=TINY_MLP_POLICY, **PPO_ARGS)
    ppo.learn(3 * 2 * N_STEPS)
    assert params_equal(iadrl.policy, ppo.policy)


def test_save_load_round_trip_and_resume(tmp_path, demos):
    env = cartpole_env()
    model = RIRL(
        "MlpLstmPolicy", env, demonstrations=demos, mu=0.5, reward_form="neg_log_1m_d", policy_kwargs=TINY_POLICY,
        discriminator_kwargs=TINY_RECURRENT_D, normalize_imitation_reward=True, **PPO_ARGS,
    )  # fmt: skip
    model.learn(2 * 2 * N_STEPS)
    path = tmp_path / "rirl.zip"
    model.save(path)

    data, params, _ = load_from_zip_file(path)
    assert {"discriminator", "discriminator.optimizer"} <= set(params)
    assert "demonstrations" not in data and "_demonstrations" not in data and "_disc_state" not in data

    loaded = RIRL.load(path, env=cartpole_env(), demonstrations=demos)
    assert (loaded.mu, loaded.reward_form, loaded.discriminator_kwargs) == (
        0.5,
        "neg_log_1m_d",
        TINY_RECURRENT_D,
    )
    assert params_equal(loaded.policy, model.policy) and params_equal(
        loaded.discriminator, model.discriminator
    )
    assert (
        loaded.discriminator.optimizer.state_dict()["state"][0]["step"]
        == model.discriminator.optimizer.state_dict()["state"][0]["step"]
    )
    assert loaded._imitation_reward_rms.count == model._imitation_reward_rms.count
    assert loaded._disc_rng.bit_generator.state == model._disc_rng.bit_generator.state

    obs = cartpole_env().reset()
    starts = np.ones(2, dtype=bool)
    a1, s1 = model.predict(obs, episode_start=starts, deterministic=True)
    a2, s2 = loaded.predict(obs, episode_start=starts, deterministic=True)
    assert np.array_equal(a1, a2) and all(np.array_equal(x, y) for x, y in zip(s1, s2, strict=True))
    steps = demos.episode(0)
    assert np.array_equal(
        model.discriminator_logits(steps["observations"], steps["actions"]),
        loaded.discriminator_logits(steps["observations"], steps["actions"]),
    )
    loaded.learn(2 * N_STEPS, reset_num_timesteps=False)
    assert loaded.num_timesteps == model.num_timesteps + 2 * N_STEPS
    # another number of envs: D's state is rebuilt for it (it is not part of the file)
    wider = RIRL.load(path, env=cartpole_env(n_envs=3), demonstrations=demos)
    assert wider._disc_state[0].shape[1] == 3
    wider.learn(3 * N_STEPS)
    # without an env: prediction only
    a3, _ = RIRL.load(path).predict(obs, episode_start=starts, deterministic=True)
    assert np.array_equal(a1, a3)


def test_demonstrations_path_survives_save_and_load(tmp_path, demos):
    demos.save(tmp_path / "d.npz")
    model = RIRL("MlpLstmPolicy", cartpole_env(), demonstrations=str(tmp_path / "d.npz"), policy_kwargs=TINY_POLICY,
                 discriminator_kwargs=TINY_RECURRENT_D, **PPO_ARGS)  # fmt: skip
    model.save(tmp_path / "m.zip")
    loaded = RIRL.load(tmp_path / "m.zip", env=cartpole_env())
    assert loaded.demonstrations == str(tmp_path / "d.npz")
    loaded.learn(2 * N_STEPS)
    assert loaded.expert_demonstrations == demos


def test_relative_demonstrations_path_works_from_another_directory(tmp_path, demos, monkeypatch):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    monkeypatch.chdir(tmp_path / "a")
    demos.save("d.npz")
    model = RIRL("MlpLstmPolicy", cartpole_env(), demonstrations="d.npz", policy_kwargs=TINY_POLICY,
                 discriminator_kwargs=TINY_RECURRENT_D, **PPO_ARGS)  # fmt: skip
    model.save("m.zip")
    monkeypatch.chdir(tmp_path / "b")
    loaded = RIRL.load(tmp_path / "a" / "m.zip", env=cartpole_env())
    assert loaded.demonstrations == str(tmp_path / "a" / "d.npz")
    loaded.learn(2 * N_STEPS)
    assert loaded.expert_demonstrations == demos
    (tmp_path / "a" / "d.npz").unlink()
    moved = RIRL.load(tmp_path / "a" / "m.zip", env=cartpole_env())
    with pytest.raises(
        FileNotFoundError, match=r"does not exist.*RIRL.load\(path, env=env, demonstrations=\.\.\.\)"
    ):
        moved.learn(2 * N_STEPS)
    again = RIRL.load(tmp_path / "a" / "m.zip", env=cartpole_env(), demonstrations=demos)
    again.learn(2 * N_STEPS)
    assert again.expert_demonstrations == demos


def test_loading_a_rirl_file_with_recurrent_ppo_fails_clearly(tmp_path, demos):
    model = RIRL("MlpLstmPolicy", cartpole_env(), demonstrations=demos, policy_kwargs=TINY_POLICY,
                 discriminator_kwargs=TINY_RECURRENT_D, **PPO_ARGS)  # fmt: skip
    model.save(tmp_path / "rirl.zip")
    with pytest.raises(ValueError, match="Key discriminator is an invalid object name"):
        RecurrentPPO.load(tmp_path / "rirl.zip")


def test_loading_a_recurrent_ppo_file_with_rirl_fails_clearly(tmp_path):
    RecurrentPPO(MlpLstmPolicy, cartpole_env(), policy_kwargs=TINY_POLICY, **PPO_ARGS).save(
        tmp_path / "ppo.zip"
    )
    with pytest.raises(ValueError, match="Names of parameters do not match.*discriminator"):
        RIRL.load(tmp_path / "ppo.zip")


def test_box_actions_with_gsde_on_pendulum():
    env = make_vec_env("PendulumNoVel-v1", n_envs=2, seed=0)
    rng = np.random.default_rng(0)
    # a 'policy' that saturates its torque: stored actions are clipped to the action bounds
    demos = record("PendulumNoVel-v1", expert=lambda obs: np.array([2.0 * np.sign(obs[1] + 1e-3)], np.float32),
                   n_episodes=2, seed=0, env_kwargs={"max_episode_steps": 30})  # fmt: skip
    model = RIRL("MlpLstmPolicy", env, demonstrations=demos, use_sde=True, sde_sample_freq=4,
                 policy_kwargs=TINY_POLICY, discriminator_kwargs=TINY_RECURRENT_D, **PPO_ARGS)  # fmt: skip
    model.learn(2 * 2 * N_STEPS)
    wild = rng.normal(0, 50, size=(5, 1)).astype(np.float32)
    feats = model.discriminator.action_features(th.as_tensor(wild), (5,))
    assert feats.abs().max() <= 2.0


class DictMultiDiscreteEnv(gym.Env):
    """A tiny env with Dict observations and MultiDiscrete actions (reward: match the target digit)."""

    observation_space = gym.spaces.Dict(
        {"pos": gym.spaces.Box(-1.0, 1.0, (2,), np.float32), "target": gym.spaces.Discrete(3)}
    )
    action_space = gym.spaces.MultiDiscrete([3, 2])

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.target = 0, int(self.np_random.integers(3))
        return self._obs(), {}

    def _obs(self):
        return {"pos": self.np_random.uniform(-1, 1, 2).astype(np.float32), "target": self.target}

    def step(self, action):
        self.t += 1
        return self._obs(), float(action[0] == self.target), False, self.t >= 10, {}


def test_dict_observations_and_multidiscrete_actions():
    gym.register("DictMultiDiscrete-v0", entry_point=DictMultiDiscreteEnv)
    demos = record(
        "DictMultiDiscrete-v0", expert=lambda obs: np.array([obs["target"], 1]), n_episodes=2, seed=0
    )
    assert isinstance(demos, Demonstrations)
    env = make_vec_env("DictMultiDiscrete-v0", n_envs=2, seed=0)
    model = RIRL("MultiInputLstmPolicy", env, demonstrations=demos, policy_kwargs=TINY_POLICY,
                 discriminator_kwargs=TINY_RECURRENT_D, **PPO_ARGS)  # fmt: skip
    assert isinstance(model.policy, MultiInputLstmPolicy)
    model.learn(2 * 2 * N_STEPS)
    gail = GAIL("MultiInputPolicy", env, demonstrations=demos, policy_kwargs=TINY_MLP_POLICY,
                discriminator_kwargs=TINY_MLP_D, **PPO_ARGS)  # fmt: skip
    gail.learn(2 * N_STEPS)


def test_unsupported_spaces_fail_at_construction(demos):
    class TupleObsEnv(DictMultiDiscreteEnv):
        observation_space = gym.spaces.Tuple([gym.spaces.Discrete(2), gym.spaces.Discrete(2)])

    with pytest.raises(ValueError, match="the discriminator does not support Tuple observations"):
        IADRL("MlpPolicy", TupleObsEnv(), demonstrations=demos, n_steps=N_STEPS)


@pytest.mark.parametrize(("cls", "base", "policy"), [(RIRL, RecurrentPPO, "MlpLstmPolicy"), (IADRL, PPO, "MlpPolicy"),
                                                     (GAIL, PPO, "MlpPolicy")])  # fmt: skip
def test_positional_arguments_are_the_base_algorithms(cls, base, policy, demos):
    """A drop-in: ``RIRL(policy, env, learning_rate, n_steps, batch_size, ...)`` as ``RecurrentPPO(...)``."""
    model = cls(policy, cartpole_env(), 1e-3, 16, 8, 3, demonstrations=demos)
    assert (model.learning_rate, model.n_steps, model.batch_size, model.n_epochs) == (1e-3, 16, 8, 3)
    stock = base(policy, cartpole_env(), 1e-3, 16, 8, 3)
    assert (stock.learning_rate, stock.n_steps, stock.batch_size, stock.n_epochs) == (1e-3, 16, 8, 3)
    with pytest.raises(TypeError, match="multiple values for argument"):
        cls(policy, cartpole_env(), 1e-3, 16, n_steps=32)
    with pytest.raises(TypeError, match="positional arguments"):
        cls(policy, cartpole_env(), *range(40))

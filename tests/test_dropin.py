"""RIRL(mu=1.0) as a drop-in for sb3-contrib's RecurrentPPO, case by case.

Mirrors sb3-contrib's own ``tests/test_lstm.py`` (v2.9: ``test_env``, ``test_cnn``, ``test_policy_kwargs``,
``test_check``, ``test_run``, ``test_run_sde``, ``test_dict_obs`` and, shrunk to a few hundred steps, the
slow ``test_ppo_lstm_performance`` with VecNormalize and TimeLimit truncation) with ``RIRL`` in place of
``RecurrentPPO`` and the same arguments, plus: recurrent ``predict`` with states and episode starts,
save/load of the Dict and image models, positional arguments, and ``mu=1`` equality with RecurrentPPO in the
configurations the rest of the suite does not train (images, Dict observations, shared / critic LSTMs, gSDE).

RIRL needs demonstrations; each case records a few short episodes of a simple rule (or a constant action)
on the very env it trains on, with ``sb3_rirl.demos.record``, as a user would.

Already covered elsewhere, not repeated here (tests/test_rirl.py):

- ``test_rirl_with_mu_one_is_exactly_recurrent_ppo``: mu=1 gives RecurrentPPO's exact policy parameters
  (CartPoleNoVel, 2 envs, TimeLimit truncations), while the discriminator still trains;
- ``test_mu_one_is_exactly_recurrent_ppo_under_reward_normalisation``: the same under VecNormalize;
- ``test_positional_arguments_are_the_base_algorithms``: ``(learning_rate, n_steps, batch_size, n_epochs)``;
- ``test_save_load_round_trip_and_resume``: save/load of an MlpLstmPolicy model, predictions, resume.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from gymnasium.envs.classic_control import CartPoleEnv
from gymnasium.wrappers import TimeLimit
from sb3_contrib import RecurrentPPO
from stable_baselines3.common.callbacks import EvalCallback
from stable_baselines3.common.env_checker import check_env
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.envs import FakeImageEnv
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import VecNormalize, VecTransposeImage

from sb3_rirl import RIRL
from sb3_rirl.demos import Demonstrations, record

# sb3_rirl's fast LSTM policies, through the public aliases (their module is not part of the drop-in API)
MlpLstmPolicy = RIRL.policy_aliases["MlpLstmPolicy"]
CnnLstmPolicy = RIRL.policy_aliases["CnnLstmPolicy"]
MultiInputLstmPolicy = RIRL.policy_aliases["MultiInputLstmPolicy"]

# A small discriminator keeps every case fast; the default one (LSTM 128, 2x128) is used where the case
# passes no policy_kwargs either (test_run, test_run_sde), as a user swapping the class name would.
SMALL_D = {"lstm_hidden_size": 8, "net_arch": [8], "batch_size": 4, "n_updates": 2}


# ---------------------------------------------------------------------------------------- envs (test_lstm.py)
class ToDictWrapper(gym.Wrapper):
    """sb3-contrib's wrapper to test MultiInputLstmPolicy on Dict observations."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.observation_space = spaces.Dict({"obs": self.env.observation_space})

    def reset(self, **kwargs: Any) -> tuple[dict[str, np.ndarray], dict]:
        return {"obs": self.env.reset(**kwargs)[0]}, {}

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict]:
        obs, reward, done, truncated, infos = self.env.step(action)
        return {"obs": obs}, reward, done, truncated, infos


class CartPoleNoVelEnv(CartPoleEnv):
    """sb3-contrib's CartPoleEnv with the velocities removed (positions only: needs memory)."""

    def __init__(self) -> None:
        super().__init__()
        high = np.array([self.x_threshold * 2, self.theta_threshold_radians * 2]).astype(np.float32)
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)

    @staticmethod
    def _pos_obs(full_obs: np.ndarray) -> np.ndarray:
        xpos, _xvel, thetapos, _thetavel = full_obs
        return np.array([xpos, thetapos], dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        full_obs, info = super().reset(seed=seed, options=options)
        return CartPoleNoVelEnv._pos_obs(full_obs), info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        full_obs, rew, terminated, truncated, info = super().step(action)
        return CartPoleNoVelEnv._pos_obs(full_obs), rew, terminated, truncated, info


def image_env(channel_first: bool = False) -> FakeImageEnv:
    return FakeImageEnv(screen_height=40, screen_width=40, n_channels=3, channel_first=channel_first)


class SeededFakeImageEnv(FakeImageEnv):
    """FakeImageEnv whose images follow the reset seed (FakeImageEnv samples its observation space, which
    ``reset(seed=...)`` leaves unseeded: two stock RecurrentPPO runs with one seed already differ on it)."""

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        if seed is not None:
            self.observation_space.seed(seed)
        return super().reset(seed=seed, options=options)


def seeded_image_env() -> SeededFakeImageEnv:
    return SeededFakeImageEnv(screen_height=40, screen_width=40, n_channels=3)


# ---------------------------------------------------------------------------------------- demonstrations
def balance(obs: np.ndarray) -> int:
    """CartPole-v1: push towards the side the pole leans to (angle plus angular velocity)."""
    return int(obs[2] + 0.5 * obs[3] > 0.0)


@pytest.fixture(scope="module")
def cartpole_demos() -> Demonstrations:
    return record("CartPole-v1", expert=balance, n_episodes=2, seed=0, env_kwargs={"max_episode_steps": 40})


@pytest.fixture(scope="module")
def pendulum_demos() -> Demonstrations:
    expert = lambda obs: np.array([2.0 * np.sign(obs[2] + 1e-3)], dtype=np.float32)  # noqa: E731
    return record("Pendulum-v1", expert=expert, n_episodes=2, seed=0, env_kwargs={"max_episode_steps": 40})


@pytest.fixture(scope="module")
def dict_demos() -> Demonstrations:
    env = ToDictWrapper(gym.make("CartPole-v1", max_episode_steps=40))
    return record(env, expert=lambda obs: balance(obs["obs"]), n_episodes=2, seed=0)


@pytest.fixture(scope="module")
def image_demos() -> Demonstrations:
    """Recorded on the env exactly as it is passed to RIRL (channel-last, as SB3's FakeImageEnv default)."""
    return record(image_env(), expert=lambda obs: 0, n_episodes=2, seed=0)


@pytest.fixture(scope="module")
def image_demos_channel_first() -> Demonstrations:
    return record(image_env(channel_first=True), expert=lambda obs: 0, n_episodes=2, seed=0)


def novel_env() -> gym.Env:
    return TimeLimit(CartPoleNoVelEnv(), max_episode_steps=20)  # short: truncations in every rollout


@pytest.fixture(scope="module")
def novel_demos() -> Demonstrations:
    return record(novel_env(), expert=lambda obs: int(obs[1] > 0.0), n_episodes=2, seed=0)


def params_equal(a: th.nn.Module, b: th.nn.Module) -> bool:
    sa, sb = a.state_dict(), b.state_dict()
    return sa.keys() == sb.keys() and all(th.equal(sa[k], sb[k]) for k in sa)


# ---------------------------------------------------------------------------------------- test_lstm.py cases
def test_env():
    check_env(CartPoleNoVelEnv())


LSTM_KWARGS = [
    {},
    dict(shared_lstm=True, enable_critic_lstm=False),
    dict(enable_critic_lstm=True, lstm_hidden_size=4, lstm_kwargs=dict(dropout=0.5), n_lstm_layers=2),
    dict(enable_critic_lstm=False, lstm_hidden_size=4, lstm_kwargs=dict(dropout=0.5), n_lstm_layers=2),
]
CNN_KWARGS = [
    LSTM_KWARGS[0],
    {"share_features_extractor": False},
    *LSTM_KWARGS[1:],
    dict(enable_critic_lstm=False, lstm_hidden_size=4, share_features_extractor=False),
]


@pytest.mark.parametrize("policy_kwargs", CNN_KWARGS)
def test_cnn(policy_kwargs, image_demos):
    model = RIRL(
        "CnnLstmPolicy",
        image_env(),
        n_steps=16,
        seed=0,
        policy_kwargs=dict(**policy_kwargs, features_extractor_kwargs=dict(features_dim=32)),
        n_epochs=2,
        demonstrations=image_demos,
        mu=1.0,
        discriminator_kwargs=SMALL_D,
    )
    assert isinstance(model.get_env(), VecTransposeImage)  # as RecurrentPPO: SB3 transposes HWC images
    model.learn(total_timesteps=32)
    assert model.num_timesteps == 32


def test_cnn_channel_first_images(image_demos_channel_first):
    """Control for test_cnn: with channel-first images SB3 does not transpose, and images otherwise work."""
    model = RIRL(
        "CnnLstmPolicy",
        image_env(channel_first=True),
        n_steps=16,
        seed=0,
        n_epochs=2,
        policy_kwargs=dict(features_extractor_kwargs=dict(features_dim=32)),
        demonstrations=image_demos_channel_first,
        mu=1.0,
        discriminator_kwargs=SMALL_D,
    )
    assert not isinstance(model.get_env(), VecTransposeImage)
    model.learn(total_timesteps=32)
    assert model.num_timesteps == 32


@pytest.mark.parametrize("policy_kwargs", LSTM_KWARGS)
def test_policy_kwargs(policy_kwargs, cartpole_demos):
    model = RIRL(
        "MlpLstmPolicy",
        "CartPole-v1",
        n_steps=16,
        seed=0,
        policy_kwargs=policy_kwargs,
        demonstrations=cartpole_demos,
        mu=1.0,
        discriminator_kwargs=SMALL_D,
    )
    model.learn(total_timesteps=32)
    assert model.num_timesteps == 32


def test_check(cartpole_demos):
    policy_kwargs = dict(shared_lstm=True, enable_critic_lstm=True)
    with pytest.raises(AssertionError):
        RIRL(
            "MlpLstmPolicy",
            "CartPole-v1",
            n_steps=16,
            seed=0,
            policy_kwargs=policy_kwargs,
            demonstrations=cartpole_demos,
            mu=1.0,
        )

    policy_kwargs = dict(shared_lstm=True, enable_critic_lstm=False, share_features_extractor=False)
    with pytest.raises(AssertionError):
        RIRL(
            "MlpLstmPolicy",
            "CartPole-v1",
            n_steps=16,
            seed=0,
            policy_kwargs=policy_kwargs,
            demonstrations=cartpole_demos,
            mu=1.0,
        )


@pytest.mark.parametrize("env", ["Pendulum-v1", "CartPole-v1"])
def test_run(env, cartpole_demos, pendulum_demos):
    demos = pendulum_demos if env == "Pendulum-v1" else cartpole_demos
    model = RIRL("MlpLstmPolicy", env, n_steps=16, seed=0, demonstrations=demos, mu=1.0)
    model.learn(total_timesteps=32)
    assert model.num_timesteps == 32


def test_run_sde(pendulum_demos):
    model = RIRL(
        "MlpLstmPolicy",
        "Pendulum-v1",
        n_steps=16,
        seed=0,
        sde_sample_freq=4,
        use_sde=True,
        clip_range_vf=0.1,
        demonstrations=pendulum_demos,
        mu=1.0,
    )
    model.learn(total_timesteps=200)
    assert model.num_timesteps >= 200


@pytest.mark.parametrize("policy_kwargs", LSTM_KWARGS)
def test_dict_obs(policy_kwargs, dict_demos):
    env = make_vec_env("CartPole-v1", n_envs=1, wrapper_class=ToDictWrapper)
    model = RIRL(
        "MultiInputLstmPolicy",
        env,
        n_steps=32,
        policy_kwargs=policy_kwargs,
        demonstrations=dict_demos,
        mu=1.0,
        discriminator_kwargs=SMALL_D,
    ).learn(64)
    assert isinstance(model, RIRL) and isinstance(model.policy, MultiInputLstmPolicy)
    evaluate_policy(model, env, n_eval_episodes=2, warn=False)


def test_vec_normalize_with_time_limit(novel_demos):
    """test_ppo_lstm_performance's set-up (CartPoleNoVel + TimeLimit, VecNormalize, an EvalCallback on a
    VecNormalize(training=False, norm_reward=False) env), shrunk: a short run, no reward threshold."""
    env = VecNormalize(make_vec_env(novel_env, n_envs=2, seed=0))
    eval_env = VecNormalize(make_vec_env(novel_env, n_envs=2, seed=1), training=False, norm_reward=False)
    eval_callback = EvalCallback(eval_env, n_eval_episodes=2, eval_freq=64 // env.num_envs)
    model = RIRL(
        "MlpLstmPolicy",
        env,
        n_steps=32,
        learning_rate=0.0007,
        batch_size=32,
        seed=1,
        n_epochs=2,
        max_grad_norm=1,
        gae_lambda=0.98,
        policy_kwargs=dict(
            net_arch=dict(vf=[8], pi=[]), lstm_hidden_size=8, ortho_init=False, enable_critic_lstm=True
        ),
        demonstrations=novel_demos,
        mu=1.0,
        discriminator_kwargs=SMALL_D,
    )
    model.learn(total_timesteps=192, callback=eval_callback)
    assert model.num_timesteps == 192
    assert any(info["l"] == 20 for info in model.ep_info_buffer), "no episode was truncated by TimeLimit"
    assert np.isfinite(eval_callback.last_mean_reward) and eval_callback.n_calls > 0
    # the eval env got the training statistics (sync_envs_normalization), as with RecurrentPPO
    assert np.array_equal(eval_env.obs_rms.mean, env.obs_rms.mean)
    mean_reward, _ = evaluate_policy(model, env, n_eval_episodes=2, warn=False)
    assert np.isfinite(mean_reward)


# ---------------------------------------------------------------------------------------- predict, save/load
def test_predict_with_states_and_episode_starts(cartpole_demos):
    """The loop of sb3-contrib's RecurrentPPO docs; the states are RecurrentPPO's, step for step."""
    n_envs = 2
    env = make_vec_env("CartPole-v1", n_envs=n_envs, seed=0)
    model = RIRL(
        "MlpLstmPolicy",
        env,
        n_steps=16,
        seed=0,
        policy_kwargs={"lstm_hidden_size": 8, "net_arch": [8]},
        demonstrations=cartpole_demos,
        mu=1.0,
        discriminator_kwargs=SMALL_D,
    ).learn(32)
    stock = RecurrentPPO(
        "MlpLstmPolicy",
        make_vec_env("CartPole-v1", n_envs=n_envs, seed=0),
        n_steps=16,
        seed=0,
        policy_kwargs={"lstm_hidden_size": 8, "net_arch": [8]},
    )
    stock.policy.load_state_dict(model.policy.state_dict())  # the fast policy loads into the stock one

    obs = env.reset()
    lstm_states, stock_states = None, None
    episode_starts = np.ones((n_envs,), dtype=bool)
    for _ in range(30):
        action, lstm_states = model.predict(
            obs, state=lstm_states, episode_start=episode_starts, deterministic=True
        )
        stock_action, stock_states = stock.predict(
            obs, state=stock_states, episode_start=episode_starts, deterministic=True
        )
        assert action.shape == (n_envs,) and np.array_equal(action, stock_action)
        assert isinstance(lstm_states, tuple) and len(lstm_states) == 2
        assert lstm_states[0].shape == (1, n_envs, 8)
        for ours, theirs in zip(lstm_states, stock_states, strict=True):
            np.testing.assert_allclose(ours, theirs, rtol=1e-5, atol=1e-6)
        obs, _, dones, _ = env.step(action)
        episode_starts = dones
    # a single (unbatched) observation, and no state: as RecurrentPPO.predict
    single_obs, _ = gym.make("CartPole-v1").reset(seed=0)
    action, state = model.predict(single_obs, deterministic=True)
    stock_action, _ = stock.predict(single_obs, deterministic=True)
    assert np.ndim(action) == 0 and action == stock_action and state[0].shape == (1, 1, 8)


def _save_load_round_trip(model: RIRL, env: Any, demos: Demonstrations, tmp_path: Any) -> None:
    model.learn(32)
    model.save(tmp_path / "model.zip")
    loaded = RIRL.load(tmp_path / "model.zip", env=env, demonstrations=demos)
    assert params_equal(loaded.policy, model.policy)
    assert params_equal(loaded.discriminator, model.discriminator)
    venv = loaded.get_env()  # the VecEnv SB3 made of ``env`` (VecTransposeImage for HWC images)
    obs = venv.reset()
    starts = np.ones((venv.num_envs,), dtype=bool)
    a1, s1 = model.predict(obs, episode_start=starts, deterministic=True)
    a2, s2 = loaded.predict(obs, episode_start=starts, deterministic=True)
    assert np.array_equal(a1, a2) and all(np.array_equal(x, y) for x, y in zip(s1, s2, strict=True))
    loaded.learn(32, reset_num_timesteps=False)
    assert loaded.num_timesteps == model.num_timesteps + 32


def test_save_load_dict_obs(tmp_path, dict_demos):
    env = make_vec_env("CartPole-v1", n_envs=1, wrapper_class=ToDictWrapper, seed=0)
    model = RIRL(
        "MultiInputLstmPolicy",
        env,
        n_steps=16,
        seed=0,
        policy_kwargs={"lstm_hidden_size": 8, "net_arch": [8]},
        demonstrations=dict_demos,
        mu=1.0,
        discriminator_kwargs=SMALL_D,
    )
    _save_load_round_trip(model, env, dict_demos, tmp_path)


def test_save_load_cnn(tmp_path, image_demos):
    model = RIRL(
        "CnnLstmPolicy",
        image_env(),
        n_steps=16,
        seed=0,
        n_epochs=2,
        policy_kwargs=dict(lstm_hidden_size=8, features_extractor_kwargs=dict(features_dim=32)),
        demonstrations=image_demos,
        mu=1.0,
        discriminator_kwargs=SMALL_D,
    )
    # load is given the raw env, as RecurrentPPO.load would be: SB3 wraps it the same way again
    _save_load_round_trip(model, image_env(), image_demos, tmp_path)


# ---------------------------------------------------------------------------------------- drop-in signature
def test_positional_learning_rate_and_n_steps(cartpole_demos):
    """``RIRL("MlpLstmPolicy", env, 1e-3, 16)``: RecurrentPPO's positional (learning_rate, n_steps)."""
    env = make_vec_env("CartPole-v1", n_envs=1, seed=0)
    model = RIRL("MlpLstmPolicy", env, 1e-3, 16, demonstrations=cartpole_demos, mu=1.0)
    stock = RecurrentPPO("MlpLstmPolicy", make_vec_env("CartPole-v1", n_envs=1, seed=0), 1e-3, 16)
    assert (model.learning_rate, model.n_steps) == (stock.learning_rate, stock.n_steps) == (1e-3, 16)
    assert model.batch_size == stock.batch_size and model.n_epochs == stock.n_epochs
    model.learn(32)
    assert model.num_timesteps == 32
    assert model.rollout_buffer.buffer_size == 16


# ---------------------------------------------------------------------------------------- mu=1 == RecurrentPPO
# The CartPoleNoVel / VecNormalize equalities are in tests/test_rirl.py (see the module docstring); these are
# the configurations of test_lstm.py that no other test trains side by side. Both models get sb3_rirl's policy
# classes, so the comparison is exact (the fast class against the stock one: tests/test_recurrent.py).
def _cartpole_vec(n_envs: int = 2) -> Any:
    return make_vec_env("CartPole-v1", n_envs=n_envs, seed=0)


def _dict_vec() -> Any:
    return make_vec_env("CartPole-v1", n_envs=1, wrapper_class=ToDictWrapper, seed=0)


def _pendulum_vec() -> Any:
    return make_vec_env("Pendulum-v1", n_envs=2, seed=0)


SDE = dict(use_sde=True, sde_sample_freq=4, clip_range_vf=0.1)
CNN_FEATURES = dict(features_extractor_kwargs=dict(features_dim=16))
#: case -> (env factory, demonstrations fixture, policy class, policy_kwargs, other keyword arguments)
EQUIVALENCE_CASES: dict[str, tuple[Callable[[], Any], str, type, dict[str, Any], dict[str, Any]]] = {
    "cnn": (seeded_image_env, "image_demos", CnnLstmPolicy, dict(**CNN_FEATURES, lstm_hidden_size=8), {}),
    "cnn_no_critic_lstm_2_layers": (
        seeded_image_env,
        "image_demos",
        CnnLstmPolicy,
        dict(
            **CNN_FEATURES,
            enable_critic_lstm=False,
            lstm_hidden_size=4,
            lstm_kwargs=dict(dropout=0.5),
            n_lstm_layers=2,
        ),
        {},
    ),
    "dict_obs": (_dict_vec, "dict_demos", MultiInputLstmPolicy, dict(lstm_hidden_size=8, net_arch=[8]), {}),
    "shared_lstm": (
        _cartpole_vec,
        "cartpole_demos",
        MlpLstmPolicy,
        dict(shared_lstm=True, enable_critic_lstm=False, lstm_hidden_size=8, net_arch=[8]),
        {},
    ),
    "critic_lstm_dropout_2_layers": (
        _cartpole_vec,
        "cartpole_demos",
        MlpLstmPolicy,
        dict(enable_critic_lstm=True, lstm_hidden_size=4, lstm_kwargs=dict(dropout=0.5), n_lstm_layers=2),
        {},
    ),
    "sde": (_pendulum_vec, "pendulum_demos", MlpLstmPolicy, dict(lstm_hidden_size=8, net_arch=[8]), SDE),
}


@pytest.mark.parametrize("case", list(EQUIVALENCE_CASES))
def test_mu_one_matches_recurrent_ppo(case, request):
    make_env, demos_fixture, policy, policy_kwargs, extra = EQUIVALENCE_CASES[case]
    demos = request.getfixturevalue(demos_fixture)
    kwargs: dict[str, Any] = dict(
        n_steps=16, batch_size=16, n_epochs=2, seed=0, policy_kwargs=policy_kwargs, **extra
    )
    rirl = RIRL(policy, make_env(), demonstrations=demos, mu=1.0, discriminator_kwargs=SMALL_D, **kwargs)
    d_init = [p.detach().clone() for p in rirl.discriminator.parameters()]
    rirl.learn(48)
    stock = RecurrentPPO(policy, make_env(), **kwargs)
    untrained = {k: v.clone() for k, v in stock.policy.state_dict().items()}
    stock.learn(48)
    assert params_equal(rirl.policy, stock.policy)
    assert any(not th.equal(untrained[k], v) for k, v in stock.policy.state_dict().items()), "nothing trained"
    assert any(not th.equal(a, b) for a, b in zip(d_init, rirl.discriminator.parameters(), strict=True)), (
        "D must still train"
    )

"""RacetrackNoVel-v0 (highway-env racetrack, velocity-free observation) and its scripted expert."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_rirl.envs.racetrack import (
    EGO_FEATURES,
    ENV_ID,
    HORIZON,
    RACETRACK_CONFIG,
    TrackFrame,
    racetrack_config,
    register,
)
from sb3_rirl.experts import get_expert

register()


def make(horizon: int = HORIZON) -> gym.Env:
    return gym.make(ENV_ID, horizon=horizon)


def rollout(env: gym.Env, expert: Any, steps: int, seed: int) -> tuple[list, list, list, dict]:
    """Run ``expert`` from ``reset(seed)`` for up to ``steps`` steps: observations, actions, rewards, last info."""
    obs, info = env.reset(seed=seed)
    observations, actions, rewards = [obs], [], []
    for _ in range(steps):
        action, _ = expert.predict(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs)
        actions.append(action)
        rewards.append(reward)
        if terminated or truncated:
            break
    return observations, actions, rewards, info


def test_register_is_idempotent_and_registers_the_expert() -> None:
    register()
    register()
    assert gym.spec(ENV_ID).kwargs["horizon"] == HORIZON >= 1500
    factory = get_expert(ENV_ID)
    assert factory is not None and factory.__name__ == "make_racetrack_expert"


@pytest.mark.filterwarnings("ignore:.*is different from the unwrapped version")
def test_passes_gymnasium_and_sb3_check_env() -> None:
    env = make(horizon=50)
    gym_check_env(env, skip_render_check=True)
    sb3_check_env(env, warn=True)


def test_config_is_highway_env_racetrack_with_continuous_two_axis_control() -> None:
    env = make()
    base = env.unwrapped
    assert type(base).__name__ == "ConnectedLaneRacetrackEnv"
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    assert base.action_type.longitudinal and base.action_type.lateral
    assert base.config["duration"] * base.config["policy_frequency"] > HORIZON  # the TimeLimit truncates
    env.reset(seed=0)
    assert len(base.road.vehicles) >= 2  # ego + at least one other car
    space = env.observation_space
    cells = RACETRACK_CONFIG["observation"]["cells"]
    assert space.shape == (cells + len(EGO_FEATURES),) and space.dtype == np.float32
    assert not any("speed" in name or "vel" in name for name in EGO_FEATURES)


def _set_speeds(base, ego_speed: float, other_speed: float) -> None:
    for vehicle in base.road.vehicles:
        vehicle.speed = ego_speed if vehicle is base.vehicle else other_speed


def test_observation_does_not_depend_on_any_speed() -> None:
    env = make()
    env.reset(seed=3)
    base = env.unwrapped
    wrapper = env.get_wrapper_attr("observation")  # VelocityFreeObservation.observation
    _set_speeds(base, 8.0, 6.0)
    raw_a = base.observation_type.observe()
    obs_a = wrapper(raw_a)
    _set_speeds(base, 14.0, 2.0)  # same positions and headings, other speeds
    raw_b = base.observation_type.observe()
    obs_b = wrapper(raw_b)
    # The underlying lidar does see the change (its radial-speed channel), so the test can fail ...
    assert not np.allclose(raw_a[:, 1], raw_b[:, 1])
    # ... but the observation is identical, and its first cells are the lidar distances.
    np.testing.assert_array_equal(obs_a, obs_b)
    np.testing.assert_array_equal(obs_a[: raw_a.shape[0]], raw_a[:, 0])


def test_expert_survives_and_drives_on_a_few_seeds() -> None:
    env = make()
    expert = get_expert(ENV_ID)(env, seed=0)
    for seed in (0, 1, 2):
        _, actions, _, info = rollout(env, expert, steps=300, seed=seed)
        assert len(actions) == 300, f"seed {seed}: episode ended after {len(actions)} steps ({info})"
        assert not info["crashed"] and info["on_road"]
        assert info["distance"] > 400.0  # 60 s at >= 5 m/s is >= 300 m; the expert cruises at ~10 m/s
        assert np.all(np.abs(np.asarray(actions)) <= 1.0)


def test_expert_does_not_flip_lanes_in_traffic() -> None:
    # Regression: with several cars, a stateless lane choice used to flip between two lanes that both had a
    # slower car ahead, steering +-1 at the lane boundary until it left the road (this seed, step 712).
    env = gym.make(ENV_ID, config={"other_vehicles": 4})
    expert = get_expert(ENV_ID)(env)
    obs, _ = env.reset(seed=4)
    lanes = []
    for _ in range(750):
        obs, _, terminated, truncated, info = env.step(expert.predict(obs)[0])
        lanes.append(env.unwrapped.vehicle.lane_index[2])
        assert not (terminated or truncated), info
    assert np.count_nonzero(np.diff(lanes)) <= 10


def test_expert_and_env_are_deterministic_given_seeds() -> None:
    runs = []
    for expert_seed in (7, 7, 8):
        env = make()
        expert = get_expert(ENV_ID)(env, seed=expert_seed, noise=0.2)
        runs.append(rollout(env, expert, steps=60, seed=11))
    (obs_a, act_a, rew_a, _), (obs_b, act_b, rew_b, _), (_, act_c, _, _) = runs
    np.testing.assert_array_equal(np.asarray(obs_a), np.asarray(obs_b))
    np.testing.assert_array_equal(np.asarray(act_a), np.asarray(act_b))
    assert rew_a == rew_b
    assert not np.allclose(np.asarray(act_a[:10]), np.asarray(act_c[:10]))  # another noise seed


def test_expert_on_dummy_vec_env_matches_single_envs() -> None:
    venv = DummyVecEnv([lambda: make(horizon=40), lambda: make(horizon=40)])
    venv.seed(5)  # sub-env i resets with seed 5 + i
    obs = venv.reset()
    expert = get_expert(ENV_ID)(venv)
    vec_actions = []
    for _ in range(30):
        actions, _ = expert.predict(obs, episode_start=np.zeros(2, dtype=bool))
        assert actions.shape == (2, 2) and actions.dtype == np.float32
        vec_actions.append(actions)
        obs, _, dones, _ = venv.step(actions)
        assert not dones.any()
    for i in range(2):
        env = make(horizon=40)
        _, single_actions, _, _ = rollout(env, get_expert(ENV_ID)(env), steps=30, seed=5 + i)
        np.testing.assert_allclose(np.asarray(vec_actions)[:, i], np.asarray(single_actions), atol=1e-6)


def test_episode_truncates_exactly_at_the_horizon_with_success() -> None:
    env = make(horizon=40)
    expert = get_expert(ENV_ID)(env)
    obs, info = env.reset(seed=1)
    assert info["is_success"] is False and info["distance"] == 0.0
    for step in range(1, 41):
        obs, _, terminated, truncated, info = env.step(expert.predict(obs)[0])
        assert not terminated
        assert truncated == (step == 40) == info["is_success"]
    assert not info["crashed"] and info["distance"] > 0


def test_leaving_the_road_terminates_without_success() -> None:
    env = make()
    env.reset(seed=0)
    for _ in range(200):
        _, reward, terminated, truncated, info = env.step(np.array([0.0, 1.0], dtype=np.float32))
        if terminated or truncated:
            break
    assert terminated and not truncated
    assert not info["on_road"] and not info["is_success"]
    assert reward == 0.0  # highway-env's racetrack reward is multiplied by on_road


def test_track_frame_follows_the_lanes() -> None:
    env = make()
    env.reset(seed=0)
    frame = TrackFrame(env.unwrapped.road.network)
    assert [a for a, _ in frame.edges] == list("abcdefghi")
    s_values = []
    for a, b in frame.edges:
        for k, lane in enumerate(frame.network.graph[a][b]):
            for longitudinal in np.linspace(0.5, lane.length - 0.5, 5):
                s, y = frame.project((a, b, k), lane.position(longitudinal, 0.0))
                assert y == pytest.approx(frame.lane_centres[k], abs=0.2)
                if k == 0:
                    s_values.append(s)
    steps = np.diff(s_values)
    assert np.all(steps > 0)  # s increases monotonically around one lap ...
    assert s_values[-1] < frame.length and frame.length == pytest.approx(sum(frame.ref_lengths))
    assert frame.signed_gap(frame.length - 1.0, 1.0) == pytest.approx(2.0)  # ... and wraps


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"config": {"duration": 10}}, "duration"),
        ({"config": {"observation": {"type": "Kinematics"}}}, "LidarObservation"),
        ({"config": {"action": {"longitudinal": False}}}, "longitudinal and lateral"),
        ({"horizon": 0}, "horizon"),
    ],
)
def test_bad_config_is_rejected_with_a_clear_error(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        racetrack_config(**kwargs)


def test_expert_rejects_bad_arguments() -> None:
    factory = get_expert(ENV_ID)
    with pytest.raises(ValueError, match="noise"):
        factory(make(), noise=-1.0)
    with pytest.raises(TypeError, match="highway-env"):
        factory(gym.make("CartPole-v1"))
    with pytest.raises(ValueError, match="does not match"):
        factory(make()).predict(np.zeros((3, 5), dtype=np.float32))


def test_rirl_smoke_records_expert_demonstrations_and_relabels() -> None:
    """A few-thousand-step RIRL run: demonstrations come from the registered expert, D trains, rewards mix."""
    from stable_baselines3.common.env_util import make_vec_env

    from sb3_rirl import RIRL

    env = make_vec_env(ENV_ID, n_envs=2, seed=0, env_kwargs={"horizon": 150})
    model = RIRL(
        "MlpLstmPolicy",
        env,
        n_steps=128,
        batch_size=128,
        n_epochs=2,
        n_demo_episodes=2,
        policy_kwargs=dict(net_arch=[32], lstm_hidden_size=16),
        discriminator_kwargs=dict(net_arch=[16], lstm_hidden_size=16, window_length=16, n_updates=2),
        seed=0,
    )
    d_before = [p.detach().clone() for p in model.discriminator.parameters()]
    env_returns = []

    def keep_env_reward(locals_: dict, _globals: dict) -> bool:
        env_returns.append(np.array(locals_["rewards"], copy=True))
        return True

    model.learn(2 * 128 * 2, callback=keep_env_reward)
    demos = model.expert_demonstrations
    assert demos is not None and demos.n_episodes == 2
    assert demos.metadata["env_id"] == ENV_ID
    # the expert drives well: both 150-step demonstrations survive to the horizon
    assert list(demos.episode_lengths) == [150, 150]
    # D trained, and the buffer now holds the compound reward, not the env reward
    assert any(not (a == b).all() for a, b in zip(d_before, model.discriminator.parameters(), strict=True))
    last_env = np.stack(env_returns[-128:])
    assert not np.allclose(model.rollout_buffer.rewards, last_env)

"""StoreVecEnv: identical to a DummyVecEnv of single stores, SB3 VecEnv API, SB3/VecMonitor compatibility."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import PPO
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

import sb3_rirl  # noqa: F401  (registers the ids)
from sb3_rirl.envs import StoreVecEnv, make_layout, make_store_vec_env

SMALL = "RFIDStoreSmall-v0"


def _dummy(env_id: str, n: int, seed: int, **overrides) -> DummyVecEnv:
    venv = DummyVecEnv([lambda: Monitor(gym.make(env_id, **overrides)) for _ in range(n)])
    venv.seed(seed)
    return venv


def _strip(info: dict) -> dict:
    info = dict(info)
    info.pop("terminal_observation", None)
    if "episode" in info:
        info["episode"] = {k: v for k, v in info["episode"].items() if k != "t"}  # wall-clock time
    return info


@pytest.mark.parametrize(
    ("env_id", "overrides"),
    [
        # short episodes and one tiny rack: both terminations and truncations happen within the run
        (SMALL, {"max_steps": 40, "n_racks": 1, "tags_per_rack": 1, "room_size": 6.0, "n_obstacles": 0}),
        ("RFIDStoreDynamic-v0", {"max_steps": 25}),
        # the coverage sensor, reset mid-run by the short episodes
        (
            SMALL,
            {"max_steps": 40, "n_racks": 1, "tags_per_rack": 1, "room_size": 6.0, "n_obstacles": 0}
            | {"coverage_sectors": 6},
        ),
        (
            SMALL,
            {"max_steps": 40, "n_racks": 1, "tags_per_rack": 1, "room_size": 6.0, "n_obstacles": 0}
            | {"coverage_sectors": 5, "coverage_far": True, "lidar_range": 3.0},
        ),
        # the blocked-run counter behind the escalating collision cost, reset with each episode
        (
            SMALL,
            {
                "max_steps": 40,
                "n_racks": 1,
                "tags_per_rack": 1,
                "room_size": 8.0,
                "obstacle_max_side": 2.0,
                "collision_escalation": 1.0,
            },
        ),
    ],
)
def test_batched_equals_dummy_vec_env_of_single_envs(env_id: str, overrides: dict) -> None:
    n, seed, steps = 5, 11, 120
    batched = make_store_vec_env(env_id, n_envs=n, seed=seed, **overrides)
    single = _dummy(env_id, n, seed, **overrides)
    assert np.array_equal(batched.reset(), single.reset())
    assert [_strip(i) for i in batched.reset_infos] == [_strip(i) for i in single.reset_infos]
    actions = np.random.default_rng(0).uniform(-1, 1, size=(steps, n, 2)).astype(np.float32)
    actions[:, :, 0] = np.abs(actions[:, :, 0])  # mostly forward: more reads and collisions
    n_term = n_trunc = 0
    for a in actions:
        ob, rb, db, ib = batched.step(a)
        os_, rs, ds, is_ = single.step(a)
        assert np.array_equal(ob, os_) and np.array_equal(rb, rs) and np.array_equal(db, ds)
        assert rb.dtype == rs.dtype and ob.dtype == os_.dtype
        for x, y in zip(ib, is_, strict=True):
            assert _strip(x) == _strip(y)
            assert ("terminal_observation" in x) == ("terminal_observation" in y)
            if "terminal_observation" in x:
                assert np.array_equal(x["terminal_observation"], y["terminal_observation"])
                n_trunc += x["TimeLimit.truncated"]
                n_term += not x["TimeLimit.truncated"]
        assert [s.step for s in batched.env_method("snapshot")] == [
            e.unwrapped.snapshot().step for e in single.envs
        ]
    assert n_trunc > 0 and (n_term > 0 or env_id != SMALL)


def test_seed_streams_are_per_env() -> None:
    a = make_store_vec_env(SMALL, n_envs=3, seed=5)
    b = make_store_vec_env(SMALL, n_envs=1, seed=7)
    a.reset()
    b.reset()
    np.testing.assert_array_equal(a.snapshot(2).rack_xy, b.snapshot(0).rack_xy)  # env 2 of seed 5 = seed 7
    assert not np.array_equal(a.snapshot(0).rack_xy, a.snapshot(1).rack_xy)
    assert a.seed(100) == [100, 101, 102]


def test_spec_config_and_attributes() -> None:
    venv = make_store_vec_env(SMALL, n_envs=2, seed=0, n_racks=3, max_steps=77)
    spec = venv.get_attr("spec")[1]
    assert spec.id == SMALL and spec.kwargs == {"preset": "small", "n_racks": 3, "max_steps": 77}
    rebuilt = gym.make(spec)
    assert rebuilt.unwrapped.config == venv.get_attr("config")[0] and rebuilt.spec.max_episode_steps == 77
    assert venv.get_attr("render_mode") == [None, None]
    assert venv.env_is_wrapped(Monitor) == [False, False]
    with pytest.raises(AttributeError, match="no attribute 'bogus'"):
        venv.get_attr("bogus")
    with pytest.raises(RuntimeError, match="before reset"):
        venv.snapshot(0)
    venv.reset()
    assert venv.env_method("snapshot", indices=[1])[0].config.n_racks == 3


def test_explicit_layout_through_set_options() -> None:
    venv = make_store_vec_env(SMALL, n_envs=2, seed=0, room_size=10.0, n_racks=1, n_obstacles=0)
    layout = make_layout(venv.config, rack_xy=[[5.0, 5.0]], robot_xy=[2.0, 2.0])
    venv.set_options([{"layout": layout}, {}])
    venv.reset()
    np.testing.assert_array_equal(venv.snapshot(0).rack_xy, [[5.0, 5.0]])
    assert not np.array_equal(venv.snapshot(1).rack_xy, [[5.0, 5.0]])


def test_vec_monitor_and_sb3_training_work() -> None:
    venv = VecMonitor(make_store_vec_env(SMALL, n_envs=2, seed=0, max_steps=20))
    venv.reset()
    infos = []
    for _ in range(20):
        *_, info = venv.step(np.zeros((2, 2), dtype=np.float32))
        infos += info
    episodes = [i["episode"] for i in infos if "episode" in i]
    assert len(episodes) == 2 and all(e["l"] == 20 for e in episodes)
    # without VecMonitor, SB3 still gets Monitor-style episode stats from the infos
    venv2 = make_store_vec_env(SMALL, n_envs=2, seed=0, max_steps=10)
    model = PPO("MlpPolicy", venv2, n_steps=16, batch_size=32, n_epochs=1)
    model.learn(32)
    assert len(model.ep_info_buffer) == 2 and all(e["l"] == 10 for e in model.ep_info_buffer)


def test_rendering_frames_per_env() -> None:
    venv = make_store_vec_env(SMALL, n_envs=2, seed=0, render_mode="rgb_array", render_size=120)
    venv.reset()
    venv.step(np.ones((2, 2), dtype=np.float32))
    frames = venv.get_images()
    assert len(frames) == 2 and frames[0].shape[1] == 120 and frames[0].dtype == np.uint8
    assert not np.array_equal(frames[0], frames[1])
    tiled = venv.render()
    assert tiled.shape == (2 * frames[0].shape[0], 120, 3)  # SB3 tiles 2 frames as 2 rows


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="render_mode"):
        StoreVecEnv(SMALL, 1, render_mode="video")
    with pytest.raises(ValueError, match="n_envs"):
        StoreVecEnv(SMALL, 0)
    with pytest.raises(ValueError, match="n_racks"):
        make_store_vec_env(SMALL, n_racks=0)

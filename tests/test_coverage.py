"""The coverage sensor (``coverage_sectors``): the robot's own trail as egocentric shares of unscanned floor."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from sb3_rirl.envs import StoreEnv
from sb3_rirl.envs.world import OBS_SIZE


def _reference(cfg, trail: list[tuple[float, float]], theta: float) -> np.ndarray:
    """The coverage block from first principles: every cell's centre against the whole trail."""
    S, h, n = cfg.coverage_sectors, cfg.coverage_cell, math.ceil(cfg.room_size / cfg.coverage_cell)
    pts = np.array(trail)
    x, y = trail[-1]
    rings = 3 if cfg.coverage_far else 2
    total, left = np.zeros((rings, S)), np.zeros((rings, S))
    pad = math.ceil(cfg.lidar_range / h) + 2
    for i in range(-pad, n + pad):
        for j in range(-pad, n + pad):
            cx, cy = (i + 0.5) * h, (j + 0.5) * h
            d = math.hypot(cx - x, cy - y)
            in_room = 0 <= i < n and 0 <= j < n
            if d < cfg.lidar_range:
                ring = int(d >= cfg.lidar_range / 2)
            elif cfg.coverage_far and in_room:  # beyond lidar range: room cells only
                ring = 2
            else:
                continue
            rel = (math.atan2(cy - y, cx - x) - theta + math.pi / S) % (2 * math.pi)
            sector = int(rel // (2 * math.pi / S)) % S
            total[ring, sector] += 1
            scanned = bool((np.hypot(pts[:, 0] - cx, pts[:, 1] - cy) < cfg.read_range).any())
            left[ring, sector] += in_room and not scanned
    return (left / np.maximum(total, 1)).reshape(-1)


@pytest.mark.parametrize(("sectors", "cell", "far"), [(8, 1.0, False), (5, 0.7, False), (6, 1.0, True)])
def test_coverage_matches_a_brute_force_trail(sectors: int, cell: float, far: bool) -> None:
    env = StoreEnv("small", coverage_sectors=sectors, coverage_cell=cell, coverage_far=far)
    obs, _ = env.reset(seed=3)
    block, size = env.obs_layout.coverage, (3 if far else 2) * sectors
    assert obs.shape == (OBS_SIZE + size,) and block == slice(OBS_SIZE, OBS_SIZE + size)
    rng = np.random.default_rng(0)
    trail = [tuple(env.snapshot().robot_xy)]
    for t in range(60):
        obs, *_ = env.step(rng.uniform([0.3, -1.0], [1.0, 1.0]).astype(np.float32))
        snap = env.snapshot()
        trail.append(tuple(snap.robot_xy))
        if t % 15 == 14:
            np.testing.assert_allclose(obs[block], _reference(env.config, trail, snap.robot_theta), atol=1e-6)


def test_driving_scans_the_floor_behind_the_robot() -> None:
    env = StoreEnv("small", coverage_sectors=8, n_racks=1, n_obstacles=0)
    env.reset(seed=0)
    lay = env.obs_layout
    first = env.world.observe()[0][lay.coverage]
    moved = 0
    for _ in range(12):  # 3 m straight ahead, unless a wall or the rack stops it
        obs, *_ = env.step(np.array([1.0, 0.0], dtype=np.float32))
        moved += obs[lay.bump] == 0
    near = obs[lay.coverage][:8]
    assert moved >= 8
    # the near ring behind (sector 4) has been driven through; ahead (sector 0) has not been reached yet
    assert near[4] < near[0] or near[0] == 0.0
    assert obs[lay.coverage].sum() <= first.sum() + 1e-9  # shares never grow by scanning more
    assert np.all((obs[lay.coverage] >= 0) & (obs[lay.coverage] <= 1))


def test_far_ring_shares_the_room_beyond_lidar_range() -> None:
    env = StoreEnv("small", coverage_sectors=4, coverage_far=True)
    obs, _ = env.reset(seed=5)
    far = obs[env.obs_layout.coverage][8:]
    # nothing beyond lidar range is scanned at the start; the 15 m room reaches beyond 8 m in some sector
    assert set(np.unique(far)) <= {0.0, 1.0} and far.max() == 1.0
    assert env.observation_space.contains(obs)


def test_default_observation_is_unchanged_and_reset_clears_the_trail() -> None:
    assert gym.make("RFIDStoreSmall-v0").observation_space.shape == (OBS_SIZE,)
    env = StoreEnv("small", coverage_sectors=4)
    a, _ = env.reset(seed=1)
    for _ in range(30):
        env.step(np.array([1.0, 0.3], dtype=np.float32))
    b, _ = env.reset(seed=1)
    np.testing.assert_array_equal(a, b)


def test_demonstrations_are_recorded_with_the_sensor() -> None:
    from sb3_rirl.envs import make_store_vec_env
    from sb3_rirl.iadrl import IADRL

    env = make_store_vec_env("RFIDStoreSmall-v0", n_envs=2, seed=0, coverage_sectors=4)
    model = IADRL("MlpPolicy", env, n_demo_episodes=1, n_steps=32, batch_size=32, n_epochs=1, seed=0)
    model.learn(64)
    demos = model.expert_demonstrations
    assert demos is not None and demos.observations.shape[1:] == (OBS_SIZE + 8,)
    assert demos.metadata["env_kwargs"]["coverage_sectors"] == 4

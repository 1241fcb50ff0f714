"""The single RFID store env: checkers, determinism, rewards, sensors, episode flags, config, layouts."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import sb3_rirl  # noqa: F401  (registers the ids)
from sb3_rirl.envs import (
    ENV_IDS,
    LIDAR_CLASSES,
    MAX_STEPS,
    PRESETS,
    StoreConfig,
    StoreEnv,
    generate_layout,
    get_config,
    make_layout,
    make_store_env,
)
from sb3_rirl.envs import world as W
from sb3_rirl.envs.layout import racks_readable, reachable_cells, validate_layout

SMALL = "RFIDStoreSmall-v0"


def _empty_room(**overrides) -> StoreEnv:
    """A 10 m room with one rack and no obstacles (for hand-built layouts)."""
    kw = {"room_size": 10.0, "n_racks": 1, "n_obstacles": 0, "tags_per_rack": 4} | overrides
    return StoreEnv("small", **kw)


def _steps(env: gym.Env, actions: np.ndarray) -> list[tuple]:
    return [env.step(a) for a in actions]


# -- checkers and registration -----------------------------------------------------------------------
@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_checkers_pass_for_every_id(env_id: str) -> None:
    gym_check_env(gym.make(env_id).unwrapped)
    sb3_check_env(gym.make(env_id), warn=True)


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_registration_matches_preset(env_id: str) -> None:
    env = gym.make(env_id)
    preset = ENV_IDS[env_id]
    assert env.spec.max_episode_steps == MAX_STEPS[preset] == PRESETS[preset].max_steps
    assert env.unwrapped.config == PRESETS[preset]


def test_paper_preset_matches_the_spec() -> None:
    c = PRESETS["paper"]
    assert (c.room_size, c.n_racks, c.n_obstacles, c.tags_per_rack, c.max_steps) == (50.0, 40, 10, 10, 20_000)
    assert (c.read_range, c.read_p_max, c.lidar_range, c.n_rays, c.dt, c.v_max, c.phi_max) == (
        2.0, 0.9, 8.0, 32, 0.25, 1.0, 1.5,
    )  # fmt: skip
    assert (c.reward_new_tag, c.reward_collision, c.reward_step) == (10.0, -1.0, -0.001)
    assert PRESETS["dynamic"].n_shoppers == 10 and PRESETS["paper"].n_shoppers == 0


def test_make_overrides_and_make_store_env_time_limit() -> None:
    env = gym.make(SMALL, n_racks=3, odometry=False)
    assert env.unwrapped.config.n_racks == 3 and env.observation_space.shape == (W.OBS_SIZE - 6,)
    env2 = make_store_env(SMALL, max_steps=900)
    assert env2.spec.max_episode_steps == 900 and env2.unwrapped.config.max_steps == 900


# -- determinism -----------------------------------------------------------------------------------------
def _rollout(env: gym.Env, seed: int, n: int = 150) -> tuple[np.ndarray, np.ndarray]:
    obs = [env.reset(seed=seed)[0]]
    rewards = []
    for a in np.random.default_rng(7).uniform(-1, 1, size=(n, 2)).astype(np.float32):
        o, r, term, trunc, _ = env.step(a)
        obs.append(o)
        rewards.append(r)
        if term or trunc:
            obs.append(env.reset()[0])
    return np.array(obs), np.array(rewards)


@pytest.mark.parametrize("env_id", [SMALL, "RFIDStoreDynamic-v0"])
def test_seeded_determinism(env_id: str) -> None:
    kw = {"max_steps": 60}
    o1, r1 = _rollout(gym.make(env_id, **kw), seed=3)
    o2, r2 = _rollout(gym.make(env_id, **kw), seed=3)
    o3, _ = _rollout(gym.make(env_id, **kw), seed=4)
    assert np.array_equal(o1, o2) and np.array_equal(r1, r2)
    assert not np.array_equal(o1, o3)


def test_layouts_differ_between_episodes_and_follow_np_random() -> None:
    env = StoreEnv("small")
    env.reset(seed=0)
    a = env.snapshot().rack_xy
    env.reset()
    b = env.snapshot().rack_xy
    env.reset(seed=0)
    assert not np.array_equal(a, b) and np.array_equal(env.snapshot().rack_xy, a)


# -- reward accounting on hand-built layouts ----------------------------------------------------------------
def test_step_cost_only_when_nothing_happens() -> None:
    env = _empty_room()
    layout = make_layout(env.config, rack_xy=[[8.0, 8.0]], robot_xy=[2.0, 2.0], robot_theta=0.0)
    env.reset(seed=0, options={"layout": layout})
    _, r, term, trunc, info = env.step(np.array([0.5, 0.2], dtype=np.float32))
    assert r == pytest.approx(-0.001, abs=1e-12) and not term and not trunc and info["collisions"] == 0


def test_blocked_move_costs_collision_and_keeps_position_but_rotates() -> None:
    env = _empty_room()
    # robot touching nothing yet, 0.1 m from the wall at x = 10, facing it
    layout = make_layout(env.config, rack_xy=[[2.0, 8.0]], robot_xy=[10.0 - 0.3 - 0.1, 5.0], robot_theta=0.0)
    env.reset(seed=0, options={"layout": layout})
    obs, r, *_, info = env.step(np.array([1.0, 1.0], dtype=np.float32))  # 0.25 m forward would hit the wall
    snap = env.snapshot()
    assert r == pytest.approx(-1.001, abs=1e-12) and info["collisions"] == 1
    np.testing.assert_array_equal(snap.robot_xy, layout.robot_xy)
    assert snap.robot_theta == pytest.approx(1.5 * 0.25)
    assert obs[W.OBS_BUMP] == 1.0 and obs[W.OBS_ODOMETRY][4] == 0.0  # executed v is 0
    assert obs[W.OBS_ODOMETRY][5] == pytest.approx(1.0)  # commanded rotation
    obs, r, *_ = env.step(np.array([0.0, 0.0], dtype=np.float32))  # standing still is not a collision
    assert r == pytest.approx(-0.001, abs=1e-12) and obs[W.OBS_BUMP] == 0.0


@pytest.mark.parametrize("escalation", [0.0, 0.5])
def test_collision_cost_grows_with_the_blocked_run_and_resets(escalation: float) -> None:
    env = _empty_room(collision_escalation=escalation, reward_collision=-2.0)
    layout = make_layout(env.config, rack_xy=[[2.0, 8.0]], robot_xy=[10.0 - 0.3 - 0.1, 5.0], robot_theta=0.0)
    env.reset(seed=0, options={"layout": layout})
    push, stop = np.array([1.0, 0.0], dtype=np.float32), np.zeros(2, dtype=np.float32)
    rewards = [env.step(a)[1] for a in [push] * 4 + [stop] + [push] * 2]
    cost = [-2.0 * (1 + escalation * k) - 0.001 for k in (0, 1, 2, 3)]
    expected = [*cost, -0.001, *cost[:2]]  # a standing-still step ends the run: it starts over
    np.testing.assert_allclose(rewards, expected, rtol=0, atol=1e-12)
    env.reset(seed=0, options={"layout": layout})  # a new episode starts with no run
    assert env.step(push)[1] == pytest.approx(cost[0], abs=1e-12)


def test_collision_escalation_must_be_non_negative() -> None:
    with pytest.raises(ValueError, match="collision_escalation must be >= 0"):
        StoreConfig(collision_escalation=-0.1)


def test_rewards_add_up_while_scanning_a_rack_to_termination() -> None:
    env = _empty_room(reward_new_tag=3.0, reward_step=-0.01)
    layout = make_layout(env.config, rack_xy=[[5.0, 5.0]], robot_xy=[5.0, 5.9], robot_theta=0.0)
    env.reset(seed=1, options={"layout": layout})
    total, steps, reads = 0.0, 0, 0
    term = trunc = False
    while not (term or trunc):
        obs, r, term, trunc, info = env.step(np.zeros(2, dtype=np.float32))
        new = info["tags_read"] - reads
        reads = info["tags_read"]
        assert r == pytest.approx(3.0 * new - 0.01, abs=1e-12)
        assert obs[W.OBS_RFID_NEW] == pytest.approx(min(new / 4, 1.0))
        total += r
        steps += 1
    assert term and not trunc and info["is_success"] and info["unscanned_fraction"] == 0.0
    assert total == pytest.approx(3.0 * 4 - 0.01 * steps)
    assert env.snapshot().tags_read.all()


def test_repeat_reads_count_already_read_tags_only() -> None:
    env = _empty_room(tags_per_rack=2)
    # tag A at (5, 5.5) is 1.1 m from the robot, tag B at (5, 4.5) 2.1 m: out of range, never read
    layout = make_layout(env.config, rack_xy=[[5.0, 5.0]], robot_xy=[5.0, 6.6], tag_phase=[math.pi / 2])
    env.reset(seed=2, options={"layout": layout})
    repeats, reads = [], []
    for _ in range(40):
        obs, _, term, _, info = env.step(np.zeros(2, dtype=np.float32))
        repeats.append(obs[W.OBS_RFID_REPEAT])
        reads.append(info["tags_read"])
    first = reads.index(1)
    assert not term and max(reads) == 1 and env.snapshot().tags_read[0].tolist() == [True, False]
    assert all(r == 0.0 for r in repeats[: first + 1])  # the first read is new, not a repeat
    assert set(repeats[first + 1 :]) == {0.0, 0.5}  # then tag A is re-read now and then: 1 of 2 tags


def test_reading_probability_follows_the_range_law() -> None:
    """Per-step read frequency of a tag at distance d matches p_max * (1 - (d / range)^2)."""
    cfg = get_config("small", room_size=10.0, n_racks=1, n_obstacles=0, tags_per_rack=1)
    w = W.StoreWorld(cfg, 400)
    rng = np.random.default_rng(0)
    d = 1.2  # robot centre to tag (the tag sits on the rack's circumference, at phase 0)
    layout = make_layout(cfg, rack_xy=[[5.0, 5.0]], robot_xy=[5.5 + d, 5.0])
    for i in range(400):
        w.reset_env(i, rng, layout)
    w.step(np.zeros((400, 2)))
    p = 0.9 * (1 - (d / 2.0) ** 2)
    assert abs(w.new_reads.mean() - p) < 4 * math.sqrt(p * (1 - p) / 400)


# -- sensors ----------------------------------------------------------------------------------------------
def test_lidar_distances_and_classes_match_the_geometry() -> None:
    cfg = get_config("small", room_size=20.0, n_racks=1, n_obstacles=1, n_shoppers=1)
    env = StoreEnv(config=cfg)
    layout = make_layout(
        cfg,
        rack_xy=[[10.0, 14.0]],  # straight ahead (heading +y): centre 4 m away
        robot_xy=[10.0, 10.0],
        robot_theta=math.pi / 2,
        obstacle_lo=[[4.0, 8.0]],  # to the left (-x): face at x = 7, 3 m away
        obstacle_hi=[[7.0, 12.0]],
        shopper_xy=[[10.0, 7.0]],  # behind: centre 3 m away
    )
    obs, _ = env.reset(seed=0, options={"layout": layout})
    dist = obs[W.OBS_LIDAR_DISTANCE] * cfg.lidar_range
    cls = obs[W.OBS_LIDAR_CLASS].reshape(32, len(LIDAR_CLASSES))
    ray_left, ray_back, ray_right = 8, 16, 24  # ray k points at heading + 2*pi*k/32
    assert dist[0] == pytest.approx(4.0 - 0.5) and cls[0].tolist() == [0, 1, 0, 0]
    assert dist[ray_left] == pytest.approx(3.0) and cls[ray_left].tolist() == [0, 0, 1, 0]
    assert dist[ray_back] == pytest.approx(3.0 - 0.3) and cls[ray_back].tolist() == [0, 0, 0, 1]
    assert dist[ray_right] == pytest.approx(8.0) and cls[ray_right].tolist() == [0, 0, 0, 0]  # 10 m: no hit
    # with a 20 m lidar the same ray reaches the wall 10 m away
    env2 = StoreEnv(config=cfg.with_overrides(lidar_range=20.0))
    obs2, _ = env2.reset(seed=0, options={"layout": layout})
    assert obs2[ray_right] * 20.0 == pytest.approx(10.0) and obs2[32 + 4 * ray_right] == 1.0  # wall


def _march(px, py, ang, cfg, layout, step=0.002):
    """Brute-force ray march: first distance at which a point is inside any object or outside the room."""
    t = np.arange(0.0, cfg.lidar_range + step, step)
    x = px + t[None, :] * np.cos(ang)[:, None]
    y = py + t[None, :] * np.sin(ang)[:, None]
    inside = (x <= 0) | (x >= cfg.room_size) | (y <= 0) | (y >= cfg.room_size)
    for cx, cy in layout.rack_xy:
        inside |= (x - cx) ** 2 + (y - cy) ** 2 <= cfg.rack_radius**2
    for lo, hi in zip(layout.obstacle_lo, layout.obstacle_hi, strict=True):
        inside |= (x >= lo[0]) & (x <= hi[0]) & (y >= lo[1]) & (y <= hi[1])
    first = np.where(inside.any(axis=1), inside.argmax(axis=1), len(t) - 1)
    return np.minimum(t[first], cfg.lidar_range)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_lidar_matches_a_brute_force_ray_march(seed: int) -> None:
    env = StoreEnv("medium")
    obs, _ = env.reset(seed=seed)
    snap = env.snapshot()
    layout = make_layout(
        env.config, snap.rack_xy, snap.robot_xy, snap.robot_theta, snap.obstacle_lo, snap.obstacle_hi
    )
    ang = snap.robot_theta + 2 * np.pi * np.arange(32) / 32
    expected = _march(*snap.robot_xy, ang, env.config, layout)
    np.testing.assert_allclose(obs[W.OBS_LIDAR_DISTANCE] * 8.0, expected, atol=0.004)


def test_geometry_primitives_against_analytic_values() -> None:
    from sb3_rirl.envs import geometry as g

    ang = np.array([[0.0, np.pi / 2, np.pi, 0.1]])
    dx, dy = np.cos(ang), np.sin(ang)
    px, py = np.array([1.0]), np.array([2.0])
    ix, iy = g.inverse(dx), g.inverse(dy)
    # room of side 10 from (1, 2)
    np.testing.assert_allclose(g.ray_room(px, py, ix, iy, 10.0)[0, :3], [9.0, 8.0, 1.0])
    assert g.ray_room(px, py, ix, iy, 10.0)[0, 3] == pytest.approx(9.0 / math.cos(0.1))
    # circle centred at (6, 2), radius 1, and one off-axis: tangent-free analytic distances
    t = g.ray_circles(px, py, dx, dy, np.array([[6.0, 1.0]]), np.array([[2.0, 7.0]]), 1.0)
    assert t[0, 0] == pytest.approx(4.0) and t[0, 1] == pytest.approx(4.0) and np.isinf(t[0, 2])
    b = 5.0 * math.cos(0.1)
    assert t[0, 3] == pytest.approx(b - math.sqrt(b * b - 24.0))  # |m|^2 - r^2 = 25 - 1
    # box [3, 4] x [1, 3]: hit at x = 3 along +x, missed along +y and -x
    tb = g.ray_boxes(
        px, py, ix, iy, np.array([[3.0]]), np.array([[1.0]]), np.array([[4.0]]), np.array([[3.0]])
    )
    assert tb[0, 0] == pytest.approx(2.0) and np.isinf(tb[0, 1]) and np.isinf(tb[0, 2])
    assert tb[0, 3] == pytest.approx(2.0 / math.cos(0.1))


def test_odometry_is_in_the_start_frame() -> None:
    env = _empty_room()
    theta0 = 0.7
    layout = make_layout(env.config, rack_xy=[[9.0, 1.0]], robot_xy=[3.0, 3.0], robot_theta=theta0)
    obs, _ = env.reset(seed=0, options={"layout": layout})
    np.testing.assert_allclose(obs[W.OBS_ODOMETRY], [0, 0, 0, 1, 0, 0], atol=1e-7)
    for _ in range(4):
        obs, *_ = env.step(np.array([1.0, 0.0], dtype=np.float32))
    odo = obs[W.OBS_ODOMETRY]
    np.testing.assert_allclose(odo[:2], [4 * 0.25 / 10.0, 0.0], atol=1e-6)  # 1 m straight ahead of the start
    np.testing.assert_allclose(odo[2:], [0.0, 1.0, 1.0, 0.0], atol=1e-6)
    obs, *_ = env.step(np.array([0.0, -1.0], dtype=np.float32))
    assert obs[W.OBS_ODOMETRY][2] == pytest.approx(math.sin(-0.375), abs=1e-6)


# -- reads, episode flags --------------------------------------------------------------------------------
def test_reads_never_exceed_tags_and_match_the_snapshot() -> None:
    env = gym.make(SMALL, read_range=4.0, read_p_max=1.0)
    env.reset(seed=5)
    prev = 0
    for a in np.random.default_rng(1).uniform(-1, 1, size=(400, 2)).astype(np.float32):
        obs, _, term, trunc, info = env.step(a)
        snap = env.unwrapped.snapshot()
        assert prev <= info["tags_read"] == snap.tags_read.sum() <= info["tags_total"] == 30
        assert 0.0 <= obs[W.OBS_RFID_NEW] <= 1.0 and 0.0 <= obs[W.OBS_RFID_REPEAT] <= 1.0
        prev = info["tags_read"]
        if term or trunc:
            break
    assert prev > 0


def test_truncation_without_termination_at_max_steps() -> None:
    env = gym.make(SMALL, max_steps=5)
    env.reset(seed=0)
    flags = [env.step(np.zeros(2, dtype=np.float32))[2:4] for _ in range(5)]
    assert flags[:4] == [(False, False)] * 4 and flags[4] == (False, True)


def test_termination_without_truncation_when_all_tags_are_read() -> None:
    env = _empty_room(tags_per_rack=1, read_p_max=1.0)
    layout = make_layout(env.config, rack_xy=[[5.0, 5.0]], robot_xy=[5.85, 5.0])  # tag at (5.5, 5)
    env.reset(seed=0, options={"layout": layout})
    for _ in range(50):
        *_, term, trunc, info = env.step(np.zeros(2, dtype=np.float32))
        if term:
            break
    assert term and not trunc and info["is_success"]


# -- config and layouts --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"n_racks": -1}, "n_racks"),
        ({"n_racks": 2.5}, "n_racks"),
        ({"room_size": 0.0}, "room_size"),
        ({"read_p_max": 1.5}, "read_p_max"),
        ({"obstacle_max_side": 0.5}, "obstacle_max_side"),
        ({"odometry": "yes"}, "odometry"),
        ({"lidar_range": float("nan")}, "lidar_range"),
        ({"n_rackz": 3}, "n_rackz"),
        ({"coverage_sectors": -1}, "coverage_sectors"),
        ({"coverage_cell": 0.0}, "coverage_cell"),
        ({"coverage_far": True}, "coverage_far needs coverage_sectors"),
    ],
)
def test_config_validation_names_the_field(overrides: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        gym.make(SMALL, **overrides)


def test_impossible_layout_raises_value_error_naming_the_config() -> None:
    env = StoreEnv("small", n_racks=200, layout_attempts=3)
    with pytest.raises(ValueError, match="could not generate a store layout.*n_racks=200"):
        env.reset(seed=0)


def test_explicit_layout_is_validated() -> None:
    cfg = get_config("small", room_size=10.0, n_racks=1, n_obstacles=0)
    with pytest.raises(ValueError, match="robot_xy"):
        make_layout(cfg, rack_xy=[[5.0, 5.0]], robot_xy=[5.5, 5.0])
    with pytest.raises(ValueError, match="rack_xy"):
        make_layout(cfg, rack_xy=[[5.0, 5.0], [2.0, 2.0]], robot_xy=[8.0, 8.0])
    two = cfg.with_overrides(n_racks=2, n_obstacles=1)
    with pytest.raises(ValueError, match="two racks overlap"):
        make_layout(two, [[5.0, 5.0], [5.5, 5.0]], [8.0, 8.0], obstacle_lo=[[1, 1]], obstacle_hi=[[2, 2]])
    with pytest.raises(ValueError, match="overlaps an obstacle"):
        make_layout(two, [[5.0, 5.0], [2.2, 1.5]], [8.0, 8.0], obstacle_lo=[[1, 1]], obstacle_hi=[[2, 2]])


def test_flood_fill_finds_an_enclosed_rack_unreadable() -> None:
    cfg = get_config("small", room_size=10.0, n_racks=2, n_obstacles=2, clearance=0.0)
    # two boxes and the room's corner wall in the rack at (8.5, 8.5); the other rack is in the open
    layout = make_layout(
        cfg,
        rack_xy=[[8.5, 8.5], [3.0, 6.0]],
        robot_xy=[2.0, 2.0],
        obstacle_lo=[[6.0, 6.0], [6.0, 6.0]],
        obstacle_hi=[[10.0, 6.5], [6.5, 10.0]],
    )
    assert racks_readable(cfg, layout).tolist() == [False, True]
    centres, reach = reachable_cells(cfg, layout)
    inside, open_area = centres > 7.0, (centres > 0.5) & (centres < 5.0)
    assert not reach[np.ix_(inside, inside)].any() and reach[np.ix_(open_area, open_area)].all()
    # opening a 1 m gap in one box makes the rack reachable
    opened = make_layout(
        cfg,
        rack_xy=[[8.5, 8.5], [3.0, 6.0]],
        robot_xy=[2.0, 2.0],
        obstacle_lo=[[7.5, 6.0], [6.0, 6.0]],
        obstacle_hi=[[10.0, 6.5], [6.5, 10.0]],
    )
    assert racks_readable(cfg, opened).all()


def _min_gaps(cfg: StoreConfig, layout) -> float:
    gaps = [np.inf]
    r = cfg.rack_radius
    racks = layout.rack_xy
    if len(racks) > 1:
        d = np.sqrt(((racks[:, None] - racks[None]) ** 2).sum(-1)) - 2 * r
        gaps.append(d[~np.eye(len(racks), dtype=bool)].min())
    for lo, hi in zip(layout.obstacle_lo, layout.obstacle_hi, strict=True):
        e = np.maximum(np.maximum(lo - racks, racks - hi), 0.0)
        gaps.append((np.sqrt((e**2).sum(-1)) - r).min())
    return float(min(gaps))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    room=st.floats(8.0, 40.0),
    n_racks=st.integers(1, 60),
    n_obstacles=st.integers(0, 15),
    tags=st.integers(1, 12),
    clearance=st.floats(0.0, 3.0),
    n_shoppers=st.integers(0, 4),
    seed=st.integers(0, 2**16),
)
def test_fuzzed_configs_give_a_valid_layout_or_a_clear_error(
    room: float, n_racks: int, n_obstacles: int, tags: int, clearance: float, n_shoppers: int, seed: int
) -> None:
    kw = dict(
        room_size=room, n_racks=n_racks, n_obstacles=n_obstacles, tags_per_rack=tags, clearance=clearance,
        n_shoppers=n_shoppers, layout_attempts=10,
    )  # fmt: skip
    try:
        cfg = get_config("small", **kw)
    except ValueError as e:
        assert "StoreConfig." in str(e)
        return
    try:
        layout = generate_layout(cfg, np.random.default_rng(seed))
    except ValueError as e:
        assert "could not generate a store layout" in str(e) and f"n_racks={n_racks}" in str(e)
        return
    validate_layout(cfg, layout)
    assert racks_readable(cfg, layout).all()
    assert _min_gaps(cfg, layout) >= clearance - 1e-9
    env = StoreEnv(config=cfg)
    obs, _ = env.reset(seed=seed)
    assert env.observation_space.contains(obs)


# -- snapshot and rendering -------------------------------------------------------------------------------
def test_snapshot_is_a_read_only_copy_with_the_contract_fields() -> None:
    env = gym.make("RFIDStoreDynamic-v0")
    env.reset(seed=0)
    snap = env.unwrapped.snapshot()
    c = snap.config
    assert snap.rack_xy.shape == (c.n_racks, 2) and snap.tag_xy.shape == (c.n_racks, c.tags_per_rack, 2)
    assert snap.obstacle_lo.shape == snap.obstacle_hi.shape == (c.n_obstacles, 2)
    assert snap.shopper_xy.shape == (10, 2) and snap.robot_xy.shape == (2,) and snap.tags_read.dtype == bool
    assert (snap.step, snap.max_steps, snap.rack_radius, snap.robot_radius, snap.shopper_radius) == (
        0, 20_000, 0.5, 0.3, 0.3,
    )  # fmt: skip
    with pytest.raises(ValueError):
        snap.robot_xy[0] = 0.0
    before = snap.shopper_xy.copy()
    for _ in range(5):
        env.step(np.array([1.0, 0.0], dtype=np.float32))
    assert np.array_equal(snap.shopper_xy, before) and env.unwrapped.snapshot().step == 5
    # tag positions lie on the racks' circumference
    d = np.linalg.norm(snap.tag_xy - snap.rack_xy[:, None], axis=-1)
    np.testing.assert_allclose(d, 0.5)


def test_rgb_array_frames_and_headless_human_mode() -> None:
    env = gym.make(SMALL, render_mode="rgb_array", render_size=200)
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[1] == 200 and frame.shape[2] == 3
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 4
    human = gym.make(SMALL, render_mode="human", render_size=100)
    human.reset(seed=0)
    human.step(np.zeros(2, dtype=np.float32))
    human.close()


def test_nothing_ever_overlaps_and_shoppers_move() -> None:
    env = StoreEnv("dynamic", room_size=20.0, n_racks=8, n_obstacles=3, n_shoppers=6, max_steps=300)
    env.reset(seed=4)
    start = env.snapshot().shopper_xy
    cfg = env.config
    for a in np.random.default_rng(0).uniform(-1, 1, size=(300, 2)).astype(np.float32):
        env.step(np.array([1.0, a[1]], dtype=np.float32))
        s = env.snapshot()
        discs = np.vstack([s.robot_xy[None], s.shopper_xy])
        radii = np.array([cfg.robot_radius] + [cfg.shopper_radius] * 6)
        layout = make_layout(
            cfg, s.rack_xy, s.robot_xy, s.robot_theta, s.obstacle_lo, s.obstacle_hi, s.shopper_xy
        )
        validate_layout(
            cfg, layout
        )  # robot and shoppers clear of walls, racks, obstacles; shoppers of the robot
        d = np.linalg.norm(discs[:, None] - discs[None], axis=-1) - radii[:, None] - radii[None]
        assert d[~np.eye(7, dtype=bool)].min() >= 0.0
    moved = np.linalg.norm(env.snapshot().shopper_xy - start, axis=-1)
    assert (moved > 1.0).sum() >= 4


def test_rendered_rack_turns_green_when_fully_read() -> None:
    env = _empty_room(tags_per_rack=2, read_p_max=1.0, render_mode="rgb_array", render_size=200)
    layout = make_layout(env.config, rack_xy=[[5.0, 5.0]], robot_xy=[5.85, 5.0])
    env.reset(seed=0, options={"layout": layout})
    centre = (100, 100)  # (row, column) of world (5, 5) in a 200 px frame of a 10 m room
    assert tuple(env.render()[centre]) == (40, 90, 220)  # blue
    for _ in range(100):
        *_, term, _, _ = env.step(np.zeros(2, dtype=np.float32))
        if term:
            break
    assert term and tuple(env.render()[centre]) == (40, 170, 60)  # green

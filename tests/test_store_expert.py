"""The scripted store expert: planning helpers, success and safety on the presets, determinism, batching."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

import sb3_rirl  # noqa: F401  (registers the store ids)
from sb3_rirl.envs import ENV_IDS, make_store_vec_env
from sb3_rirl.experts import get_expert
from sb3_rirl.experts.planning import Grid, dijkstra_to_goal, lookahead_point, pure_pursuit, static_clearance
from sb3_rirl.experts.store import StoreExpert, make_store_expert

EMPTY = np.zeros((0, 2))


# -- planning helpers ----------------------------------------------------------------------------------
def test_static_clearance_matches_geometry() -> None:
    racks = np.array([[5.0, 5.0]])
    lo, hi = np.array([[1.0, 7.0]]), np.array([[3.0, 8.0]])
    x = np.array([5.0, 6.0, 2.0, 4.0, 0.5])
    y = np.array([5.0, 5.0, 7.5, 8.5, 5.0])
    got = static_clearance(x, y, 10.0, racks, 0.5, lo, hi)
    # inside the rack (negative), 0.5 m off the rack, inside the box, corner distance to the box, wall
    np.testing.assert_allclose(got, [-0.5, 0.5, 0.0, math.hypot(1.0, 0.5), 0.5])


def _wall_grid() -> Grid:
    """A 10 m room with a thin wall along x = 5 from y = 0 to y = 8 (the gap is at the top)."""
    return Grid.build(10.0, EMPTY, 0.5, np.array([[4.9, 0.0]]), np.array([[5.1, 8.0]]), 0.2, 0.36, 0.8)


def test_grid_blocks_cells_near_surfaces() -> None:
    grid = _wall_grid()
    free = grid.free.reshape(grid.ny, grid.nx)
    assert not free[0].any() and not free[:, 0].any()  # walls of the room
    cx = (np.arange(grid.nx) + 0.5) * grid.cell
    near_wall = np.abs(cx - 5.0) < 0.1 + 0.36
    assert not free[10, near_wall].any() and free[10, ~near_wall][2:-2].all()
    # costs grow towards obstacles and are finite exactly on the free cells
    cost = np.asarray(grid.cost)
    assert np.array_equal(np.isfinite(cost), grid.free)
    assert (
        math.isfinite(cost[grid.index(4.5, 3.0)])
        and cost[grid.index(4.5, 3.0)] > cost[grid.index(2.0, 3.0)] == 1.0
    )


def test_dijkstra_goes_around_the_wall_and_stays_free() -> None:
    grid = _wall_grid()
    goal = bytearray(grid.nx * grid.ny)
    goal[grid.index(7.0, 2.0)] = 1
    path = dijkstra_to_goal(grid, grid.index(3.0, 2.0), goal)
    assert path is not None and path[0] == grid.index(3.0, 2.0) and goal[path[-1]]
    assert grid.free[path].all()
    pts = grid.centres(np.asarray(path))
    assert pts[:, 1].max() > 8.0  # through the gap at the top
    assert np.all(np.hypot(*np.diff(pts, axis=0).T) <= grid.cell * math.sqrt(2) + 1e-9)  # 8-connected
    length = np.hypot(*np.diff(pts, axis=0).T).sum()
    assert 13.0 < length < 17.0  # about 2 * sqrt(2^2 + 6.4^2) = 13.4 plus clearance detours


def test_dijkstra_returns_none_for_an_enclosed_goal_and_respects_blocked_cells() -> None:
    lo = np.array([[6.0, 6.0], [6.0, 6.0], [6.0, 8.8], [8.8, 6.0]])
    hi = np.array([[9.0, 6.2], [6.2, 9.0], [9.0, 9.0], [9.0, 9.0]])
    grid = Grid.build(10.0, EMPTY, 0.5, lo, hi, 0.2, 0.36, 0.8)
    goal = bytearray(grid.nx * grid.ny)
    goal[grid.index(7.5, 7.5)] = 1
    assert dijkstra_to_goal(grid, grid.index(2.0, 2.0), goal) is None
    open_goal = {grid.index(4.0, 2.0)}
    blocked = set(grid.cells_near(3.0, 2.0, 0.7).tolist()) - {grid.index(2.0, 2.0)}
    path = dijkstra_to_goal(grid, grid.index(2.0, 2.0), open_goal, blocked)
    assert path is not None and not blocked.intersection(path)


def test_pure_pursuit_turns_then_drives() -> None:
    ahead = pure_pursuit(0.0, 0.0, 0.0, np.array([1.0, 0.0]), 5.0, 1.0, 1.5, 0.25)
    assert ahead == (1.0, 0.0)
    behind = pure_pursuit(0.0, 0.0, 0.0, np.array([-1.0, 0.1]), 5.0, 1.0, 1.5, 0.25)
    assert behind[0] == 0.0 and behind[1] == 1.0  # turn in place, full left
    near = pure_pursuit(0.0, 0.0, 0.0, np.array([1.0, 0.0]), 0.05, 1.0, 1.5, 0.25)
    assert near[0] == pytest.approx(0.2)  # never drives past the path end
    path = np.stack([np.linspace(0, 5, 26), np.zeros(26)], axis=1)
    target, progress, cross = lookahead_point(path, 0, 1.0, 0.3, 0.6)
    assert progress == 5 and cross == pytest.approx(0.3) and target[0] > 1.0


# -- the expert on the store presets -------------------------------------------------------------------
def run_episode(env: gym.Env, seed: int, noise: float = 0.0, max_steps: int | None = None) -> dict:
    """Play one seeded expert episode; returns its steps, info and actions."""
    expert = make_store_expert(env, seed=seed, noise=noise)
    obs, info = env.reset(seed=seed)
    actions = []
    done, steps = False, 0
    while not done and (max_steps is None or steps < max_steps):
        action, _ = expert.predict(obs)
        assert action.shape == (2,) and action.dtype == np.float32
        actions.append(action)
        obs, _, terminated, truncated, info = env.step(action)
        steps += 1
        done = terminated or truncated
    return {"steps": steps, "info": info, "actions": np.array(actions), "terminated": done and terminated}


def test_registered_for_every_store_id() -> None:
    for env_id in ENV_IDS:
        assert get_expert(env_id) is make_store_expert


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_reads_every_tag_on_small_without_collisions(seed: int) -> None:
    env = gym.make("RFIDStoreSmall-v0")
    out = run_episode(env, seed)
    assert out["terminated"] and out["info"]["is_success"]
    assert out["info"]["collisions"] == 0
    assert np.all(np.abs(out["actions"]) <= 1.0)


def test_reads_every_tag_on_medium() -> None:
    out = run_episode(gym.make("RFIDStoreMedium-v0"), seed=0)
    assert out["terminated"] and out["info"]["is_success"] and out["info"]["collisions"] <= 1


@pytest.mark.parametrize("env_id", ["RFIDStore-v0", "RFIDStoreDynamic-v0"])
def test_reads_steadily_on_the_paper_stores(env_id: str) -> None:
    """First 600 steps of a 50 m store: several racks' worth of tags, collisions within the target rate."""
    out = run_episode(gym.make(env_id), seed=0, max_steps=600)
    info = out["info"]
    assert info["tags_read"] >= 5 * 10  # the expert reads about 10 racks in 600 steps
    assert info["collisions"] <= (0 if env_id == "RFIDStore-v0" else 3)


def test_deterministic_given_seed_and_noise_changes_actions() -> None:
    env = gym.make("RFIDStoreSmall-v0")
    a = run_episode(env, seed=5)["actions"]
    b = run_episode(env, seed=5)["actions"]
    np.testing.assert_array_equal(a, b)
    n1 = run_episode(env, seed=5, noise=0.3, max_steps=100)["actions"]
    n2 = run_episode(env, seed=5, noise=0.3, max_steps=100)["actions"]
    np.testing.assert_array_equal(n1, n2)
    assert np.all(np.abs(n1) <= 1.0) and n1.dtype == np.float32
    assert not np.array_equal(n1, a[: len(n1)])
    n3 = run_episode(env, seed=6, noise=0.3, max_steps=100)["actions"]
    assert not np.array_equal(n1, n3)


def test_noisy_expert_still_finishes_small() -> None:
    out = run_episode(gym.make("RFIDStoreSmall-v0"), seed=1, noise=0.2)
    assert out["info"]["is_success"]


def _play_vec(vec_env, n_steps: int) -> tuple[np.ndarray, int]:
    expert = make_store_expert(vec_env, seed=0)
    obs = vec_env.reset()
    actions, episodes = [], 0
    for _ in range(n_steps):
        action, _ = expert.predict(obs)
        assert action.shape == (vec_env.num_envs, 2) and action.dtype == np.float32
        actions.append(action)
        obs, _, dones, _ = vec_env.step(action)
        episodes += int(dones.sum())
    return np.array(actions), episodes


def test_batched_vec_envs_match_single_env_experts() -> None:
    """StoreVecEnv and DummyVecEnv give the per-env experts' actions, across auto-resets."""
    n_envs, n_steps = 3, 320
    vec_actions, episodes = _play_vec(
        make_store_vec_env("RFIDStoreSmall-v0", n_envs=n_envs, seed=10), n_steps
    )
    assert episodes >= n_envs  # every sub-env finished at least once: the plans were reset
    dummy = DummyVecEnv([lambda: gym.make("RFIDStoreSmall-v0") for _ in range(n_envs)])
    dummy.seed(10)
    dummy_actions, _ = _play_vec(dummy, n_steps)
    np.testing.assert_array_equal(vec_actions, dummy_actions)
    for i in range(n_envs):  # a single env with seed 10 + i and its own expert: same first episode
        single = run_episode(gym.make("RFIDStoreSmall-v0"), seed=10 + i)["actions"]
        np.testing.assert_array_equal(single, vec_actions[: len(single), i])


def test_new_episodes_reset_the_plan() -> None:
    """The plan is dropped on episode_start and when the snapshot's step counter goes back."""
    env = gym.make("RFIDStoreSmall-v0")
    expert = make_store_expert(env)
    controller = expert.controllers[0]
    obs, _ = env.reset(seed=3)
    for _ in range(30):
        obs, *_ = env.step(expert.predict(obs)[0])
    state = controller.state
    expert.predict(obs, episode_start=np.array([False]))
    assert controller.state is state and state.last_step == 30
    expert.predict(obs, episode_start=np.array([True]))
    assert controller.state is not state and controller.state.target is not None
    state = controller.state
    obs, _ = env.reset(seed=3)  # same layout, step counter back to 0, no flag
    action, _ = expert.predict(obs)
    assert controller.state is not state and controller.state.last_step == 0
    np.testing.assert_array_equal(action, make_store_expert(env).predict(obs)[0])
    with pytest.raises(ValueError, match="episode_start has 2 entries"):
        expert.predict(obs, episode_start=np.array([True, False]))


def test_bad_inputs_give_clear_errors() -> None:
    env = gym.make("RFIDStoreSmall-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="noise"):
        make_store_expert(env, noise=-0.1)
    expert = make_store_expert(env)
    with pytest.raises(ValueError, match="observation of shape"):
        expert.predict(np.zeros((3, 5), dtype=np.float32))
    with pytest.raises(TypeError, match="no snapshot"):
        StoreExpert(gym.make("CartPole-v1"))

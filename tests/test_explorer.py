"""The observation-consistent store expert ("explorer"): no privileged state, full scans, replay, registry."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import VecEnv

import sb3_rirl  # noqa: F401  (registers the store ids)
from sb3_rirl import experts
from sb3_rirl.envs import ENV_IDS, StoreEnv, make_layout, make_store_vec_env
from sb3_rirl.experts import DEFAULT_EXPERT, expert_names, get_expert, register_expert, registered_experts
from sb3_rirl.experts.explorer import (
    ExplorerController,
    ExplorerExpert,
    StoreConstants,
    make_explorer_expert,
)
from sb3_rirl.experts.store import make_store_expert

STORE_IDS = tuple(ENV_IDS)


def _forbid_snapshot(env: gym.Env) -> None:
    """Make the env's privileged state unreachable: snapshot() raises."""

    def snapshot() -> None:
        raise AssertionError("the explorer read the privileged snapshot")

    env.unwrapped.snapshot = snapshot  # type: ignore[attr-defined]


def _play(env: gym.Env, expert: ExplorerExpert, seed: int, max_steps: int | None = None) -> dict:
    """One episode driven by ``expert`` from observations only; its observations, actions and last info."""
    obs, info = env.reset(seed=seed)
    observations, actions = [obs], []
    done, steps = False, 0
    while not done and (max_steps is None or steps < max_steps):
        action, _ = expert.predict(obs, episode_start=np.array([steps == 0]))
        assert action.shape == (2,) and action.dtype == np.float32 and np.all(np.abs(action) <= 1.0)
        actions.append(action)
        obs, _, terminated, truncated, info = env.step(action)
        observations.append(obs)
        steps += 1
        done = terminated or truncated
    return {"obs": np.array(observations), "actions": np.array(actions), "info": info, "steps": steps}


def _references(obj: object, seen: set[int] | None = None) -> list[object]:
    """Every object reachable from ``obj``'s attributes, lists, tuples and dicts (not into numpy arrays)."""
    seen = set() if seen is None else seen
    if id(obj) in seen or isinstance(obj, (np.ndarray, str, bytes, int, float, bool, type(None))):
        return []
    seen.add(id(obj))
    found = [obj]
    children: list[object] = []
    if isinstance(obj, dict):
        children = [*obj.keys(), *obj.values()]
    elif isinstance(obj, (list, tuple, set)):
        children = list(obj)
    elif hasattr(obj, "__dict__"):
        children = list(vars(obj).values())
    for child in children:
        found += _references(child, seen)
    return found


# -- no handle on the env's state ------------------------------------------------------------------------
def test_holds_no_env_and_never_reads_the_snapshot() -> None:
    env = gym.make("RFIDStoreSmall-v0")
    _forbid_snapshot(env)
    expert = make_explorer_expert(env, seed=0)
    reachable = _references(expert)
    assert not any(isinstance(o, (gym.Env, VecEnv)) for o in reachable)
    assert not any(type(o).__name__ in ("StoreWorld", "StoreSnapshot", "Layout") for o in reachable)
    out = _play(env, expert, seed=2)
    assert out["info"]["is_success"] and out["info"]["collisions"] == 0


def test_built_from_constants_alone_matches_the_factory() -> None:
    """An expert made from the preset name (no env at all) acts exactly like the registered factory's."""
    env = gym.make("RFIDStoreSmall-v0")
    from_env = _play(env, make_explorer_expert(env), seed=4)
    no_env = ExplorerExpert("small")
    obs, _ = env.reset(seed=4)
    for t, expected in enumerate(from_env["actions"]):
        action, _ = no_env.predict(obs, episode_start=np.array([t == 0]))
        np.testing.assert_array_equal(action, expected)
        obs, *_ = env.step(action)
    constants = StoreConstants.from_config("RFIDStoreSmall-v0")
    assert (constants.room_size, constants.tags_per_rack, constants.read_range) == (15.0, 5, 2.0)


# -- quality ---------------------------------------------------------------------------------------------
# Measured with `benchmarks/expert_quality.py --expert explorer` on seeds 0-99: every Small episode read
# every tag with no collision (docs/expert.md); these seeds are a sample of that.
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_scans_small_fully_without_collisions(seed: int) -> None:
    env = gym.make("RFIDStoreSmall-v0")
    _forbid_snapshot(env)
    out = _play(env, make_explorer_expert(env), seed=seed)
    assert out["info"]["is_success"] and out["info"]["collisions"] == 0
    assert out["steps"] < env.spec.max_episode_steps


def test_finds_a_rack_the_start_cannot_see() -> None:
    """A rack hidden behind a wall of boxes is found by exploring, then read."""
    env = StoreEnv("small", room_size=15.0, n_racks=2, n_obstacles=1, max_steps=1500)
    # the box sits between the start and the second rack: no ray from the start reaches it
    layout = make_layout(
        env.config,
        rack_xy=[[4.0, 4.0], [12.0, 7.5]],
        robot_xy=[2.5, 7.5],
        robot_theta=0.0,
        obstacle_lo=[[8.0, 4.0]],
        obstacle_hi=[[9.0, 11.0]],
    )
    obs, _ = env.reset(seed=0, options={"layout": layout})
    expert = ExplorerExpert(env.config)
    controller = expert.controllers[0]
    assert len(controller.racks) == 0
    action, _ = expert.predict(obs)
    assert len(controller.racks) == 1  # only the visible rack is mapped
    done, steps, info = False, 0, {}
    while not done:
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
        steps += 1
        action, _ = expert.predict(obs)
    assert info["is_success"] and info["collisions"] == 0
    assert len(controller.racks) == 2


def test_dead_reckons_exactly_without_odometry() -> None:
    env = gym.make("RFIDStoreSmall-v0", odometry=False)
    obs, _ = env.reset(seed=5)
    start = env.unwrapped.snapshot()  # the test may look; the expert may not
    expert = make_explorer_expert(env)
    for _ in range(80):
        obs, *_ = env.step(expert.predict(obs)[0])
    expert.predict(obs)  # integrates the 80th observation
    now = env.unwrapped.snapshot()
    controller = expert.controllers[0]
    x, y, theta = controller.pose
    c, s = math.cos(start.robot_theta), math.sin(start.robot_theta)
    d = now.robot_xy - start.robot_xy
    assert x - controller.offset == pytest.approx(c * d[0] + s * d[1], abs=1e-9)
    assert y - controller.offset == pytest.approx(-s * d[0] + c * d[1], abs=1e-9)
    assert math.remainder(theta - (now.robot_theta - start.robot_theta), 2 * math.pi) == pytest.approx(
        0, abs=1e-9
    )


# -- taking over from any history ------------------------------------------------------------------------
def test_replay_of_its_own_history_gives_the_live_action() -> None:
    env = gym.make("RFIDStoreSmall-v0")
    out = _play(env, make_explorer_expert(env), seed=1)
    fresh = ExplorerExpert("small")
    for k in (0, 1, 17, 60, out["steps"] - 1):
        np.testing.assert_array_equal(fresh.replay(out["obs"][: k + 1]), out["actions"][k])


def test_replay_of_another_policys_history_matches_watching_it() -> None:
    """Labels for a learner's trajectory: replaying it equals having watched it step by step."""
    env = gym.make("RFIDStoreSmall-v0")
    rng = np.random.default_rng(0)
    watcher = make_explorer_expert(env)
    obs, _ = env.reset(seed=3)
    history, labels = [obs], []
    for t in range(60):
        labels.append(watcher.predict(obs, episode_start=np.array([t == 0]))[0])
        obs, *_ = env.step(rng.uniform(-1, 1, size=2).astype(np.float32))
        history.append(obs)
    labels.append(watcher.predict(obs)[0])
    assert len(watcher.controllers[0].racks) >= 1
    late = ExplorerExpert("small")
    np.testing.assert_array_equal(late.replay(history), labels[-1])
    np.testing.assert_array_equal(late.replay(history[:31]), labels[30])
    with pytest.raises(ValueError, match="at least one observation"):
        late.replay(np.zeros((0, 169)))


def test_replay_without_odometry_needs_the_executed_actions() -> None:
    env = gym.make("RFIDStoreSmall-v0", odometry=False)
    rng = np.random.default_rng(1)
    watcher = make_explorer_expert(env)
    obs, _ = env.reset(seed=0)
    history, executed = [obs], []
    for t in range(40):
        watcher.predict(obs, episode_start=np.array([t == 0]))
        action = rng.uniform(-1, 1, size=2).astype(np.float32)
        watcher.controllers[0].last_action = action.astype(np.float64)  # tell it what really ran
        executed.append(action)
        obs, *_ = env.step(action)
        history.append(obs)
    label = watcher.predict(obs)[0]
    np.testing.assert_array_equal(
        ExplorerExpert(env.unwrapped.config).replay(history, actions=executed), label
    )


# -- batching and episodes -------------------------------------------------------------------------------
def test_vec_env_gives_each_sub_env_its_own_map() -> None:
    n_envs = 3
    venv = make_store_vec_env("RFIDStoreSmall-v0", n_envs=n_envs, seed=10)
    expert = get_expert("RFIDStoreSmall-v0", "explorer")(venv, seed=0)
    obs = venv.reset()
    starts = np.ones(n_envs, dtype=bool)
    actions, finished = [], np.zeros(n_envs, dtype=bool)
    for _ in range(200):
        action, _ = expert.predict(obs, episode_start=starts)
        assert action.shape == (n_envs, 2) and action.dtype == np.float32
        actions.append(action)
        obs, _, starts, infos = venv.step(action)
        finished |= starts
    assert finished.all()
    for i in range(n_envs):  # a single env seeded 10 + i with its own explorer: the same first episode
        single = _play(gym.make("RFIDStoreSmall-v0"), ExplorerExpert("small"), seed=10 + i)["actions"]
        np.testing.assert_array_equal(single, np.array(actions)[: len(single), i])
    with pytest.raises(ValueError, match="episode_start has 2 entries"):
        expert.predict(obs, episode_start=np.array([True, False]))
    with pytest.raises(ValueError, match="observation of shape"):
        expert.predict(obs[:2])


def test_a_new_episode_is_recognised_without_episode_start() -> None:
    env = gym.make("RFIDStoreSmall-v0")
    expert = ExplorerExpert("small")
    obs, _ = env.reset(seed=0)
    for _ in range(30):
        obs, *_ = env.step(expert.predict(obs)[0])
    assert expert.controllers[0].t == 30
    obs, _ = env.reset(seed=1)
    action, _ = expert.predict(obs)  # odometry back at the start pose: a new episode
    assert expert.controllers[0].t == 1
    np.testing.assert_array_equal(action, ExplorerExpert("small").predict(obs)[0])


def test_bad_inputs_give_clear_errors() -> None:
    with pytest.raises(ValueError, match="noise"):
        ExplorerExpert("small", noise=-1.0)
    with pytest.raises(ValueError, match="n_envs"):
        ExplorerExpert("small", n_envs=0)
    with pytest.raises(ValueError, match="observation of shape"):
        ExplorerExpert("small").predict(np.zeros(5, dtype=np.float32))
    with pytest.raises(TypeError, match="not an RFID store env"):
        make_explorer_expert(gym.make("CartPole-v1"))
    controller = ExplorerController(StoreConstants.from_config("small"))
    with pytest.raises(ValueError, match="observation of size"):
        controller.step(np.zeros(3))


def test_noise_is_seeded_and_clipped() -> None:
    env = gym.make("RFIDStoreSmall-v0")
    a = _play(env, make_explorer_expert(env, seed=5, noise=0.3), seed=0, max_steps=40)["actions"]
    b = _play(env, make_explorer_expert(env, seed=5, noise=0.3), seed=0, max_steps=40)["actions"]
    clean = _play(env, make_explorer_expert(env), seed=0, max_steps=40)["actions"]
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, clean) and np.all(np.abs(a) <= 1.0)


# -- the named registry ----------------------------------------------------------------------------------
def test_registry_names_and_defaults() -> None:
    assert DEFAULT_EXPERT == "scripted"
    for env_id in STORE_IDS:
        assert get_expert(env_id) is make_store_expert  # the default is unchanged
        assert get_expert(env_id, DEFAULT_EXPERT) is make_store_expert
        assert get_expert(env_id, None) is make_store_expert
        assert get_expert(env_id, "explorer") is make_explorer_expert
        assert expert_names(env_id) == ["scripted", "explorer"]
    assert get_expert("RFIDStoreSmall-v0", "no-such-expert") is None
    assert get_expert("CartPoleNoVel-v1", "explorer") is None and get_expert(None, "explorer") is None
    assert expert_names("CartPoleNoVel-v1") == ["scripted"] and expert_names("NoSuchEnv-v0") == []
    assert "CartPoleNoVel-v1" in registered_experts() and "RFIDStoreSmall-v0" in registered_experts()
    assert registered_experts("explorer") == sorted(STORE_IDS) and registered_experts("nope") == []
    assert "explorer" in expert_names()


def test_register_under_a_name_keeps_the_default(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(experts, "_NAMED", {name: dict(table) for name, table in experts._NAMED.items()})
    monkeypatch.setattr(experts, "_REGISTRY", dict(experts._REGISTRY))

    def factory(env: object, seed: int | None = None, noise: float = 0.0) -> None:
        return None

    register_expert("RFIDStoreSmall-v0", factory, name="mine")
    register_expert("MyEnv-v0", "sb3_rirl.experts.explorer:make_explorer_expert", name="mine")
    assert get_expert("RFIDStoreSmall-v0", "mine") is factory
    assert get_expert("MyEnv-v0", "mine") is make_explorer_expert  # "module:attr" resolved on first use
    assert get_expert("RFIDStoreSmall-v0") is make_store_expert and get_expert("MyEnv-v0") is None
    register_expert("MyEnv-v0", factory)  # the default name, as every existing call does
    assert get_expert("MyEnv-v0") is factory and expert_names("MyEnv-v0") == ["scripted", "mine"]
    with pytest.raises(ValueError, match="non-empty string"):
        register_expert("MyEnv-v0", factory, name="")

"""Recording demonstrations (callables, SB3 models, recurrent models, VecEnvs, obs transforms), the CLI and
imitation interop."""

from __future__ import annotations

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_rirl import demos, experts
from sb3_rirl.demos import Demonstrations

torch.set_num_threads(1)

COUNT_ID = "DemosTestCount-v0"


class CountEnv(gym.Env):
    """Action 1 counts up; success (terminated) at 3 counts, TimeLimit truncation at 6 steps."""

    observation_space = gym.spaces.Box(0.0, 10.0, shape=(2,), dtype=np.float32)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.count, self.noise = 0, float(self.np_random.uniform(0, 1))
        return self._obs(), {}

    def _obs(self):
        return np.array([self.count, self.noise], dtype=np.float32)

    def step(self, action):
        self.count += int(action)
        done = self.count >= 3
        return (
            self._obs(),
            float(action),
            done,
            False,
            {"is_success": done, "tags_read": self.count, "label": "x"},
        )


class CountExpert:
    """Scripted expert: counts when the observed noise is above ``threshold``."""

    def __init__(self, env, seed=None, noise=0.0):
        self.threshold = 0.3 + noise

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.asarray(observation[..., 1] > self.threshold, dtype=np.int64), state


if COUNT_ID not in gym.registry:
    gym.register(COUNT_ID, entry_point=CountEnv, max_episode_steps=6)


@pytest.fixture
def count_expert(monkeypatch):
    monkeypatch.setitem(experts._REGISTRY, COUNT_ID, CountExpert)


def angle_velocity_expert(obs: np.ndarray) -> int:
    """A CartPole controller that needs the (maskable) angular velocity."""
    return int(obs[2] + 0.5 * obs[3] > 0)


def test_record_callable_episode_info_and_determinism():
    d = demos.record(COUNT_ID, expert=lambda o: int(o[1] > 0.3), n_episodes=6, seed=3)
    assert d.n_episodes == 6 and d.metadata["env_id"] == COUNT_ID and d.metadata["seed"] == 3
    success = d.infos["success"]
    assert success.dtype == bool and d.infos["terminated"].tolist() == success.tolist()
    assert (d.infos["truncated"] == ~success).all()
    assert d.episode_lengths[success].tolist() == [3] * int(success.sum())
    assert (d.episode_lengths[~success] == 6).all()
    assert d.infos["tags_read"].tolist() == np.where(success, 3, 0).tolist()
    assert "label" not in d.infos  # non-numeric info is not kept
    assert 0 < success.sum() < 6, "seeds give different episodes"
    assert d.summary()["success_rate"] == success.mean()
    assert d == demos.record(COUNT_ID, expert=lambda o: int(o[1] > 0.3), n_episodes=6, seed=3)
    # episode i is reset with seed + i
    env = gym.make(COUNT_ID)
    for i, sl in enumerate(d.episode_slices):
        first, _ = env.reset(seed=3 + i)
        np.testing.assert_array_equal(d.observations[sl][0], first)


def test_record_with_registered_expert_and_noise(count_expert):
    d = demos.record(COUNT_ID, n_episodes=4, seed=0)
    assert d.metadata["expert"].endswith("CountExpert")
    noisy = demos.record(COUNT_ID, n_episodes=4, seed=0, noise=0.7)
    assert noisy.metadata["noise"] == 0.7 and not noisy.infos["success"].any()
    with pytest.raises(ValueError, match="store_action='intended' needs an expert that keeps its actions"):
        demos.record(COUNT_ID, n_episodes=1, noise=0.7, store_action="intended")


def test_record_errors():
    with pytest.raises(
        ValueError, match=r"no expert 'scripted' registered for env id 'CartPole-v1' \(ids with one: \["
    ):
        demos.record("CartPole-v1", n_episodes=1)
    with pytest.raises(ValueError, match="cannot make env 'NoSuchEnv-v0'"):
        demos.record("NoSuchEnv-v0", expert=lambda o: 0)
    with pytest.raises(ValueError, match="n_episodes must be a positive integer"):
        demos.record("CartPole-v1", expert=lambda o: 0, n_episodes=0)
    with pytest.raises(ValueError, match="noise only applies"):
        demos.record("CartPole-v1", expert=lambda o: 0, noise=0.1)
    with pytest.raises(ValueError, match=r"expert returned an action of shape \(3,\)"):
        demos.record("CartPole-v1", expert=lambda o: np.zeros(3, dtype=np.int64), n_episodes=1)
    with pytest.raises(ValueError, match="env_kwargs only apply"):
        demos.record(gym.make("CartPole-v1"), expert=lambda o: 0, env_kwargs={"a": 1})
    with pytest.raises(TypeError, match="expert must have"):
        demos.record("CartPole-v1", expert=3)


def test_box_actions_are_clipped_and_stored_as_float32():
    d = demos.record(
        "Pendulum-v1", expert=lambda o: np.array([5.0]), n_episodes=1, env_kwargs={"max_episode_steps": 5}
    )
    assert d.actions.dtype == np.float32 and d.actions.shape == (5, 1) and (d.actions == 2.0).all()
    d.check_compatible(gym.make("Pendulum-v1"))


def test_record_from_vec_env_matches_single_env_episodes():
    single = demos.record("CartPole-v1", expert=angle_velocity_expert, n_episodes=2, seed=5)
    venv = DummyVecEnv([lambda: gym.make("CartPole-v1")] * 2)

    def batched(obs):
        return np.array([angle_velocity_expert(o) for o in obs])

    vec = demos.record(venv, expert=batched, n_episodes=3, seed=5)
    # quotas [2, 1]: episodes are (env 0 #0, env 0 #1, env 1 #0); env j's first episode is seeded seed + j
    assert vec.n_episodes == 3 and vec.metadata["n_envs"] == 2
    for v_ep, s_ep in [(0, 0), (2, 1)]:
        a, b = vec.episode(v_ep), single.episode(s_ep)
        np.testing.assert_array_equal(a["observations"], b["observations"])
        np.testing.assert_array_equal(a["actions"], b["actions"])
        np.testing.assert_array_equal(a["final_observation"], b["final_observation"])
    vec.check_compatible(venv)


# --------------------------------------------------------------------------- SB3 experts
@pytest.fixture(scope="module")
def ppo_cartpole():
    from stable_baselines3 import PPO

    model = PPO("MlpPolicy", "CartPole-v1", n_steps=256, batch_size=64, n_epochs=2, seed=0, device="cpu")
    return model.learn(1024)


def test_record_sb3_model_with_velocity_mask(ppo_cartpole):
    """Expert sees CartPole-v1's full observation; the dataset stores CartPoleNoVel-v1's masked one."""
    pytest.importorskip("rl_zoo3")
    import rl_zoo3.import_envs  # noqa: F401  (registers CartPoleNoVel-v1)
    from rl_zoo3.wrappers import MaskVelocityWrapper

    mask = MaskVelocityWrapper(gym.make("CartPole-v1"))
    d = demos.record(
        "CartPole-v1",
        expert=ppo_cartpole,
        n_episodes=2,
        seed=11,
        obs_transform=mask.observation,
        store_env_id="CartPoleNoVel-v1",
    )
    assert d.metadata["env_id"] == "CartPoleNoVel-v1" and d.metadata["record_env_id"] == "CartPole-v1"
    assert d.metadata["expert"] == "PPO" and "MaskVelocityWrapper.observation" in d.metadata["obs_transform"]
    assert (d.observations[:, [1, 3]] == 0).all() and (d.final_observations[:, [1, 3]] == 0).all()
    d.check_compatible(gym.make("CartPoleNoVel-v1"))
    # Replay: the stored actions are the model's actions on the *full* observations.
    env = gym.make("CartPole-v1")
    for i, sl in enumerate(d.episode_slices):
        obs, _ = env.reset(seed=11 + i)
        for obs_stored, action in zip(d.observations[sl], d.actions[sl], strict=True):
            np.testing.assert_array_equal(obs_stored, mask.observation(obs))
            assert ppo_cartpole.predict(obs, deterministic=True)[0] == action
            obs, *_ = env.step(action)
        np.testing.assert_array_equal(d.final_observations[i], mask.observation(obs))


def test_obs_transform_expert_sees_full_observation():
    pytest.importorskip("rl_zoo3")
    import rl_zoo3.import_envs  # noqa: F401
    from rl_zoo3.wrappers import MaskVelocityWrapper

    mask = MaskVelocityWrapper(gym.make("CartPole-v1")).observation
    full = demos.record("CartPole-v1", expert=angle_velocity_expert, n_episodes=2, seed=0)
    masked = demos.record(
        "CartPole-v1",
        expert=angle_velocity_expert,
        n_episodes=2,
        seed=0,
        obs_transform=mask,
        store_env_id="CartPoleNoVel-v1",
    )
    np.testing.assert_array_equal(masked.actions, full.actions)  # same behaviour: the expert saw full obs
    np.testing.assert_array_equal(masked.observations, full.observations * np.array([1, 0, 1, 0], np.float32))
    with pytest.raises(ValueError, match="observation_space"):
        masked.check_compatible(gym.make("Pendulum-v1"))
    # Without a store id the transformed observations get an unbounded Box of their shape.
    first = demos.record(
        "CartPole-v1", expert=angle_velocity_expert, n_episodes=1, obs_transform=lambda o: o[[0, 2]]
    )
    assert first.observations.shape[1:] == (2,) and first.metadata["observation_space"]["low"] == "-inf"
    with pytest.raises(ValueError, match="different action space"):
        demos.record(
            "CartPole-v1",
            expert=angle_velocity_expert,
            n_episodes=1,
            obs_transform=mask,
            store_env_id="Pendulum-v1",
        )


def test_record_recurrent_model_threads_state():
    from sb3_contrib import RecurrentPPO

    model = RecurrentPPO(
        "MlpLstmPolicy",
        "CartPole-v1",
        n_steps=16,
        seed=0,
        device="cpu",
        policy_kwargs={"lstm_hidden_size": 8},
    )
    d = demos.record("CartPole-v1", expert=model, n_episodes=2, seed=0)
    env = gym.make("CartPole-v1")
    for i, sl in enumerate(d.episode_slices):
        obs, _ = env.reset(seed=i)
        state, start = None, True
        for action in d.actions[sl]:
            expected, state = model.predict(
                obs, state=state, episode_start=np.array([start]), deterministic=True
            )
            start = False
            assert int(expected) == action
            obs, *_ = env.step(action)


class PhaseExpert:
    """Recurrent stub: its action is (steps since episode start // 3) % 2, kept in the returned state."""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        count = np.zeros(len(episode_start), dtype=np.int64) if state is None else state
        count = np.where(episode_start, 0, count)
        action = (count // 3) % 2
        return (action if np.ndim(observation) > 1 else action[0]), count + 1


def test_record_threads_state_and_episode_start():
    d = demos.record("CartPole-v1", expert=PhaseExpert(), n_episodes=3, seed=0)
    venv = DummyVecEnv([lambda: gym.make("CartPole-v1")] * 2)
    v = demos.record(venv, expert=PhaseExpert(), n_episodes=4, seed=0)
    for data in (d, v):
        for sl in data.episode_slices:
            assert data.actions[sl].tolist() == ((np.arange(sl.stop - sl.start) // 3) % 2).tolist()


# --------------------------------------------------------------------------- imitation
def test_imitation_round_trip():
    pytest.importorskip("imitation")
    from imitation.data import types

    d = demos.record(COUNT_ID, expert=lambda o: int(o[1] > 0.3), n_episodes=5, seed=1)
    trajectories = d.to_imitation()
    assert len(trajectories) == 5 and all(isinstance(t, types.TrajectoryWithRew) for t in trajectories)
    for e, traj in enumerate(trajectories):
        ep = d.episode(e)
        assert len(traj.obs) == len(traj.acts) + 1
        np.testing.assert_array_equal(traj.obs[:-1], ep["observations"])
        np.testing.assert_array_equal(traj.obs[-1], ep["final_observation"])
        assert traj.terminal == bool(d.infos["terminated"][e])
    back = Demonstrations.from_imitation(trajectories, metadata=d.metadata)
    for name in ("observations", "actions", "rewards", "episode_lengths", "final_observations"):
        np.testing.assert_array_equal(getattr(back, name), getattr(d, name))
    for key in ("terminated", "truncated", "return", "length"):
        np.testing.assert_array_equal(back.infos[key], d.infos[key])
    assert back.metadata == d.metadata


def test_imitation_missing_gives_install_hint(monkeypatch):
    monkeypatch.setitem(sys.modules, "imitation", None)
    monkeypatch.setitem(sys.modules, "imitation.data", None)
    d = demos.record(COUNT_ID, expert=lambda o: 1, n_episodes=1)
    with pytest.raises(ImportError, match=r"pip install --no-deps imitation"):
        d.to_imitation()


# --------------------------------------------------------------------------- CLI
def test_cli_records_and_saves(count_expert, tmp_path, capsys):
    from sb3_rirl.experiments.demos_cli import main

    out = tmp_path / "demos" / "count.npz"
    assert main(["--env", COUNT_ID, "--episodes", "4", "--seed", "2", "--out", str(out), "--progress"]) == 0
    captured = capsys.readouterr()
    printed = captured.out
    assert "recording" in captured.err  # the progress bar
    assert "success_rate" in printed and "mean_return" in printed and str(out) in printed
    loaded = Demonstrations.load(out)
    assert loaded == demos.record(COUNT_ID, n_episodes=4, seed=2)


def test_cli_errors(capsys):
    from sb3_rirl.experiments.demos_cli import main

    with pytest.raises(SystemExit) as exc:
        main(["--env", "CartPole-v1"])
    assert (
        exc.value.code == 2 and "no expert 'scripted' registered for 'CartPole-v1'" in capsys.readouterr().err
    )
    proc = subprocess.run(
        [sys.executable, "-m", "sb3_rirl.demos", "--env", "NoSuchEnv-v0"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2 and "unknown env id 'NoSuchEnv-v0'" in proc.stderr


# --------------------------------------------------------------------------- Dict observations, MultiDiscrete actions
class DictEnv(gym.Env):
    """Dict observation (Box + Discrete), MultiDiscrete action; episodes of 2-4 steps."""

    observation_space = gym.spaces.Dict(
        {"pos": gym.spaces.Box(-5, 5, (2,), np.float32), "phase": gym.spaces.Discrete(5)}
    )
    action_space = gym.spaces.MultiDiscrete([2, 3])

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.horizon = 0, int(self.np_random.integers(2, 5))
        self.pos = self.np_random.uniform(-1, 1, 2).astype(np.float32)
        return self._obs(), {}

    def _obs(self):
        return {"pos": self.pos.copy(), "phase": np.int64(self.t)}

    def step(self, action):
        self.t += 1
        self.pos = (self.pos + np.asarray(action, np.float32) * 0.1).astype(np.float32)
        return self._obs(), 1.0, self.t >= self.horizon, False, {}


def dict_expert(obs):
    return np.array([int(obs["pos"][0] > 0), obs["phase"] % 3])


def test_dict_observations_and_multidiscrete_actions(tmp_path):
    d = demos.record(DictEnv(), expert=dict_expert, n_episodes=4, seed=0)
    assert (
        set(d.observations) == {"pos", "phase"}
        and d.actions.shape == (len(d), 2)
        and d.actions.dtype == np.int64
    )
    assert d.final_observations["phase"].tolist() == d.episode_lengths.tolist()
    d.check_compatible(DictEnv())
    other = DictEnv()
    other.action_space = gym.spaces.MultiDiscrete([2, 4])
    with pytest.raises(ValueError, match=r"action_space nvec: dataset has \[2, 3\], env has \[2, 4\]"):
        d.check_compatible(other)
    other = DictEnv()
    other.observation_space = gym.spaces.Dict({"pos": gym.spaces.Box(-5, 5, (2,), np.float32)})
    with pytest.raises(ValueError, match="observation_space keys"):
        d.check_compatible(other)
    d.save(tmp_path / "dict.npz")
    assert Demonstrations.load(tmp_path / "dict.npz") == d
    obs, act, mask = d.windows(8, 3, np.random.default_rng(0))
    assert obs["pos"].shape == (8, 3, 2) and act.shape == (8, 3, 2)
    assert (obs["phase"][mask] == obs["phase"][:, :1].repeat(3, 1)[mask] + np.nonzero(mask)[1]).all()


def test_dict_imitation_round_trip():
    pytest.importorskip("imitation")
    d = demos.record(DictEnv(), expert=dict_expert, n_episodes=3, seed=1)
    back = Demonstrations.from_imitation(d.to_imitation(), metadata=d.metadata)
    for key in d.observations:
        np.testing.assert_array_equal(back.observations[key], d.observations[key])
        np.testing.assert_array_equal(back.final_observations[key], d.final_observations[key])
    np.testing.assert_array_equal(back.actions, d.actions)

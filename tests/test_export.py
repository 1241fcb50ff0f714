"""ONNX export of the recurrent actor (sb3_rirl.experiments.export): the graph run by onnxruntime gives the actions and
LSTM states of ``model.predict(..., deterministic=True)`` step for step."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from sb3_contrib import RecurrentPPO
from stable_baselines3 import PPO
from stable_baselines3.common.envs import FakeImageEnv, IdentityEnvMultiBinary, SimpleMultiObsEnv
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

import sb3_rirl
from sb3_rirl.experiments.export import INPUT_NAMES, OUTPUT_NAMES, export_onnx, main, read_obs_normalization

ort = pytest.importorskip("onnxruntime")
onnx = pytest.importorskip("onnx")

th.set_num_threads(1)
SMALL = {"lstm_hidden_size": 16, "net_arch": [16]}
ATOL = 1e-5


def _model(env, seed: int = 0, **policy_kwargs) -> RecurrentPPO:
    return RecurrentPPO(
        "MlpLstmPolicy",
        env,
        n_steps=16,
        batch_size=16,
        policy_kwargs={**SMALL, **policy_kwargs},
        seed=seed,
        device="cpu",
    )


def _session(path) -> ort.InferenceSession:
    return ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])


class OnnxActor:
    """The exported graph with its state held between steps (what a robot runs)."""

    def __init__(self, path, n_layers: int, hidden: int, batch: int = 1) -> None:
        self.session = _session(path)
        self.obs_dtype = np.int64 if self.session.get_inputs()[0].type == "tensor(int64)" else np.float32
        self.h = np.zeros((n_layers, batch, hidden), np.float32)
        self.c = np.zeros_like(self.h)

    def step(self, obs: np.ndarray, episode_start: np.ndarray) -> np.ndarray:
        feed = {"obs": np.asarray(obs, self.obs_dtype), "h_in": self.h, "c_in": self.c}
        feed["episode_start"] = np.asarray(episode_start, np.float32)
        action, self.h, self.c = self.session.run(None, feed)
        return action


def _state_shape(model: RecurrentPPO) -> tuple[int, int]:
    lstm = model.policy.lstm_actor
    return lstm.num_layers, lstm.hidden_size


def _compare_batched(
    model: RecurrentPPO, path, observations: np.ndarray, starts: np.ndarray, to_graph=lambda obs: obs
) -> None:
    """predict vs onnxruntime on a (steps, batch, ...) sequence of observations and episode starts."""
    actor = OnnxActor(path, *_state_shape(model), batch=observations.shape[1])
    state = None
    for obs, start in zip(observations, starts, strict=True):
        action, state = model.predict(obs, state, start, deterministic=True)
        onnx_action = actor.step(to_graph(obs), start)
        assert onnx_action.shape == action.shape
        np.testing.assert_allclose(onnx_action, action, atol=ATOL, rtol=0)
        np.testing.assert_allclose(actor.h, state[0], atol=ATOL, rtol=0)
        np.testing.assert_allclose(actor.c, state[1], atol=ATOL, rtol=0)


def _random_sequence(space, steps: int, batch: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    space.seed(seed)
    observations = np.stack([np.stack([space.sample() for _ in range(batch)]) for _ in range(steps)])
    rng = np.random.default_rng(seed)
    starts = rng.random((steps, batch)) < 0.1
    starts[0] = True
    return observations, starts


@pytest.fixture(scope="module")
def store_model() -> RecurrentPPO:
    model = _model(sb3_rirl.envs.make_env("RFIDStoreSmall-v0"), lstm_hidden_size=32, net_arch=[32])
    with th.no_grad():  # means well outside [-1, 1], so that the clipping is exercised
        model.policy.action_net.weight.mul_(100.0)
        model.policy.action_net.bias.fill_(0.8)
    return model


def test_store_rollout_matches_predict(store_model: RecurrentPPO, tmp_path) -> None:
    """1,000 steps of store episodes (a reset mid-episode and at the time limit): same actions and states."""
    path = export_onnx(store_model, tmp_path / "store.onnx")
    session = _session(path)
    assert [i.name for i in session.get_inputs()] == list(INPUT_NAMES)
    assert [o.name for o in session.get_outputs()] == list(OUTPUT_NAMES)
    graph = onnx.load(str(path))
    assert graph.opset_import[0].version == 17
    policy = store_model.policy
    actor_params = sum(
        p.numel()
        for m in (policy.lstm_actor, policy.mlp_extractor.policy_net, policy.action_net)
        for p in m.parameters()
    )
    assert sum(int(np.prod(t.dims)) for t in graph.graph.initializer) == actor_params  # no critic

    env = sb3_rirl.envs.make_env("RFIDStoreSmall-v0")
    actor = OnnxActor(path, *_state_shape(store_model))
    raw = OnnxActor(export_onnx(store_model, tmp_path / "raw.onnx", clip_actions=False), 1, 32)
    obs, _ = env.reset(seed=0)
    state, start = None, np.ones((1,), dtype=bool)
    zeros = np.zeros((1, 1, 32), np.float32)
    resets, clipped = 0, 0
    for step in range(1000):
        # like with like: predict clips Box actions in numpy, the default graph clips in the graph
        action, next_state = store_model.predict(obs, state, start, deterministic=True)
        onnx_action = actor.step(obs[None], start)
        np.testing.assert_allclose(onnx_action[0], action, atol=ATOL, rtol=0)
        np.testing.assert_allclose(actor.h, next_state[0], atol=ATOL, rtol=0)
        np.testing.assert_allclose(actor.c, next_state[1], atol=ATOL, rtol=0)
        # the unclipped graph: the Gaussian mean of the policy's own distribution
        with th.no_grad():
            dist, _ = policy.get_distribution(
                th.as_tensor(obs[None]),
                tuple(th.as_tensor(s) for s in (state if state is not None else (zeros, zeros))),
                th.as_tensor(start, dtype=th.float32),
            )
        mean = dist.mode().numpy()
        np.testing.assert_allclose(raw.step(obs[None], start), mean, atol=ATOL, rtol=0)
        clipped += int(np.any(np.abs(mean) > 1.0))
        state = next_state
        obs, _, terminated, truncated, _ = env.step(action)
        start = np.array([terminated or truncated or step == 200])
        if start[0]:
            obs, _ = env.reset()
            resets += 1
    assert resets >= 2 and clipped > 0


@pytest.mark.parametrize(
    "env_id, policy_kwargs",
    [
        ("CartPole-v1", {}),
        ("CartPole-v1", {"shared_lstm": True, "enable_critic_lstm": False}),
        ("CartPole-v1", {"enable_critic_lstm": False, "n_lstm_layers": 2}),
        ("CartPole-v1", {"share_features_extractor": False}),
        ("FrozenLake-v1", {}),  # Discrete observations: one-hot in the graph
    ],
)
def test_discrete_actions_batched(env_id: str, policy_kwargs: dict, tmp_path) -> None:
    """Discrete actions (argmax), LSTM variants and a dynamic batch of 3 with scattered episode starts."""
    model = _model(env_id, **policy_kwargs)
    path = export_onnx(model, tmp_path / "actor.onnx", opset=18)
    observations, starts = _random_sequence(model.observation_space, steps=60, batch=3)
    _compare_batched(model, path, observations, starts)


class _BoxObsEnv(gym.Env):
    """Box observations and any action space (sb3-contrib 2.9 cannot build an LSTM policy on MultiDiscrete
    observations: nn.LSTM refuses its numpy-integer input size)."""

    observation_space = spaces.Box(-2.0, 2.0, (5,), np.float32)

    def __init__(self, action_space: spaces.Space) -> None:
        self.action_space = action_space

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, False, False, {}


@pytest.mark.parametrize(
    "env",
    [
        _BoxObsEnv(spaces.MultiDiscrete([3, 4, 2])),
        _BoxObsEnv(spaces.MultiBinary(3)),
        IdentityEnvMultiBinary(dim=3),  # MultiBinary observations too
    ],
    ids=["multidiscrete", "multibinary", "multibinary-obs"],
)
def test_multi_action_spaces(env, tmp_path) -> None:
    model = _model(env)
    path = export_onnx(model.policy, tmp_path / "actor.onnx")
    observations, starts = _random_sequence(model.observation_space, steps=30, batch=2)
    _compare_batched(model, path, observations, starts)


def test_gsde_squashed_box_actions(tmp_path) -> None:
    """gSDE with squash_output: tanh and predict's rescaling to the bounds, in the graph."""
    model = RecurrentPPO(
        "MlpLstmPolicy",
        "Pendulum-v1",
        use_sde=True,
        n_steps=16,
        batch_size=16,
        policy_kwargs={**SMALL, "squash_output": True},
        device="cpu",
    )
    with th.no_grad():
        model.policy.action_net.weight.mul_(100.0)
    path = export_onnx(model, tmp_path / "actor.onnx")
    observations, starts = _random_sequence(model.observation_space, steps=30, batch=3)
    _compare_batched(model, path, observations, starts)


def test_image_observations(tmp_path) -> None:
    """CnnLstmPolicy: channel-first images (as VecTransposeImage gives the policy), /255 in the graph."""
    env = FakeImageEnv(screen_height=36, screen_width=36, n_channels=1, discrete=False)
    model = RecurrentPPO(
        "CnnLstmPolicy", env, n_steps=16, batch_size=16, policy_kwargs={"lstm_hidden_size": 16}, device="cpu"
    )
    path = export_onnx(model, tmp_path / "actor.onnx")
    observations, starts = _random_sequence(env.observation_space, steps=15, batch=2)
    _compare_batched(model, path, observations, starts, to_graph=lambda obs: np.transpose(obs, (0, 3, 1, 2)))


def test_saved_zip_and_cli(tmp_path, capsys) -> None:
    """A saved model's path (no algorithm named) and ``rirl export``, with VecNormalize's statistics."""
    venv = VecNormalize(DummyVecEnv([lambda: gym.make("CartPole-v1")]))
    model = _model(venv)
    venv.reset()
    for _ in range(20):
        venv.step(np.array([venv.action_space.sample()]))
    model.save(tmp_path / "model.zip")
    venv.save(str(tmp_path / "vecnormalize.pkl"))

    assert main([str(tmp_path / "model.zip"), "--onnx", str(tmp_path / "out" / "cartpole.onnx")]) == 0
    printed = capsys.readouterr().out
    assert "cartpole.obs_norm.npz" in printed
    observations, starts = _random_sequence(model.observation_space, steps=30, batch=2)
    _compare_batched(model, tmp_path / "out" / "cartpole.onnx", observations, starts)

    stats = np.load(tmp_path / "out" / "cartpole.obs_norm.npz")
    raw = observations[0]
    ours = np.clip(
        (raw - stats["mean"]) / np.sqrt(stats["var"] + stats["epsilon"]),
        -stats["clip_obs"],
        stats["clip_obs"],
    )
    np.testing.assert_allclose(ours, venv.normalize_obs(raw), rtol=1e-6)
    assert read_obs_normalization(tmp_path / "vecnormalize.pkl") is not None

    path = export_onnx(str(tmp_path / "model.zip"), tmp_path / "from_zip.onnx")
    _compare_batched(model, path, observations, starts)


def test_rirl_saved_zip(tmp_path) -> None:
    """An RIRL model (a RecurrentPPO subclass with a discriminator in its zip), exported from its file."""
    env = sb3_rirl.envs.make_env("RFIDStoreSmall-v0")
    model = sb3_rirl.RIRL(
        "MlpLstmPolicy", env, mu=1.0, n_steps=16, batch_size=16, policy_kwargs=SMALL, device="cpu", seed=0
    )
    model.save(tmp_path / "rirl.zip")
    path = export_onnx(tmp_path / "rirl.zip", tmp_path / "rirl.onnx")
    observations, starts = _random_sequence(model.observation_space, steps=20, batch=2)
    _compare_batched(model, path, observations, starts)


def test_refuses_what_it_cannot_export(tmp_path, capsys) -> None:
    ppo = PPO("MlpPolicy", "CartPole-v1", n_steps=16, batch_size=16, device="cpu")
    with pytest.raises(ValueError, match="recurrent"):
        export_onnx(ppo, tmp_path / "ppo.onnx")
    ppo.save(tmp_path / "ppo.zip")
    assert main([str(tmp_path / "ppo.zip"), "--onnx", str(tmp_path / "ppo.onnx")]) == 2
    assert "recurrent" in capsys.readouterr().err
    multi = RecurrentPPO("MultiInputLstmPolicy", SimpleMultiObsEnv(), n_steps=16, batch_size=16, device="cpu")
    with pytest.raises(ValueError, match="Dict observation"):
        export_onnx(multi, tmp_path / "dict.onnx")
    with pytest.raises(ValueError, match="opset"):
        export_onnx(_model("CartPole-v1"), tmp_path / "x.onnx", opset=9)
    with pytest.raises(ValueError, match="folder"):
        export_onnx(str(tmp_path), tmp_path / "x.onnx")
    assert not list(tmp_path.glob("*.onnx"))

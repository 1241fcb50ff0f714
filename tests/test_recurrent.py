"""The fast LSTM sequence path equals sb3-contrib's loop: outputs, final states, gradients, policies."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import rl_zoo3.import_envs  # noqa: F401  (registers CartPoleNoVel-v1)
import torch as th
from sb3_contrib import RecurrentPPO
from sb3_contrib.common.recurrent.policies import (
    RecurrentActorCriticCnnPolicy,
    RecurrentActorCriticPolicy,
    RecurrentMultiInputActorCriticPolicy,
)
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.utils import set_random_seed
from torch import nn

from sb3_rirl.networks.policies import (
    PAPER_POLICY_KWARGS,
    POLICY_ALIASES,
    CnnLstmPolicy,
    MlpLstmPolicy,
    MultiInputLstmPolicy,
)
from sb3_rirl.networks.recurrent import (
    MaskedRecurrentDictRolloutBuffer,
    MaskedRecurrentRolloutBuffer,
    PaddedRNNStates,
    process_sequence,
    reset_time_indices,
    use_padding_mask,
)

th.set_num_threads(1)

stock_process_sequence = RecurrentActorCriticPolicy._process_sequence
TOL = 1e-5
SMALL_POLICY = {"net_arch": {"pi": [16], "vf": [16]}, "lstm_hidden_size": 8}


def make_episode_starts(mode: str, n_seq: int, length: int, rng: np.random.Generator) -> th.Tensor:
    """Sequence-major flattened episode starts for a reset pattern."""
    starts = np.zeros((n_seq, length), dtype=np.float32)
    if mode == "first":
        starts[:, 0] = rng.random(n_seq) < 0.5
        starts[0, 0] = 1.0  # at least one, so the stock code takes its loop
    elif mode == "random":
        starts = (rng.random((n_seq, length)) < 0.3).astype(np.float32)
        starts[-1, -1] = 1.0  # at least one reset strictly inside the batch
    elif mode == "all":
        starts[:] = 1.0
    elif mode != "none":
        raise ValueError(mode)
    return th.as_tensor(starts.reshape(-1))


def run_with_grads(fn, lstm: nn.LSTM, features, states, starts, loss_weights):
    """Outputs, final states and gradients of a fixed random loss w.r.t. inputs and LSTM parameters."""
    output, (h_n, c_n) = fn(features, states, starts, lstm)
    w_out, w_h, w_c = loss_weights
    loss = (output * w_out).sum() + (h_n * w_h).sum() + (c_n * w_c).sum()
    grads = th.autograd.grad(loss, [features, *states, *lstm.parameters()])
    return [output, h_n, c_n, *grads]


@pytest.mark.parametrize("n_layers", [1, 2])
@pytest.mark.parametrize(("n_seq", "length"), [(1, 1), (1, 9), (4, 1), (3, 6), (8, 17)])
@pytest.mark.parametrize("mode", ["none", "first", "random", "all"])
def test_process_sequence_matches_sb3_contrib(n_layers: int, n_seq: int, length: int, mode: str) -> None:
    rng = np.random.default_rng(1000 * n_layers + 10 * n_seq + length)
    th.manual_seed(int(rng.integers(1 << 31)))
    in_dim, hidden = 5, 7
    lstm = nn.LSTM(in_dim, hidden, num_layers=n_layers)
    features = th.randn(n_seq * length, in_dim, requires_grad=True)
    states = tuple(th.randn(n_layers, n_seq, hidden, requires_grad=True) for _ in range(2))
    starts = make_episode_starts(mode, n_seq, length, rng)
    loss_weights = (
        th.randn(n_seq * length, hidden),
        th.randn(n_layers, n_seq, hidden),
        th.randn(n_layers, n_seq, hidden),
    )

    expected = run_with_grads(stock_process_sequence, lstm, features, states, starts, loss_weights)
    actual = run_with_grads(process_sequence, lstm, features, states, starts, loss_weights)

    names = ["output", "h_n", "c_n", "d_features", "d_h0", "d_c0"] + [
        f"d_{n}" for n, _ in lstm.named_parameters()
    ]
    for name, a, e in zip(names, actual, expected, strict=True):
        assert a.shape == e.shape, name
        th.testing.assert_close(a, e, atol=TOL, rtol=TOL, msg=f"{name} differs ({mode})")


def count_lstm_calls(lstm: nn.LSTM) -> list[int]:
    calls: list[int] = []
    lstm.register_forward_hook(lambda module, args, output: calls.append(args[0].shape[0]))
    return calls


@pytest.mark.parametrize("mode", ["none", "first"])
def test_one_lstm_call_when_resets_only_at_sequence_starts(mode: str) -> None:
    n_seq, length = 6, 32
    lstm = nn.LSTM(3, 4)
    calls = count_lstm_calls(lstm)
    starts = make_episode_starts(mode, n_seq, length, np.random.default_rng(0))
    states = (th.zeros(1, n_seq, 4), th.zeros(1, n_seq, 4))
    process_sequence(th.randn(n_seq * length, 3), states, starts, lstm)
    assert calls == [length]


def test_segmented_path_calls_once_per_stretch_between_reset_times() -> None:
    n_seq, length = 3, 20
    starts = th.zeros(n_seq, length)
    starts[0, 5] = starts[2, 5] = starts[1, 12] = starts[2, 0] = 1.0
    lstm = nn.LSTM(3, 4)
    calls = count_lstm_calls(lstm)
    states = (th.zeros(1, n_seq, 4), th.zeros(1, n_seq, 4))
    process_sequence(th.randn(n_seq * length, 3), states, starts.reshape(-1), lstm)
    assert reset_time_indices(starts.T) == [0, 5, 12]
    assert calls == [5, 7, 8]


def test_process_sequence_rejects_bad_input() -> None:
    states = (th.zeros(1, 3, 4), th.zeros(1, 3, 4))
    with pytest.raises(ValueError, match="not a positive multiple of n_seq=3"):
        process_sequence(th.zeros(7, 2), states, th.zeros(7), nn.LSTM(2, 4))
    with pytest.raises(ValueError, match="episode_starts has 5 elements"):
        process_sequence(th.zeros(6, 2), states, th.zeros(5), nn.LSTM(2, 4))
    with pytest.raises(ValueError, match="batch_first=True"):
        process_sequence(th.zeros(6, 2), states, th.zeros(6), nn.LSTM(2, 4, batch_first=True))


def test_policies_use_the_fast_path_and_keep_stock_defaults() -> None:
    for fast, stock in [
        (MlpLstmPolicy, RecurrentActorCriticPolicy),
        (CnnLstmPolicy, RecurrentActorCriticCnnPolicy),
        (MultiInputLstmPolicy, RecurrentMultiInputActorCriticPolicy),
    ]:
        assert issubclass(fast, stock)
        assert fast._process_sequence is process_sequence
        assert POLICY_ALIASES[fast.__name__] is fast
    env = gym.make("CartPoleNoVel-v1")
    policy = MlpLstmPolicy(env.observation_space, env.action_space, lambda _: 3e-4)
    stock = RecurrentActorCriticPolicy(env.observation_space, env.action_space, lambda _: 3e-4)
    assert {k: v.shape for k, v in policy.state_dict().items()} == {
        k: v.shape for k, v in stock.state_dict().items()
    }


def test_paper_policy_kwargs_build_the_paper_sizes() -> None:
    env = gym.make("CartPoleNoVel-v1")
    policy = MlpLstmPolicy(env.observation_space, env.action_space, lambda _: 3e-4, **PAPER_POLICY_KWARGS)
    assert policy.lstm_actor.hidden_size == policy.lstm_critic.hidden_size == 128
    for net in (policy.mlp_extractor.policy_net, policy.mlp_extractor.value_net):
        assert [m.out_features for m in net if isinstance(m, nn.Linear)] == [512, 512, 512]


@pytest.fixture(scope="module")
def trained_model() -> RecurrentPPO:
    env = make_vec_env("CartPoleNoVel-v1", n_envs=2, seed=0)
    model = RecurrentPPO(
        MlpLstmPolicy,
        env,
        n_steps=64,
        batch_size=64,
        n_epochs=2,
        policy_kwargs=SMALL_POLICY,
        seed=0,
        device="cpu",
    )
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(128)
    model.learn(128, reset_num_timesteps=False)
    assert model.num_timesteps == 256
    assert any(not th.equal(b, p) for b, p in zip(before, model.policy.parameters(), strict=True))
    return model


LSTM_LAYOUTS = [{}, {"enable_critic_lstm": False}, {"shared_lstm": True, "enable_critic_lstm": False}]


@pytest.mark.parametrize("with_mask", [False, True])
@pytest.mark.parametrize("layout", LSTM_LAYOUTS, ids=["separate", "no_critic_lstm", "shared"])
def test_evaluate_actions_matches_stock_policy_on_a_buffer_batch(
    trained_model: RecurrentPPO, with_mask: bool, layout: dict
) -> None:
    spaces_and_lr = (trained_model.observation_space, trained_model.action_space, lambda _: 3e-4)
    if layout:
        policy = MlpLstmPolicy(*spaces_and_lr, **SMALL_POLICY, **layout)
    else:
        policy = trained_model.policy
    stock = RecurrentActorCriticPolicy(*spaces_and_lr, **SMALL_POLICY, **layout)
    stock.load_state_dict(policy.state_dict())
    set_random_seed(0)  # the buffer draws its split point from the global numpy RNG
    batch = next(trained_model.rollout_buffer.get(48))
    assert batch.episode_starts.sum() > 0  # the stock policy takes its per-time-step loop
    mask = batch.mask > 1e-8
    assert not mask.all()  # some padding, so the masked path is exercised
    states = PaddedRNNStates(*batch.lstm_states, mask=mask) if with_mask else batch.lstm_states
    actions = batch.actions.long().flatten()
    head_rows: list[int] = []
    hook = policy.mlp_extractor.policy_net.register_forward_hook(
        lambda module, args, output: head_rows.append(args[0].shape[0])
    )
    results = []
    for pol, pol_states in ((policy, states), (stock, batch.lstm_states)):
        values, log_prob, entropy = pol.evaluate_actions(
            batch.observations, actions, pol_states, batch.episode_starts
        )
        values, log_prob, entropy = values.flatten()[mask], log_prob[mask], entropy[mask]
        loss = (values**2).mean() + log_prob.mean() - 0.1 * entropy.mean()  # a PPO-like masked loss
        grads = th.autograd.grad(loss, list(pol.parameters()), allow_unused=True)
        results.append([values, log_prob, entropy] + [g for g in grads if g is not None])
    hook.remove()
    assert head_rows == [int(mask.sum()) if with_mask else mask.numel()]  # padded steps skipped or not
    for a, e in zip(*results, strict=True):
        th.testing.assert_close(a, e, atol=TOL, rtol=TOL)


def test_masked_buffer_yields_the_stock_minibatches_with_the_mask_attached(
    trained_model: RecurrentPPO,
) -> None:
    stock_buffer = trained_model.rollout_buffer
    masked = MaskedRecurrentRolloutBuffer.__new__(MaskedRecurrentRolloutBuffer)
    masked.__dict__.update(stock_buffer.__dict__)  # same (already flattened) data
    set_random_seed(3)
    expected = list(stock_buffer.get(40))
    set_random_seed(3)
    actual = list(masked.get(40))
    assert len(actual) == len(expected) > 1
    for a, e in zip(actual, expected, strict=True):
        assert isinstance(a.lstm_states, PaddedRNNStates)
        th.testing.assert_close(a.lstm_states.mask, e.mask > 1e-8)
        for field in (
            "observations",
            "actions",
            "old_values",
            "advantages",
            "returns",
            "episode_starts",
            "mask",
        ):
            assert th.equal(getattr(a, field), getattr(e, field)), field
        for ours, theirs in zip(
            (*a.lstm_states.pi, *a.lstm_states.vf), (*e.lstm_states.pi, *e.lstm_states.vf), strict=True
        ):
            assert th.equal(ours, theirs)


@pytest.mark.parametrize("env_id", ["CartPoleNoVel-v1", "PendulumNoVel-v1"])
def test_training_with_fast_policy_and_padding_mask_matches_stock_recurrent_ppo(env_id: str) -> None:
    initial, trained = [], []
    for policy_class, masked in [(RecurrentActorCriticPolicy, False), (MlpLstmPolicy, True)]:
        env = make_vec_env(env_id, n_envs=2, seed=0)
        model = RecurrentPPO(
            policy_class, env, n_steps=64, batch_size=48, n_epochs=2, policy_kwargs=SMALL_POLICY, seed=0
        )
        if masked:
            use_padding_mask(model)
            assert isinstance(model.rollout_buffer, MaskedRecurrentRolloutBuffer)
        initial.append(th.nn.utils.parameters_to_vector(model.policy.parameters()).detach().clone())
        model.learn(256)
        trained.append(th.nn.utils.parameters_to_vector(model.policy.parameters()).detach())
    assert th.equal(initial[0], initial[1])
    assert (trained[0] - initial[0]).abs().max() > 1e-3  # training moved the weights
    th.testing.assert_close(trained[1], trained[0], atol=1e-5, rtol=1e-5)


def test_use_padding_mask_picks_the_dict_buffer_and_rejects_other_buffers(cartpole_dict_env) -> None:
    env = make_vec_env(lambda: gym.wrappers.FlattenObservation(gym.make("CartPole-v1")), n_envs=1)
    dict_env = cartpole_dict_env
    model = RecurrentPPO(
        MultiInputLstmPolicy, dict_env, n_steps=16, batch_size=16, policy_kwargs=SMALL_POLICY
    )
    use_padding_mask(model)
    assert isinstance(model.rollout_buffer, MaskedRecurrentDictRolloutBuffer)
    model.learn(32)  # masked training on Dict observations runs
    ppo = RecurrentPPO(MlpLstmPolicy, env, n_steps=16, policy_kwargs=SMALL_POLICY)
    ppo.rollout_buffer = object()
    with pytest.raises(TypeError, match="needs a recurrent rollout buffer, got object"):
        use_padding_mask(ppo)


def test_save_load_round_trip_keeps_predictions(trained_model: RecurrentPPO, tmp_path) -> None:
    path = tmp_path / "fast_lstm.zip"
    trained_model.save(path)
    loaded = RecurrentPPO.load(path, device="cpu")
    assert type(loaded.policy) is MlpLstmPolicy
    obs = np.random.default_rng(0).standard_normal((2, 4)).astype(np.float32)
    starts = np.array([True, False])
    state_a = state_b = None
    for _ in range(5):
        act_a, state_a = trained_model.predict(obs, state=state_a, episode_start=starts, deterministic=True)
        act_b, state_b = loaded.predict(obs, state=state_b, episode_start=starts, deterministic=True)
        np.testing.assert_array_equal(act_a, act_b)
        np.testing.assert_array_equal(state_a[0], state_b[0])
        np.testing.assert_array_equal(state_a[1], state_b[1])
        starts = np.array([False, True])

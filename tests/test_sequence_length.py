"""``sequence_length`` (truncated BPTT): sequences cut every L steps, each from its stored LSTM state."""

from __future__ import annotations

import numpy as np
import pytest
import rl_zoo3.import_envs  # noqa: F401  (registers CartPoleNoVel-v1)
import torch as th
from sb3_contrib import RecurrentPPO as ContribRecurrentPPO
from sb3_contrib.common.recurrent.buffers import RecurrentRolloutBuffer
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.utils import set_random_seed

from sb3_rirl.algos import ALGOS
from sb3_rirl.networks.policies import MlpLstmPolicy, MultiInputLstmPolicy
from sb3_rirl.networks.recurrent import (
    MaskedRecurrentRolloutBuffer,
    PaddedRNNStates,
    SequenceRecurrentDictRolloutBuffer,
    SequenceRecurrentRolloutBuffer,
    use_padding_mask,
    use_sequence_length,
)
from sb3_rirl.recurrent_ppo import RecurrentPPO
from sb3_rirl.rirl import RIRL

th.set_num_threads(1)

SMALL_POLICY = {"net_arch": {"pi": [16], "vf": [16]}, "lstm_hidden_size": 8}
N_STEPS = 64


def make_model(
    sequence_length: int | None = None,
    algo: type = RecurrentPPO,
    policy_kwargs: dict = SMALL_POLICY,
    **kwargs,
) -> RecurrentPPO:
    """The test model; ``algo=ContribRecurrentPPO`` builds sb3-contrib's class (which has no option)."""
    if algo is RecurrentPPO:
        kwargs["sequence_length"] = sequence_length
    env = make_vec_env("CartPoleNoVel-v1", n_envs=2, seed=0)
    return algo(
        MlpLstmPolicy,
        env,
        n_steps=N_STEPS,
        batch_size=48,
        n_epochs=2,
        policy_kwargs=policy_kwargs,
        seed=0,
        device="cpu",
        **kwargs,
    )


def collected(model: RecurrentPPO) -> RecurrentPPO:
    """``model`` with one rollout in its buffer and no update since (the buffer's states are the policy's)."""
    _, callback = model._setup_learn(N_STEPS * model.n_envs, callback=None)
    assert model.collect_rollouts(model.env, callback, model.rollout_buffer, N_STEPS)
    return model


def real_lengths(batch) -> list[int]:
    """Real (unpadded) steps of each sequence of a minibatch."""
    n_seq = batch.lstm_states.pi[0].shape[1]
    return (batch.mask.reshape(n_seq, -1) > 1e-8).sum(dim=1).tolist()


@pytest.mark.parametrize("length", [1, 5, 16])
def test_sequences_are_cut_every_l_steps_and_start_from_the_stored_states(length: int) -> None:
    model = collected(make_model(length))
    assert isinstance(model.rollout_buffer, SequenceRecurrentRolloutBuffer)
    assert model.rollout_buffer.episode_starts.sum() > 1  # episodes end inside the rollout too
    set_random_seed(1)
    batches = list(model.rollout_buffer.get(48))
    assert sum(sum(real_lengths(b)) for b in batches) == N_STEPS * 2  # every step, once
    for batch in batches:
        lengths = real_lengths(batch)
        assert max(lengths) <= length
        # each piece starts from its stored state: the untrained-since policy gives the collected log-probs
        _, log_prob, _ = model.policy.evaluate_actions(
            batch.observations, batch.actions.long().flatten(), batch.lstm_states, batch.episode_starts
        )
        real = batch.mask > 1e-8
        th.testing.assert_close(log_prob[real], batch.old_log_prob[real], atol=1e-5, rtol=1e-5)
    # the cuts: each env's steps 0, L, 2L, ... and the episode starts (the buffer is flattened env-major now)
    buffer = model.rollout_buffer
    env_change = np.zeros((2 * N_STEPS, 1))
    env_change[::N_STEPS] = 1.0
    buffer._get_samples(np.arange(2 * N_STEPS), env_change)
    grid = {env * N_STEPS + t for env in range(2) for t in range(0, N_STEPS, length)}
    assert set(buffer.seq_start_indices.tolist()) == grid | set(
        np.flatnonzero(buffer.episode_starts).tolist()
    )
    if length < N_STEPS:
        model.rollout_buffer.sequence_length = None  # sb3-contrib's _get_samples on the same data
        set_random_seed(1)
        stock = list(model.rollout_buffer.get(48))
        assert sum(len(real_lengths(b)) for b in batches) > sum(len(real_lengths(b)) for b in stock)


@pytest.mark.parametrize(
    "layout",
    [{"enable_critic_lstm": False}, {"shared_lstm": True, "enable_critic_lstm": False}],
    ids=["no_critic_lstm", "shared"],
)
def test_the_cheaper_lstm_layouts_start_each_piece_from_its_stored_state(layout: dict) -> None:
    # docs/performance.md's faster policies: one LSTM (shared, or the actor's only) with sequence_length
    model = collected(make_model(5, policy_kwargs={**SMALL_POLICY, **layout}))
    assert model.policy.lstm_critic is None and model.policy.shared_lstm == layout.get("shared_lstm", False)
    set_random_seed(1)
    for batch in model.rollout_buffer.get(48):
        assert max(real_lengths(batch)) <= 5
        values, log_prob, _ = model.policy.evaluate_actions(
            batch.observations, batch.actions.long().flatten(), batch.lstm_states, batch.episode_starts
        )
        real = batch.mask > 1e-8
        th.testing.assert_close(log_prob[real], batch.old_log_prob[real], atol=1e-5, rtol=1e-5)
        th.testing.assert_close(values.flatten()[real], batch.old_values[real], atol=1e-5, rtol=1e-5)


def test_a_length_of_n_steps_or_more_gives_sb3_contrib_s_minibatches() -> None:
    model = collected(make_model(N_STEPS))
    buffer = model.rollout_buffer
    for length in (N_STEPS, 10 * N_STEPS):
        buffer.sequence_length = length
        set_random_seed(3)
        ours = list(buffer.get(40))
        buffer.sequence_length = None  # sb3-contrib's _get_samples on the same data
        set_random_seed(3)
        theirs = list(buffer.get(40))
        for a, e in zip(ours, theirs, strict=True):
            for field in ("observations", "actions", "advantages", "episode_starts", "mask"):
                assert th.equal(getattr(a, field), getattr(e, field)), field
            assert all(th.equal(x, y) for x, y in zip(a.lstm_states.pi, e.lstm_states.pi, strict=True))


def test_training_without_the_option_or_with_a_long_one_is_sb3_contrib_s_exactly() -> None:
    params = []
    for build in (
        lambda: make_model(algo=ContribRecurrentPPO),
        lambda: make_model(None),
        lambda: make_model(N_STEPS),
        lambda: make_model(8),
    ):
        model = build()  # built and trained one at a time: the seed also sets the global RNGs
        model.learn(2 * N_STEPS * 2)
        params.append(th.nn.utils.parameters_to_vector(model.policy.parameters()).detach())
    assert th.equal(params[0], params[1])
    assert th.equal(params[0], params[2])
    assert not th.allclose(params[0], params[3])  # truncation changes the gradients


def test_save_load_keeps_the_option_and_old_models_load_without_it(tmp_path) -> None:
    model = make_model(8)
    model.learn(N_STEPS * 2)
    model.save(tmp_path / "short.zip")
    loaded = RecurrentPPO.load(tmp_path / "short.zip", env=make_vec_env("CartPoleNoVel-v1", n_envs=2))
    assert loaded.sequence_length == 8
    assert isinstance(loaded.rollout_buffer, SequenceRecurrentRolloutBuffer)
    assert loaded.rollout_buffer.sequence_length == 8
    stock = ContribRecurrentPPO(MlpLstmPolicy, make_vec_env("CartPoleNoVel-v1", n_envs=2), n_steps=16)
    stock.save(tmp_path / "stock.zip")
    old = RecurrentPPO.load(tmp_path / "stock.zip")
    assert old.sequence_length is None
    assert type(old.rollout_buffer) is RecurrentRolloutBuffer


def test_padding_mask_and_sequence_length_combine_in_either_order() -> None:
    first = make_model(5)
    use_padding_mask(first)
    second = make_model(None)
    use_padding_mask(second)
    use_sequence_length(second, 5)
    for model in (collected(first), collected(second)):
        assert isinstance(model.rollout_buffer, MaskedRecurrentRolloutBuffer)
        assert model.rollout_buffer.sequence_length == 5
        batch = next(model.rollout_buffer.get(48))
        assert isinstance(batch.lstm_states, PaddedRNNStates)
        assert max(real_lengths(batch)) <= 5
    use_sequence_length(second, None)
    assert second.rollout_buffer.sequence_length is None and second.rollout_buffer.padding_mask


def test_dict_observations_get_the_dict_buffer(cartpole_dict_env) -> None:
    model = RecurrentPPO(
        MultiInputLstmPolicy,
        cartpole_dict_env,
        n_steps=16,
        batch_size=16,
        policy_kwargs=SMALL_POLICY,
        sequence_length=4,
    )
    assert isinstance(model.rollout_buffer, SequenceRecurrentDictRolloutBuffer)
    model.learn(32)  # collects and trains on Dict observations
    lengths = real_lengths(next(model.rollout_buffer.get(16)))
    assert sum(lengths) == 16 and max(lengths) <= 4


@pytest.mark.parametrize(
    ("value", "message"),
    [
        (0, "sequence_length must be >= 1, got 0"),
        (-3, "sequence_length must be >= 1, got -3"),
        (2.5, "sequence_length must be a positive int or None, got 2.5"),
        (True, "sequence_length must be a positive int or None, got True"),
        ("32", "sequence_length must be a positive int or None, got '32'"),
    ],
)
def test_bad_sequence_lengths_are_refused_by_name(value, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        make_model(value)


def test_rirl_and_the_zoo_s_ppo_lstm_take_the_option() -> None:
    assert issubclass(RIRL, RecurrentPPO) and ALGOS["ppo_lstm"] is RecurrentPPO
    model = RIRL(
        "MlpLstmPolicy",
        make_vec_env("CartPoleNoVel-v1", n_envs=2, seed=0),
        n_steps=16,
        batch_size=16,
        policy_kwargs=SMALL_POLICY,
        sequence_length=4,
        demonstrations=None,
    )
    assert model.sequence_length == 4
    assert isinstance(model.rollout_buffer, SequenceRecurrentRolloutBuffer)
    assert model.rollout_buffer.sequence_length == 4

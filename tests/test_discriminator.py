"""RecurrentDiscriminator / MlpDiscriminator: input encoding, sequence semantics, learning a toy task."""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from sb3_rirl.networks.discriminator import (
    MlpDiscriminator,
    RecurrentDiscriminator,
    check_discriminator_spaces,
)

OBS = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)


def test_box_actions_are_clipped_to_bounds():
    act_space = spaces.Box(np.array([-1.0, 0.0], np.float32), np.array([1.0, 2.0], np.float32))
    d = MlpDiscriminator(OBS, act_space)
    feats = d.action_features(th.tensor([[5.0, -3.0], [0.5, 1.5]]), (2,))
    assert th.equal(feats, th.tensor([[1.0, 0.0], [0.5, 1.5]]))


def test_discrete_and_multidiscrete_actions_are_one_hot():
    d = MlpDiscriminator(OBS, spaces.Discrete(3))
    assert th.equal(
        d.action_features(th.tensor([[2.0], [0.0]]), (2,)), th.tensor([[0, 0, 1], [1, 0, 0]]).float()
    )
    md = MlpDiscriminator(OBS, spaces.MultiDiscrete([2, 3]))
    out = md.action_features(th.tensor([[1, 2], [0, 0]]), (2,))
    assert th.equal(out, th.tensor([[0, 1, 0, 0, 1], [1, 0, 1, 0, 0]]).float())
    assert md.input_dim == 3 + 5


def test_dict_observations_are_flattened_per_key_in_space_order():
    obs_space = spaces.Dict({"a": spaces.Box(-1, 1, (2,)), "b": spaces.Discrete(3)})
    d = RecurrentDiscriminator(obs_space, spaces.Discrete(2), lstm_hidden_size=4, net_arch=[4])
    obs = {"a": th.tensor([[[0.1, 0.2]]]), "b": th.tensor([[2]])}
    feats = d.features(obs, th.tensor([[[1]]]), (1, 1))
    assert feats.shape == (1, 1, 2 + 3 + 2)
    assert th.allclose(feats[0, 0], th.tensor([0.1, 0.2, 0, 0, 1, 0, 1]))


@pytest.mark.parametrize(
    ("obs_space", "act_space", "match"),
    [
        (spaces.Tuple([OBS, OBS]), spaces.Discrete(2), "Tuple observations"),
        (spaces.Dict({"x": spaces.Dict({"y": OBS})}), spaces.Discrete(2), "key 'x'"),
        (OBS, spaces.Tuple([spaces.Discrete(2)]), "Tuple actions"),
    ],
)
def test_unsupported_spaces_fail_clearly(obs_space, act_space, match):
    with pytest.raises(ValueError, match=match):
        check_discriminator_spaces(obs_space, act_space)
    with pytest.raises(ValueError, match=match):
        RecurrentDiscriminator(obs_space, act_space)


@pytest.mark.parametrize("skip", [False, True])
def test_sequence_logits_equal_windows_when_no_reset_and_reset_restarts_memory(skip):
    th.manual_seed(0)
    d = RecurrentDiscriminator(
        OBS, spaces.Discrete(2), lstm_hidden_size=5, net_arch=[6], skip_connection=skip
    )
    feats = th.randn(2, 7, d.input_dim)
    windows = d.window_logits(feats)
    flat, _ = d.sequence_logits(feats.reshape(14, -1), th.zeros(14), d.initial_state(2))
    assert th.allclose(flat.reshape(2, 7), windows, atol=1e-6)
    # a reset at step 3 of sequence 0: from there on, the logits are those of a fresh window
    starts = th.zeros(2, 7)
    starts[0, 3] = 1.0
    flat, _ = d.sequence_logits(feats.reshape(14, -1), starts.reshape(-1), d.initial_state(2))
    assert th.allclose(flat.reshape(2, 7)[0, 3:], d.window_logits(feats[:1, 3:])[0], atol=1e-6)
    assert th.allclose(flat.reshape(2, 7)[1], windows[1], atol=1e-6)


@pytest.mark.parametrize("skip", [False, True])
def test_skip_connection_gives_the_head_the_step_past_the_lstm(skip):
    """With the LSTM silenced (zero weights: its output is 0), D without the skip connection scores every step
    alike; with it, D scores each step from that step's own features, whatever came before."""
    th.manual_seed(0)
    d = RecurrentDiscriminator(
        OBS, spaces.Discrete(2), lstm_hidden_size=5, net_arch=[6], skip_connection=skip
    )
    assert d.head[0].in_features == 5 + (d.input_dim if skip else 0)
    with th.no_grad():
        for p in d.lstm.parameters():
            p.zero_()
        feats = th.randn(3, 4, d.input_dim)
        logits = d.window_logits(feats)
        if not skip:
            assert th.allclose(logits, logits[0, 0].expand_as(logits))
            return
        step_alone = d.window_logits(feats.reshape(12, 1, -1)).reshape(3, 4)  # each step a window of its own
        assert th.allclose(logits, step_alone, atol=1e-6)
        assert logits.std() > 0
        flat, _ = d.sequence_logits(feats.reshape(12, -1), th.zeros(12), d.initial_state(3))
        assert th.allclose(flat.reshape(3, 4), logits, atol=1e-6)


@pytest.mark.parametrize("skip", [False, True])
def test_lstm_over_observations_only_forgets_past_actions_not_past_observations(skip):
    """``lstm_actions=False``: the LSTM runs over the observation features, the step's action joins at the head:
    a past action changes nothing later, a past observation and the step's own action do."""
    th.manual_seed(0)
    act = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
    d = RecurrentDiscriminator(
        OBS, act, lstm_hidden_size=5, net_arch=[6], skip_connection=skip, lstm_actions=False
    )
    assert d.lstm.input_size == 3 and d.head[0].in_features == 5 + (5 if skip else 2)
    obs, actions = th.rand(2, 6, 3), th.rand(2, 6, 2) * 2 - 1
    with th.no_grad():
        base = d.window_logits(d.features(obs, actions, (2, 6)))
        past_action = actions.clone()
        past_action[:, 2] = -past_action[:, 2]
        changed = d.window_logits(d.features(obs, past_action, (2, 6)))
        assert th.equal(changed[:, 3:], base[:, 3:]) and not th.allclose(changed[:, 2], base[:, 2])
        past_obs = obs.clone()
        past_obs[:, 2] += 0.5
        assert not th.allclose(d.window_logits(d.features(past_obs, actions, (2, 6)))[:, 3:], base[:, 3:])
        flat, _ = d.sequence_logits(
            d.features(obs, actions, (2, 6)).reshape(12, -1), th.zeros(12), d.initial_state(2)
        )
        assert th.allclose(flat.reshape(2, 6), base, atol=1e-6)
    paper = RecurrentDiscriminator(OBS, act, lstm_hidden_size=5, net_arch=[6])
    assert paper.lstm.input_size == 5 and paper.head[0].in_features == 5


@pytest.mark.parametrize("cls", [MlpDiscriminator, RecurrentDiscriminator])
def test_discriminator_separates_expert_from_random_data(cls):
    """Toy set: expert obs near +0.5 with action 1, 'policy' uniform obs with random actions."""
    th.manual_seed(0)
    rng = np.random.default_rng(0)
    kwargs = {"net_arch": [16]} | ({"lstm_hidden_size": 8} if cls is RecurrentDiscriminator else {})
    d = cls(OBS, spaces.Discrete(2), **kwargs)
    opt = th.optim.Adam(d.parameters(), lr=1e-2)

    def batch(expert: bool) -> th.Tensor:
        if expert:
            obs = 0.5 + 0.1 * rng.standard_normal((32, 4, 3))
            act = np.ones((32, 4, 1))
        else:
            obs = rng.uniform(-1, 1, (32, 4, 3))
            act = rng.integers(0, 2, (32, 4, 1))
        return d.features(th.as_tensor(obs, dtype=th.float32), th.as_tensor(act), (32, 4))

    bce = th.nn.functional.binary_cross_entropy_with_logits
    for _ in range(300):
        le, lp = d.window_logits(batch(True)), d.window_logits(batch(False))
        loss = bce(le, th.ones_like(le)) + bce(lp, th.zeros_like(lp))
        opt.zero_grad()
        loss.backward()
        opt.step()
    with th.no_grad():
        expert_acc = (d.window_logits(batch(True)) > 0).float().mean().item()
        policy_acc = (d.window_logits(batch(False)) < 0).float().mean().item()
    assert expert_acc > 0.95 and policy_acc > 0.9, (expert_acc, policy_acc)


@pytest.mark.parametrize("cls", [MlpDiscriminator, RecurrentDiscriminator])
def test_observation_slice_hides_the_other_features_from_d(cls):
    obs_space = spaces.Box(-1.0, 1.0, shape=(5,), dtype=np.float32)
    act_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
    kwargs = {"lstm_hidden_size": 4} if cls is RecurrentDiscriminator else {}
    th.manual_seed(0)
    d = cls(obs_space, act_space, net_arch=[8], observation_slice=(1, 3), **kwargs)
    assert d.input_dim == 2 + 2
    obs, act = th.rand(4, 6, 5), th.rand(4, 6, 2)
    changed = obs.clone()
    changed[..., 0], changed[..., 3:] = 9.0, -9.0  # outside [1, 3)
    with th.no_grad():
        a, b = (
            d.window_logits(d.features(obs, act, (4, 6))),
            d.window_logits(d.features(changed, act, (4, 6))),
        )
    assert th.equal(a, b)
    changed[..., 2] += 1.0  # inside
    with th.no_grad():
        assert not th.equal(a, d.window_logits(d.features(changed, act, (4, 6))))


@pytest.mark.parametrize("bad", [(3, 3), (-1, 2), (0, 6), (0,), "0:3", (0.0, 2)])
def test_a_bad_observation_slice_names_the_key_and_the_size(bad):
    with pytest.raises(ValueError, match=r"observation_slice.*<= 5 \(the flat observation size\)"):
        MlpDiscriminator(spaces.Box(-1.0, 1.0, shape=(5,)), spaces.Discrete(2), observation_slice=bad)

"""The adversarial core (AdversarialMixin) through RIRL and IADRL on CartPoleNoVel: relabelling, GAE,
scoring, logging, demonstrations handling and validation."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch as th
from adversarial_fixtures import (
    TINY_MLP_D,
    TINY_MLP_POLICY,
    TINY_POLICY,
    TINY_RECURRENT_D,
    capture_logger,
    cartpole_demos,
    cartpole_env,
    make_probe,
)
from stable_baselines3.common.vec_env import VecNormalize

from sb3_rirl.demos.windows import sample_windows
from sb3_rirl.gail import GAIL
from sb3_rirl.gail_recurrent import REWARD_FORMS, STATE_INTERVAL, imitation_reward, relabel_rewards
from sb3_rirl.iadrl import IADRL
from sb3_rirl.networks.discriminator import MlpDiscriminator, RecurrentDiscriminator
from sb3_rirl.rirl import RIRL

N_STEPS = 16


@pytest.fixture(scope="module")
def demos():
    return cartpole_demos()


def tiny_rirl(env, demos, cls=RIRL, **kwargs):
    kwargs.setdefault("discriminator_kwargs", dict(TINY_RECURRENT_D))
    return cls(
        "MlpLstmPolicy", env, demonstrations=demos, n_steps=N_STEPS, batch_size=16, n_epochs=1,
        policy_kwargs=TINY_POLICY, seed=0, **kwargs,
    )  # fmt: skip


def gae(rewards, values, starts, last_values, last_dones, gamma, lam):
    """Independent float64 GAE (Schulman et al. 2016) over (T, n_envs) arrays."""
    n_steps = rewards.shape[0]
    adv = np.zeros_like(rewards, dtype=np.float64)
    running = np.zeros(rewards.shape[1])
    for t in reversed(range(n_steps)):
        nonterminal = 1.0 - (last_dones if t == n_steps - 1 else starts[t + 1])
        next_value = last_values if t == n_steps - 1 else values[t + 1]
        delta = rewards[t] + gamma * next_value * nonterminal - values[t]
        running = delta + gamma * lam * nonterminal * running
        adv[t] = running
    return adv, adv + values


# ---------------------------------------------------------------------------------------- reward maths
def test_reward_forms_are_the_documented_functions_of_d():
    logits = np.array([-30.0, -1.0, 0.0, 2.0, 30.0])
    d = 1.0 / (1.0 + np.exp(-logits))
    with np.errstate(divide="ignore"):
        assert np.allclose(REWARD_FORMS["log_d"](logits), np.log(d), atol=1e-6)
        assert np.allclose(REWARD_FORMS["neg_log_1m_d"](logits)[:-1], -np.log(1 - d)[:-1], atol=1e-6)
    assert np.allclose(REWARD_FORMS["logit"](logits)[1:-1], np.log(d[1:-1]) - np.log(1 - d[1:-1]), atol=1e-6)
    assert np.all(np.isfinite(REWARD_FORMS["log_d"](np.array([-1e4]))))


def test_imitation_reward_clips_and_normalises():
    from stable_baselines3.common.running_mean_std import RunningMeanStd

    logits = np.linspace(-20, 5, 50)
    clipped = imitation_reward(logits, "log_d", clip=3.0)
    assert clipped.min() == pytest.approx(-3.0) and clipped.max() <= 0
    rms = RunningMeanStd(shape=())
    normed = imitation_reward(logits, "log_d", clip=None, running_stats=rms)
    assert abs(normed.mean()) < 1e-3 and normed.std() == pytest.approx(1.0, rel=1e-3)


def test_relabel_rewards_formula_and_exact_identity_at_mu_one():
    rng = np.random.default_rng(0)
    env_r = rng.standard_normal((5, 3)).astype(np.float32)
    bootstrap = np.zeros_like(env_r)
    bootstrap[2, 1] = 0.987654321
    r_im = rng.standard_normal((5, 3)).astype(np.float32)
    rewards = env_r + bootstrap
    original = rewards.copy()
    relabel_rewards(rewards, env_r, r_im, mu=0.3)
    assert np.allclose(rewards, 0.3 * env_r + 0.7 * r_im + bootstrap, atol=1e-6)
    same = original.copy()
    relabel_rewards(same, env_r, r_im, mu=1.0)
    assert np.array_equal(same, original)


# ---------------------------------------------------------------------------------------- relabelling
def test_bootstrap_preserved_on_truncated_steps_and_gae_recomputed(demos):
    env = cartpole_env(n_envs=2, max_episode_steps=7)
    model = tiny_rirl(
        env, demos, cls=make_probe(RIRL), mu=0.25, reward_form="logit", imitation_reward_clip=None
    )
    model.learn(2 * 2 * N_STEPS)
    for rec in model.records:
        bootstrap = rec["before"] - rec["env"]
        assert rec["truncated"].any(), "the time limit must truncate some episodes"
        assert np.all(bootstrap[~rec["truncated"]] == 0.0)
        assert np.all(bootstrap[rec["truncated"]] != 0.0)
        expected = 0.25 * rec["env"] + 0.75 * rec["logits"] + bootstrap
        assert np.allclose(rec["after"], expected, atol=1e-5)
        args = (
            rec["values"],
            rec["episode_starts"],
            rec["last_values"],
            rec["last_dones"],
            model.gamma,
            model.gae_lambda,
        )
        # the recomputed last values are those SB3 used for its own GAE ...
        adv_before, _ = gae(rec["before"], *args)
        assert np.allclose(rec["advantages_before"], adv_before, atol=1e-5)
        # ... and the new advantages/returns are GAE on the new rewards
        adv, ret = gae(rec["after"], *args)
        assert np.allclose(rec["advantages"], adv, atol=1e-5)
        assert np.allclose(rec["returns"], ret, atol=1e-5)


def _recurrent_d(cls, discriminator_class):
    """Whether ``cls`` built with ``discriminator_class`` ("lstm", "mlp" or None: its own) has an LSTM D."""
    return {None: cls is RIRL, "lstm": True, "mlp": False}[discriminator_class]


def _scored_rollouts(cls, demos, discriminator_class=None, **disc):
    """3 rollouts of 3 envs with short episodes through an untrained D: its discriminator, the rollouts'
    (obs, actions, episode starts) and the logits it scored them with. ``disc``: the recurrent D's keys."""
    env = cartpole_env(n_envs=3, max_episode_steps=9)
    recurrent = _recurrent_d(cls, discriminator_class)
    disc_kwargs = dict(TINY_RECURRENT_D, **disc) if recurrent else dict(TINY_MLP_D)
    common = dict(demonstrations=demos, n_steps=N_STEPS, batch_size=16, n_epochs=1, seed=0,
                  discriminator_kwargs=dict(disc_kwargs, n_updates=0), discriminator_class=discriminator_class)  # fmt: skip
    if cls is RIRL:
        model = make_probe(RIRL)("MlpLstmPolicy", env, policy_kwargs=TINY_POLICY, **common)
    else:
        model = make_probe(IADRL)("MlpPolicy", env, policy_kwargs=TINY_MLP_POLICY, **common)
    model.learn(3 * 3 * N_STEPS)
    assert len(model.records) == 3
    obs = np.concatenate([r["observations"] for r in model.records])
    actions = np.concatenate([r["actions"] for r in model.records])
    starts = np.concatenate([r["episode_starts"] for r in model.records])
    offline = np.concatenate([r["logits"] for r in model.records])
    assert starts[1:].any(), "episodes must end inside the rollouts"
    return model.discriminator, obs, actions, starts, offline


def _online_logits(disc, obs, actions, starts, first=0):
    """D stepped one step at a time over ``obs[first:]`` from a zero state, reset at episode starts."""
    n_envs = actions.shape[1]
    state, out = disc.initial_state(n_envs), []
    with th.no_grad():
        for t in range(first, obs.shape[0]):
            feats = disc.features(th.as_tensor(obs[t]), th.as_tensor(actions[t]), (n_envs,))
            if disc.is_recurrent:
                n_obs = disc.input_dim - disc._action_feature_dim()
                lstm_in = feats if disc.lstm_actions else feats[:, :n_obs]
                # what the head sees of the step itself: all of it, its action (LSTM over observations) or nothing
                step_part = (
                    feats
                    if disc.skip_connection
                    else feats[:, n_obs:]
                    if not disc.lstm_actions
                    else feats[:, :0]
                )
                keep = (1.0 - th.as_tensor(starts[t] if t > first else 1.0, dtype=th.float32)) * th.ones(
                    n_envs
                )
                out_t, state = disc.lstm(
                    lstm_in[None], (state[0] * keep.view(1, -1, 1), state[1] * keep.view(1, -1, 1))
                )
                head_in = th.cat([out_t[0], step_part], -1)
                out.append(disc.head(head_in).squeeze(-1).numpy())
            else:
                out.append(disc.head(feats).squeeze(-1).numpy())
    return np.stack(out)


@pytest.mark.parametrize(
    "cls, discriminator_class", [(RIRL, None), (IADRL, None), (RIRL, "mlp"), (IADRL, "lstm")]
)
def test_carried_scoring_equals_stepping_d_online(demos, cls, discriminator_class):
    """Each algorithm with its own D or the other kind (``discriminator_class``) scores its rollouts as D
    stepped online would, state carried and reset at episode starts."""
    disc, obs, actions, starts, offline = _scored_rollouts(cls, demos, discriminator_class, context="carried")
    assert disc.is_recurrent == _recurrent_d(cls, discriminator_class)
    assert np.allclose(offline, _online_logits(disc, obs, actions, starts), atol=1e-5)


@pytest.mark.parametrize(
    ("stride", "skip", "lstm_actions"),
    [
        (1, False, True),
        (3, False, True),
        (6, False, True),
        (3, True, True),
        (3, False, False),
        (1, True, False),
    ],
)
def test_windowed_scoring_equals_each_step_from_its_own_window(demos, stride, skip, lstm_actions):
    """Each step scored from the window of ``window_length`` steps ending at its block's end (blocks of
    ``stride`` steps per rollout), reaching back across rollouts, reset at episode starts; also with the
    head's skip connection past the LSTM and with the LSTM over observations only."""
    length = 6
    disc, obs, actions, starts, offline = _scored_rollouts(
        RIRL, demos, context="window", window_length=length, context_stride=stride, skip_connection=skip,
        lstm_actions=lstm_actions,
    )  # fmt: skip
    assert (disc.skip_connection, disc.lstm_actions) == (skip, lstm_actions)
    expected = np.zeros_like(offline)
    for j in range(obs.shape[0]):
        rollout, k = divmod(j, N_STEPS)
        end = rollout * N_STEPS + min((k // stride + 1) * stride, N_STEPS)  # exclusive end of j's block
        first = max(0, end - length)
        window = _online_logits(disc, obs[:end], actions[:end], starts[:end], first=first)
        expected[j] = window[j - first]
    assert np.allclose(offline, expected, atol=1e-5)
    # bounded context differs from carrying the state: some step deep in an episode scores differently
    carried = _online_logits(disc, obs, actions, starts)
    assert not np.allclose(offline, carried, atol=1e-4)


def _stored_model(demos, **disc):
    """RIRL with context "stored" after 3 rollouts of 3 envs with short episodes (the buffer holds the last)."""
    kwargs = dict(TINY_RECURRENT_D, context="stored", window_length=6, **disc)
    model = tiny_rirl(cartpole_env(n_envs=3, max_episode_steps=9), demos, cls=make_probe(RIRL),
                      discriminator_kwargs=kwargs)  # fmt: skip
    model.learn(3 * 3 * N_STEPS)
    return model


def _window_logits_from_stored_states(model, key, windows, starts, obs, actions):
    """Logits of ``windows`` of (obs, actions), each from the state ``_window_states`` gives it."""
    state = model._window_states(key, windows, starts, obs, actions)
    w_obs = th.as_tensor(windows.take_obs(obs))
    features = model.discriminator.features(w_obs, th.as_tensor(windows.take(actions)), windows.mask.shape)
    with th.no_grad():
        return model.discriminator.window_logits(features, state).numpy()


@pytest.mark.parametrize("burn_in", [0, 3, 20])
def test_windows_from_stored_states_score_as_carrying_d_does(demos, burn_in):
    """With D frozen, every training window (policy and expert) starts from the state that carrying D's
    state gives its first step: the rollout's carried from the previous rollout, the expert's from its
    episode's start, whatever the burn-in and the grid of stored states."""
    model = _stored_model(demos, n_updates=0, burn_in=burn_in)
    last, length = model.records[-1], 6  # the buffer as D saw it (the last rollout)
    starts, obs, actions = last["episode_starts"], last["observations"], last["actions"]
    assert starts[1:].any() and N_STEPS > STATE_INTERVAL // 2
    windows = sample_windows(starts, 64, length, np.random.default_rng(burn_in))
    got = _window_logits_from_stored_states(model, "policy", windows, starts, obs, actions)
    expected = windows.take(last["logits"])  # D's carried scores of the rollout
    assert np.allclose(got[windows.mask], expected[windows.mask], atol=1e-5)
    # the expert's: each episode carried from its first step (3 episodes of 60 steps: several grid steps)
    e_obs, e_act = (np.array(a) for a in demos.transitions())
    carried = model.discriminator_logits(e_obs, e_act, episode_starts=demos.episode_starts, context="carried")
    windows = demos.sample_windows(64, length, np.random.default_rng(burn_in))
    assert (windows.steps[:, 0] % 60 > STATE_INTERVAL + burn_in).any()
    got = _window_logits_from_stored_states(model, "expert", windows, demos.episode_starts, e_obs, e_act)
    assert np.allclose(got[windows.mask], windows.take(carried)[windows.mask], atol=1e-5)
    # and not what a zero state gives
    zero = model.discriminator.window_logits(
        model.discriminator.features(th.as_tensor(windows.take_obs(e_obs)), th.as_tensor(windows.take(e_act)),
                                     windows.mask.shape)).detach().numpy()  # fmt: skip
    assert not np.allclose(got[windows.mask], zero[windows.mask], atol=1e-4)


def test_burn_in_refreshes_stale_stored_states_with_the_current_d(demos):
    """After D changes, a burn-in that reaches back to the episode's start gives exactly the current D's
    carried state; a short one starts from the stale stored state."""
    model = _stored_model(demos, n_updates=0, burn_in=100)  # longer than the expert's 60-step episodes
    generator = th.Generator().manual_seed(0)
    with th.no_grad():  # D changes after the states were stored, as D's updates do
        for p in model.discriminator.parameters():
            p.add_(0.3 * th.randn(p.shape, generator=generator))
    e_obs, e_act = (np.array(a) for a in demos.transitions())
    current = model.discriminator_logits(e_obs, e_act, episode_starts=demos.episode_starts, context="carried")
    windows = demos.sample_windows(64, 6, np.random.default_rng(0))
    fresh = _window_logits_from_stored_states(model, "expert", windows, demos.episode_starts, e_obs, e_act)
    mask = windows.mask
    assert np.allclose(fresh[mask], windows.take(current)[mask], atol=1e-5)
    model._disc_config = dataclasses.replace(model._disc_config, burn_in=0)
    stale = _window_logits_from_stored_states(model, "expert", windows, demos.episode_starts, e_obs, e_act)
    assert not np.allclose(stale[mask], windows.take(current)[mask], atol=1e-4)


def test_stored_context_trains_with_the_penalty_scores_as_carried_and_round_trips(demos, tmp_path):
    model = _stored_model(demos, n_updates=2, gradient_penalty=1.0, burn_in=2)
    assert (
        model.last_relabel_stats["disc/grad_penalty"] > 0 and model.last_relabel_stats["disc/n_updates"] == 2
    )
    disc, obs, actions = model.discriminator, *demos.transitions()
    n = demos.episode_slices[0].stop
    stored = model.discriminator_logits(obs[:n], actions[:n])
    assert np.array_equal(stored, model.discriminator_logits(obs[:n], actions[:n], context="carried"))
    assert not np.allclose(
        stored, model.discriminator_logits(obs[:n], actions[:n], context="window"), atol=1e-4
    )
    model.save(tmp_path / "m")
    loaded = RIRL.load(tmp_path / "m", env=cartpole_env(n_envs=3, max_episode_steps=9), demonstrations=demos)
    assert loaded._disc_config.context == "stored" and loaded._disc_config.burn_in == 2
    assert np.array_equal(stored, loaded.discriminator_logits(obs[:n], actions[:n]))
    loaded.learn(3 * N_STEPS)  # the stored states are rebuilt by the next rollout, not saved
    assert loaded._stored_states is not None and "_stored_states" in loaded._excluded_save_params()
    assert disc is model.discriminator


def test_discriminator_trains_and_logs_every_key(demos):
    model = tiny_rirl(cartpole_env(), demos, mu=0.0, reward_form="logit")
    before = [p.detach().clone() for p in model.discriminator.parameters()]
    writer = capture_logger(model)
    model.learn(2 * 2 * N_STEPS)
    assert any(not th.equal(a, b) for a, b in zip(before, model.discriminator.parameters(), strict=True))
    keys = {
        "disc/loss", "disc/expert_acc", "disc/policy_acc", "disc/expert_estimate", "disc/policy_estimate",
        "reward/env", "reward/imitation", "reward/compound", "reward/env_share", "time/disc_seconds",
    }  # fmt: skip
    last = writer.records[-1]
    assert keys <= set(last)
    assert last["disc/n_updates"] == TINY_RECURRENT_D["n_updates"]
    # rollout/ep_rew_mean stays the true env return: CartPole pays 1 per step, whatever D says
    assert last["rollout/ep_rew_mean"] == pytest.approx(last["rollout/ep_len_mean"])
    assert model.disc_seconds_total > 0


def test_input_noise_changes_d_but_not_the_policy_streams(demos):
    """Noise on D's inputs comes from D's own stream: with mu=1 the policy is the same with or without it."""
    models = [  # each built and trained in turn: the seed is set at construction
        tiny_rirl(
            cartpole_env(), demos, mu=1.0, discriminator_kwargs=dict(TINY_RECURRENT_D, input_noise=noise)
        ).learn(2 * 2 * N_STEPS)
        for noise in (0.0, 0.5)
    ]
    plain, noisy = (dict(m.policy.state_dict()) for m in models)
    assert all(th.equal(plain[k], noisy[k]) for k in plain)
    d_plain, d_noisy = (list(m.discriminator.parameters()) for m in models)
    assert any(not th.equal(a, b) for a, b in zip(d_plain, d_noisy, strict=True))
    assert models[0].last_relabel_stats["reward/env_share"] == pytest.approx(1.0)


def test_discriminator_logits_contexts_agree_on_short_sequences_and_differ_on_long(demos):
    model = tiny_rirl(cartpole_env(), demos, discriminator_kwargs=dict(TINY_RECURRENT_D, context_stride=1))
    model.learn(2 * 2 * N_STEPS)
    obs, actions = demos.transitions()
    n = demos.episode_slices[0].stop
    carried = model.discriminator_logits(obs[:n], actions[:n], context="carried")
    window = model.discriminator_logits(obs[:n], actions[:n], context="window")
    assert n > 8 and np.allclose(carried[:8], window[:8], atol=1e-6)  # within the first window: the same
    assert not np.allclose(carried[8:], window[8:], atol=1e-4)
    assert np.array_equal(model.discriminator_logits(obs[:n], actions[:n]), window)  # the model's default
    with pytest.raises(ValueError, match="context must be one of"):
        model.discriminator_logits(obs[:n], actions[:n], context="all")


def test_gradient_penalty_label_smoothing_and_accuracy_cap_run(demos):
    kwargs = dict(TINY_RECURRENT_D, gradient_penalty=10.0, label_smoothing=0.1, n_updates=3)
    model = tiny_rirl(cartpole_env(), demos, discriminator_kwargs=kwargs, normalize_imitation_reward=True)
    writer = capture_logger(model)
    model.learn(2 * N_STEPS)
    last = writer.records[-1]
    assert last["disc/grad_penalty"] > 0 and last["disc/n_updates"] == 3
    assert model._imitation_reward_rms.count > 1


@pytest.mark.parametrize("interval", [1, 3])
def test_lazy_gradient_penalty_every_kth_update_with_k_times_the_weight(demos, interval):
    kwargs = dict(TINY_RECURRENT_D, gradient_penalty=2.0, gradient_penalty_interval=interval, n_updates=2)
    model = tiny_rirl(cartpole_env(), demos, discriminator_kwargs=kwargs)
    exact_loss = model._discriminator_loss
    weights = []

    def spy(buffer, n, length, penalty_weight):
        weights.append(penalty_weight)
        return exact_loss(buffer, n, length, penalty_weight)

    model._discriminator_loss = spy
    model.learn(3 * N_STEPS * model.n_envs)  # 3 rollouts, 6 updates of D, counted across rollouts
    expected = [2.0 * interval if i % interval == 0 else 0.0 for i in range(6)]
    assert weights == expected and model.disc_updates_total == 6


@pytest.mark.parametrize("stored", [False, True])
def test_penalty_on_fewer_steps_is_the_penalty_of_a_sub_window_entered_from_its_state(demos, stored):
    """``gradient_penalty_steps=p``: the penalty of steps ``[k, k + p)`` of the interpolated windows, entered
    from the state D reaches at ``k`` (no gradient before it); ``p = window_length`` is the whole window, the
    default."""
    length, p, n = TINY_RECURRENT_D["window_length"], 3, 5
    kwargs = dict(TINY_RECURRENT_D, gradient_penalty=1.0, gradient_penalty_steps=p)
    model = tiny_rirl(cartpole_env(), demos, discriminator_kwargs=kwargs)
    model.learn(N_STEPS)
    default = tiny_rirl(cartpole_env(), demos, discriminator_kwargs=dict(TINY_RECURRENT_D))
    assert default._disc_config.gradient_penalty_steps == length  # the default: the whole window
    d, g = model.discriminator, th.Generator().manual_seed(0)
    expert, policy = (
        th.randn(n, length, d.input_dim, generator=g),
        th.randn(n, length, d.input_dim, generator=g),
    )
    mask = th.ones(n, length)
    mask[0, length - 2 :] = 0.0  # a window cut short
    hidden = d.lstm.hidden_size
    states = (
        tuple(th.randn(1, n, hidden, generator=g) for _ in range(2)),
        tuple(th.randn(1, n, hidden, generator=g) for _ in range(2)),
    ) if stored else None  # fmt: skip

    def interpolated(rng):
        """The windows and start states on the lines the penalty draws from ``rng``."""
        eps = th.as_tensor(rng.random((n, 1, 1)), dtype=th.float32)
        mixed, w = eps * expert + (1 - eps) * policy, eps.view(1, -1, 1)
        if states is None:
            return mixed, None
        return mixed, tuple(w * e + (1 - w) * q for e, q in zip(*states, strict=True))

    def by_hand(rng):
        mixed, state = interpolated(rng)
        k = int(rng.integers(0, length - p + 1))
        with th.no_grad():
            _, state = d.lstm(mixed[:, :k].transpose(0, 1), state) if k else (None, state)
        sub = mixed[:, k : k + p].detach().requires_grad_(True)
        (grad,) = th.autograd.grad((d.window_logits(sub, state) * mask[:, k : k + p]).sum(), sub)
        return ((grad.norm(dim=-1) - 1) ** 2 * mask[:, k : k + p]).sum() / mask[:, k : k + p].sum()

    rng = np.random.default_rng(7)
    model._disc_rng = np.random.default_rng(7)
    assert th.allclose(model._gradient_penalty(expert, policy, mask, states), by_hand(rng), atol=1e-6)
    assert model._disc_rng.random() == rng.random()  # the same draws: eps, then the offset
    full = dataclasses.replace(model._disc_config, gradient_penalty_steps=length)
    model._disc_config, model._disc_rng = full, np.random.default_rng(7)
    whole = model._gradient_penalty(expert, policy, mask, states)
    # the whole window, by hand
    mixed, state = interpolated(np.random.default_rng(7))
    mixed.requires_grad_(True)
    (grad,) = th.autograd.grad((d.window_logits(mixed, state) * mask).sum(), mixed)
    assert th.allclose(whole, ((grad.norm(dim=-1) - 1) ** 2 * mask).sum() / mask.sum(), atol=1e-6)
    assert not th.allclose(whole, by_hand(np.random.default_rng(7)), atol=1e-4)


def test_lazy_penalty_phase_survives_save_and_load(demos, tmp_path):
    kwargs = dict(TINY_RECURRENT_D, gradient_penalty=1.0, gradient_penalty_interval=4, n_updates=3)
    model = tiny_rirl(cartpole_env(), demos, discriminator_kwargs=kwargs)
    model.learn(N_STEPS)
    model.save(tmp_path / "m.zip")
    loaded = RIRL.load(tmp_path / "m.zip", env=cartpole_env(), demonstrations=demos)
    assert (
        loaded.disc_updates_total
        == model.disc_updates_total
        == 3 * model.num_timesteps // (N_STEPS * model.n_envs)
    )


@pytest.mark.parametrize("cls", [RecurrentDiscriminator, MlpDiscriminator])
def test_one_batch_through_d_equals_expert_and_policy_apart(cls):
    """The loss runs expert and policy windows through D together: D treats them apart."""
    env = cartpole_env()
    d = cls(env.observation_space, env.action_space, net_arch=[8])
    x = th.randn(6, 5, d.input_dim)
    with th.no_grad():
        together = d.window_logits(x)
        apart = th.cat([d.window_logits(x[:2]), d.window_logits(x[2:4]), d.window_logits(x[4:])])
    assert together.shape == (6, 5) and th.allclose(together, apart, atol=1e-6)


def test_accuracy_cap_stops_discriminator_updates(demos):
    model = tiny_rirl(
        cartpole_env(), demos, discriminator_kwargs=dict(TINY_RECURRENT_D, max_accuracy=0.9, n_updates=5)
    )
    exact_loss = model._discriminator_loss

    def perfect_accuracy(*args):
        loss, stats = exact_loss(*args)
        return loss, {**stats, "expert_acc": 1.0, "policy_acc": 0.9}

    model._discriminator_loss = perfect_accuracy
    params = [p.detach().clone() for p in model.discriminator.parameters()]
    writer = capture_logger(model)
    model.learn(N_STEPS * 2)
    assert writer.records[-1]["disc/n_updates"] == 0
    assert all(th.equal(a, b) for a, b in zip(params, model.discriminator.parameters(), strict=True))


def test_expert_observations_normalised_with_the_vecnormalize_stats(demos):
    env = VecNormalize(cartpole_env(), norm_obs=True, norm_reward=False)
    model = tiny_rirl(env, demos)
    model.learn(2 * N_STEPS)
    assert not np.allclose(env.obs_rms.mean, 0.0)
    state = model._disc_rng.bit_generator.state
    obs, _, _, _ = model._expert_windows(5, 4)
    model._disc_rng.bit_generator.state = state
    raw, _, _ = demos.windows(5, 4, model._disc_rng)
    assert np.allclose(obs, env.normalize_obs(raw))


# ---------------------------------------------------------------------------------------- demonstrations
def test_missing_demonstrations_fail_at_learn_with_instructions(monkeypatch):
    from sb3_rirl import experts

    # other tests (zoo, `rirl demos`) register the twin-env expert of CartPoleNoVel-v1 in this process
    monkeypatch.delitem(experts._REGISTRY, "CartPoleNoVel-v1", raising=False)
    model = tiny_rirl(cartpole_env(), None)
    with pytest.raises(ValueError, match=r"needs expert demonstrations.*demonstrations="):
        model.learn(N_STEPS)


def test_incompatible_demonstrations_fail_before_training(demos):
    from stable_baselines3.common.env_util import make_vec_env

    env = make_vec_env("MountainCarNoVel-v0", n_envs=2, seed=0)
    model = tiny_rirl(env, demos)
    with pytest.raises(ValueError, match="not compatible"):
        model.learn(N_STEPS)
    assert model.num_timesteps == 0


def test_demonstrations_from_a_path(tmp_path, demos):
    path = tmp_path / "demos.npz"
    demos.save(path)
    model = tiny_rirl(cartpole_env(), str(path))
    model.learn(N_STEPS * 2)
    assert model.expert_demonstrations == demos


# ---------------------------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"mu": 1.5}, ValueError, r"mu must be a number in \[0.0, 1.0\]"),
        ({"mu": -0.1}, ValueError, "mu must be"),
        ({"mu": "half"}, ValueError, "mu must be"),
        ({"reward_form": "log"}, ValueError, "unknown reward_form 'log'"),
        ({"imitation_reward_clip": 0}, ValueError, "imitation_reward_clip must be a positive"),
        ({"normalize_imitation_reward": "yes"}, ValueError, "normalize_imitation_reward must be a bool"),
        ({"n_demo_episodes": 0}, ValueError, "n_demo_episodes must be a positive integer"),
        ({"demonstrations": 3}, TypeError, "demonstrations must be"),
        (
            {"discriminator_kwargs": {"lstm_size": 8}},
            ValueError,
            r"unknown discriminator_kwargs key\(s\) \['lstm_size'\]",
        ),
        (
            {"discriminator_kwargs": {"lstm_hidden_size": 0}},
            ValueError,
            "'lstm_hidden_size'\\] must be a positive",
        ),
        ({"discriminator_kwargs": {"batch_size": -1}}, ValueError, "'batch_size'\\] must be a positive"),
        ({"discriminator_kwargs": {"n_updates": -1}}, ValueError, "'n_updates'\\] must be an integer >= 0"),
        (
            {"discriminator_kwargs": {"window_length": 64}},
            ValueError,
            r"window_length'\] \(64\) must be <= n_steps",
        ),
        (
            {"discriminator_kwargs": {"net_arch": [8, 0]}},
            ValueError,
            "net_arch'\\] must be a list of positive",
        ),
        (
            {"discriminator_kwargs": {"learning_rate": 0.0}},
            ValueError,
            "learning_rate'\\] must be a positive finite number",
        ),
        ({"discriminator_kwargs": {"learning_rate": "exp_3"}}, ValueError, "must look like 'lin_3e-4'"),
        ({"discriminator_kwargs": {"gradient_penalty": -1.0}}, ValueError, "gradient_penalty"),
        (
            {"discriminator_kwargs": {"gradient_penalty_interval": 0}},
            ValueError,
            "gradient_penalty_interval'\\] must be a positive",
        ),
        ({"discriminator_kwargs": {"label_smoothing": 0.5}}, ValueError, "label_smoothing"),
        ({"discriminator_kwargs": {"max_accuracy": 0.2}}, ValueError, "max_accuracy"),
        ({"discriminator_kwargs": {"activation_fn": "relu"}}, ValueError, "activation_fn"),
        ({"discriminator_kwargs": [1]}, TypeError, "discriminator_kwargs must be a dict"),
        (
            {"discriminator_kwargs": {"context": "full"}},
            ValueError,
            r"'context'\] must be one of \['window', 'carried', 'stored'\]",
        ),
        (
            {"discriminator_kwargs": {"gradient_penalty_steps": 9}},
            ValueError,
            r"gradient_penalty_steps'\] \(9\) must be <= window_length \(8\)",
        ),
        (
            {"discriminator_kwargs": {"context_stride": 9}},
            ValueError,
            r"context_stride'\] \(9\) must be <= window_length",
        ),
        (
            {"discriminator_kwargs": {"context_stride": 0}},
            ValueError,
            "context_stride'\\] must be a positive",
        ),
        ({"discriminator_kwargs": {"input_noise": -0.1}}, ValueError, "input_noise"),
        (
            {"discriminator_kwargs": {"lstm_actions": 0}},
            ValueError,
            r"'lstm_actions'\] must be True or False, got 0",
        ),
        (
            {"discriminator_kwargs": {"skip_connection": "yes"}},
            ValueError,
            r"'skip_connection'\] must be True or False, got 'yes'",
        ),
        ({"discriminator_kwargs": {"burn_in": -1}}, ValueError, r"burn_in'\] must be an integer >= 0"),
    ],
)
def test_invalid_arguments_fail_at_construction(kwargs, error, match):
    kwargs.setdefault("discriminator_kwargs", dict(TINY_RECURRENT_D) | {})
    if "discriminator_kwargs" in kwargs and isinstance(kwargs["discriminator_kwargs"], dict):
        kwargs["discriminator_kwargs"] = {"window_length": 8, **kwargs["discriminator_kwargs"]}
    with pytest.raises(error, match=match):
        tiny_rirl(cartpole_env(), kwargs.pop("demonstrations", None), **kwargs)


def test_mlp_discriminator_rejects_recurrent_keys_and_gail_rejects_mu():
    env = cartpole_env()
    with pytest.raises(
        ValueError, match=r"unknown discriminator_kwargs key\(s\) \['window_length'\] for the MLP"
    ):
        IADRL("MlpPolicy", env, n_steps=N_STEPS, discriminator_kwargs={"window_length": 4})
    with pytest.raises(
        ValueError, match=r"unknown discriminator_kwargs key\(s\) \['skip_connection'\] for the MLP"
    ):
        IADRL("MlpPolicy", env, n_steps=N_STEPS, discriminator_kwargs={"skip_connection": True})
    with pytest.raises(TypeError, match="use IADRL to set mu"):
        GAIL("MlpPolicy", env, n_steps=N_STEPS, mu=0.5)
    assert GAIL("MlpPolicy", env, n_steps=N_STEPS, batch_size=16).mu == 0.0


def test_discriminator_class_option_round_trips_and_rejects_bad_values(demos, tmp_path):
    """RIRL with the memoryless D (the reference of the diagnostic): it trains, is saved with its D class
    and D's weights, and takes the MLP D's keys and defaults; bad values name the choices."""
    model = tiny_rirl(cartpole_env(), demos, discriminator_class="mlp", discriminator_kwargs=dict(TINY_MLP_D))
    assert (
        isinstance(model.discriminator, MlpDiscriminator)
        and RIRL.discriminator_class is RecurrentDiscriminator
    )
    assert model._disc_config.gradient_penalty == 0.0  # the MLP D's default, as in IADRL
    model.learn(2 * 2 * N_STEPS)
    model.save(tmp_path / "m.zip")
    loaded = RIRL.load(tmp_path / "m.zip", env=cartpole_env(), demonstrations=demos)
    assert loaded.discriminator_class is MlpDiscriminator and isinstance(
        loaded.discriminator, MlpDiscriminator
    )
    for a, b in zip(
        model.discriminator.state_dict().values(), loaded.discriminator.state_dict().values(), strict=True
    ):
        assert th.equal(a, b)
    assert isinstance(tiny_rirl(cartpole_env(), demos, discriminator_class=RecurrentDiscriminator).discriminator,
                      RecurrentDiscriminator)  # fmt: skip
    with pytest.raises(
        ValueError,
        match=r"unknown discriminator_kwargs key\(s\) \['lstm_hidden_size', 'window_length'\] for the MLP",
    ):
        tiny_rirl(cartpole_env(), demos, discriminator_class="mlp")  # TINY_RECURRENT_D's keys
    with pytest.raises(
        ValueError, match=r"unknown discriminator_class 'gru'; choose one of \['lstm', 'mlp'\]"
    ):
        tiny_rirl(cartpole_env(), demos, discriminator_class="gru")
    with pytest.raises(TypeError, match="discriminator_class must be a Discriminator subclass"):
        tiny_rirl(cartpole_env(), demos, discriminator_class=th.nn.LSTM)


def test_linear_discriminator_learning_rate_string(demos):
    model = tiny_rirl(
        cartpole_env(), demos, discriminator_kwargs=dict(TINY_RECURRENT_D, learning_rate="lin_1e-3")
    )
    writer = capture_logger(model)
    model.learn(3 * 2 * N_STEPS)
    rates = [r["disc/learning_rate"] for r in writer.records]
    assert rates[0] == pytest.approx(1e-3) and rates[-1] < rates[0]


def test_user_callbacks_lists_and_progress_bar_still_work(demos):
    from stable_baselines3.common.callbacks import BaseCallback

    class Count(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.steps = 0

        def _on_step(self) -> bool:
            self.steps += 1
            return True

    seen = []
    count = Count()
    model = tiny_rirl(cartpole_env(), demos)
    model.learn(
        2 * N_STEPS, callback=[count, lambda _locals, _globals: seen.append(1) or True], progress_bar=True
    )
    assert count.steps == N_STEPS and len(seen) == N_STEPS


def test_recording_with_the_registered_expert_leaves_global_rng_alone():
    import random

    from stable_baselines3.common.env_util import make_vec_env

    from sb3_rirl.envs import make_store_vec_env

    model = RIRL(
        "MlpLstmPolicy", make_store_vec_env("RFIDStoreSmall-v0", n_envs=2, seed=0), n_demo_episodes=1,
        n_steps=N_STEPS, policy_kwargs=TINY_POLICY, discriminator_kwargs=TINY_RECURRENT_D, seed=5,
    )  # fmt: skip
    states = (random.getstate(), np.random.get_state()[1].copy(), th.random.get_rng_state())  # noqa: NPY002
    demos = model._resolve_demonstrations()
    assert demos.n_episodes == 1 and demos.metadata["env_id"] == "RFIDStoreSmall-v0"
    assert states[0] == random.getstate()
    assert np.array_equal(states[1], np.random.get_state()[1])  # noqa: NPY002
    assert th.equal(states[2], th.random.get_rng_state())
    monitored = make_vec_env("RFIDStoreSmall-v0", n_envs=2, seed=0)  # Monitor-wrapped: its spec has a wrapper
    again = RIRL(
        "MlpLstmPolicy", monitored, n_demo_episodes=1,
        n_steps=N_STEPS, policy_kwargs=TINY_POLICY, discriminator_kwargs=TINY_RECURRENT_D, seed=5,
    )._resolve_demonstrations()  # fmt: skip
    # the recording seed is derived from the model's (metadata differ: make_vec_env adds render_mode)
    assert np.array_equal(again.observations, demos.observations) and np.array_equal(
        again.actions, demos.actions
    )


def test_observation_slice_reaches_d_and_survives_save_and_load(demos, tmp_path):
    """``discriminator_kwargs["observation_slice"]``: D is built on the sliced features, trains on them and is
    saved and loaded with them (CartPoleNoVel observes 4 values, the velocities masked: D sees the first only)."""
    kwargs = dict(TINY_RECURRENT_D, observation_slice=[0, 1], skip_connection=True)
    model = tiny_rirl(cartpole_env(), demos, discriminator_kwargs=kwargs)
    assert model.discriminator.observation_slice == (0, 1)
    assert model.discriminator.skip_connection
    assert model.discriminator.input_dim == 1 + 2  # one observation feature, Discrete(2) one-hot
    model.learn(2 * 2 * N_STEPS)
    model.save(tmp_path / "m.zip")
    loaded = RIRL.load(tmp_path / "m.zip", env=cartpole_env(), demonstrations=demos)
    assert loaded.discriminator.observation_slice == (0, 1)
    assert loaded.discriminator.skip_connection
    for a, b in zip(
        model.discriminator.state_dict().values(), loaded.discriminator.state_dict().values(), strict=True
    ):
        assert th.equal(a, b)
    with pytest.raises(
        ValueError, match=r"observation_slice.*<= 4 \(the flat observation size\), got \[0, 5\]"
    ):
        tiny_rirl(
            cartpole_env(), demos, discriminator_kwargs=dict(TINY_RECURRENT_D, observation_slice=[0, 5])
        )

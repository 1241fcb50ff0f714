"""Behaviour cloning as maximum likelihood under the policy's own distribution: sequence batches of
demonstration windows or episodes, the log-likelihood through the policy's fast sequence path, one BC
gradient step, and the warm start."""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from typing import Any, cast

import gymnasium as gym
import numpy as np
import torch as th
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.utils import obs_as_tensor

from sb3_rirl.cloning.config import WarmStartConfig
from sb3_rirl.common.utils import Observations, map_obs, masked_mean
from sb3_rirl.demos import Demonstrations
from sb3_rirl.demos.windows import sample_windows
from sb3_rirl.networks.recurrent import PaddedRNNStates

__all__ = [
    "SequenceBatch",
    "bc_gradient_step",
    "behavior_clone",
    "concat_batches",
    "demo_episodes",
    "demo_nll",
    "demo_windows",
    "discounted_returns",
    "policy_actions",
    "sequence_log_prob",
]


def discounted_returns(rewards: np.ndarray, episode_lengths: np.ndarray, gamma: float) -> np.ndarray:
    """Per step ``G_t = r_t + gamma * G_{t+1}`` within each episode (0 after its last step)."""
    out = np.zeros(len(rewards), dtype=np.float64)
    end = 0
    for length in np.asarray(episode_lengths).tolist():
        begin, end = end, end + int(length)
        running = 0.0
        for t in range(end - 1, begin - 1, -1):
            running = float(rewards[t]) + gamma * running
            out[t] = running
    return out


@dataclasses.dataclass
class SequenceBatch:
    """``n`` sequences of ``L`` steps (numpy). ``starts[:, 0]`` says whether a sequence begins an episode
    (its initial LSTM state is then zeroed); ``initial_state`` is the actor's ``(h, c)``, each
    ``(n_layers, n, H)``, or ``None`` for zeros. ``mask`` is False at padding. ``returns`` are critic targets."""

    observations: Observations
    actions: np.ndarray
    mask: np.ndarray
    starts: np.ndarray
    initial_state: tuple[np.ndarray, np.ndarray] | None = None
    returns: np.ndarray | None = None

    @property
    def n(self) -> int:
        return int(self.mask.shape[0])


def concat_batches(batches: list[SequenceBatch], state_shape: tuple[int, int] | None) -> SequenceBatch:
    """One batch of all sequences (zero states filled in where a part has none; same ``L`` required)."""
    batches = [b for b in batches if b.n > 0]
    if len(batches) == 1:
        return batches[0]

    def cat(parts: list[np.ndarray], axis: int = 0) -> np.ndarray:
        return np.concatenate(parts, axis=axis)

    observations = [b.observations for b in batches]
    obs: Observations
    if isinstance(observations[0], dict):
        obs = {k: cat([o[k] for o in observations if isinstance(o, dict)]) for k in observations[0]}
    else:
        obs = cat([o for o in observations if isinstance(o, np.ndarray)])
    state = None
    if state_shape is not None and any(b.initial_state is not None for b in batches):
        layers, hidden = state_shape

        def part(b: SequenceBatch, i: int) -> np.ndarray:
            if b.initial_state is not None:
                return b.initial_state[i]
            return np.zeros((layers, b.n, hidden), dtype=np.float32)

        state = (cat([part(b, 0) for b in batches], 1), cat([part(b, 1) for b in batches], 1))
    returns = [b.returns for b in batches if b.returns is not None]
    return SequenceBatch(
        obs,
        cat([b.actions for b in batches]),
        cat([b.mask for b in batches]),
        cat([b.starts for b in batches]),
        state,
        cat(returns) if len(returns) == len(batches) else None,
    )


def _demo_batch(
    demos: Demonstrations,
    take: Callable[[np.ndarray], np.ndarray],
    mask: np.ndarray,
    starts_episode: np.ndarray,
    returns: np.ndarray | None,
    obs_fn: Callable[[Observations], Observations],
) -> SequenceBatch:
    obs = obs_fn(map_obs(demos.observations, take))
    starts = np.zeros(mask.shape, dtype=np.float32)
    starts[:, 0] = starts_episode
    return SequenceBatch(
        obs, take(demos.actions), mask, starts, None, None if returns is None else take(returns)
    )


def demo_windows(
    demos: Demonstrations,
    n: int,
    length: int,
    rng: np.random.Generator,
    obs_fn: Callable[[Observations], Observations] = lambda o: o,
    returns: np.ndarray | None = None,
) -> SequenceBatch:
    """``n`` random windows (:func:`~sb3_rirl.demos.windows.sample_windows`, as ``Demonstrations.windows``),
    each from a zero LSTM state, cut at its episode's end."""
    windows = sample_windows(demos.episode_starts, int(n), int(length), rng)
    take = functools.partial(windows.take, zero_padding=True)
    return _demo_batch(demos, take, windows.mask, windows.first_starts.astype(np.float32), returns, obs_fn)


def demo_episodes(
    demos: Demonstrations,
    episodes: np.ndarray,
    obs_fn: Callable[[Observations], Observations] = lambda o: o,
    returns: np.ndarray | None = None,
) -> SequenceBatch:
    """Whole episodes ``episodes`` as sequences, padded to the longest (zero state at each start)."""
    lengths = demos.episode_lengths[episodes]
    begins = (np.cumsum(demos.episode_lengths) - demos.episode_lengths)[episodes]
    steps = np.arange(int(lengths.max()))[None, :]
    mask = steps < lengths[:, None]
    index = np.where(mask, begins[:, None] + steps, 0)

    def take(arr: np.ndarray) -> np.ndarray:
        out = np.asarray(arr)[index]
        out[~mask] = 0
        return out

    return _demo_batch(demos, take, mask, np.ones(len(episodes), np.float32), returns, obs_fn)


# ---------------------------------------------------------------------------------------- the loss
def policy_actions(policy: Any, actions: np.ndarray) -> np.ndarray:
    """Env actions in the space of the policy's distribution (squashed Box policies: scaled to [-1, 1])."""
    if isinstance(policy.action_space, gym.spaces.Box) and getattr(policy, "squash_output", False):
        if not isinstance(policy, RecurrentActorCriticPolicy):  # RecurrentPPO never unscales
            return np.clip(policy.scale_action(actions), -1.0 + 1e-6, 1.0 - 1e-6)
    return actions


def sequence_log_prob(
    policy: ActorCriticPolicy, batch: SequenceBatch, device: th.device, with_values: bool = False
) -> tuple[th.Tensor, th.Tensor, th.Tensor | None]:
    """Log-likelihood of ``batch.actions`` under the policy, ``(n * L,)`` sequence-major, with the mask
    ``(n * L,)`` (float) and, with ``with_values``, the values ``(n * L,)``.

    Recurrent policies run each sequence from its initial state (zeros by default) through the policy's own
    ``evaluate_actions`` (or the actor-only ``get_distribution``), i.e. the fast sequence path, with the
    padding mask attached (the fast policies then skip padded steps after the LSTM). Feed-forward policies
    see the real steps only.
    """
    n, length = batch.mask.shape
    flat = lambda a: a.reshape(n * length, *a.shape[2:])  # noqa: E731
    actions = policy_actions(policy, batch.actions)
    discrete = isinstance(policy.action_space, gym.spaces.Discrete)
    mask = th.as_tensor(batch.mask.reshape(-1), device=device)
    if not isinstance(policy, RecurrentActorCriticPolicy):
        keep = batch.mask.reshape(-1)
        # (a dict of tensors for Dict observations: the policies take either, whatever their annotations say)
        obs = cast(th.Tensor, obs_as_tensor(map_obs(batch.observations, lambda a: flat(a)[keep]), device))
        act = th.as_tensor(flat(actions)[keep], device=device)
        act = act.long().flatten() if discrete else act.float()
        if with_values:
            values, log_prob, _ = policy.evaluate_actions(obs, act)
            all_values = values.new_zeros(n * length)
            all_values[mask] = values.flatten()
            out_values: th.Tensor | None = all_values
        else:
            log_prob, out_values = policy.get_distribution(obs).log_prob(act), None
        out = log_prob.new_zeros(n * length)
        out[mask] = log_prob
        return out, mask.float(), out_values

    obs = cast(th.Tensor, obs_as_tensor(map_obs(batch.observations, flat), device))
    act = th.as_tensor(flat(actions), device=device)
    act = act.long().flatten() if discrete else act.float()
    starts = th.as_tensor(batch.starts.reshape(-1), dtype=th.float32, device=device)
    lstm = policy.lstm_actor
    if batch.initial_state is None:
        zeros = th.zeros((lstm.num_layers, n, lstm.hidden_size), device=device)
        pi = (zeros, zeros)
    else:
        h, c = batch.initial_state
        pi = (
            th.as_tensor(h, dtype=th.float32, device=device),
            th.as_tensor(c, dtype=th.float32, device=device),
        )
    if with_values:
        vf_zeros = th.zeros((lstm.num_layers, n, lstm.hidden_size), device=device)
        states = PaddedRNNStates(pi, (vf_zeros, vf_zeros), mask)
        values, log_prob, _ = policy.evaluate_actions(obs, act, states, starts)
        return log_prob, mask.float(), values.flatten()
    distribution, _ = policy.get_distribution(obs, pi, starts)
    return distribution.log_prob(act), mask.float(), None


def bc_gradient_step(
    policy: ActorCriticPolicy,
    optimizer: th.optim.Optimizer,
    batch: SequenceBatch,
    device: th.device,
    max_grad_norm: float | None,
    vf_coef: float = 0.0,
) -> tuple[float, float]:
    """One Adam step on ``NLL + vf_coef * MSE(V, returns)`` (the MSE only when ``batch.returns`` is set);
    returns ``(nll, value_loss)`` (value loss NaN without returns)."""
    with_values = batch.returns is not None
    log_prob, mask, values = sequence_log_prob(policy, batch, device, with_values=with_values)
    nll = -masked_mean(log_prob, mask)
    loss, value_loss = nll, th.tensor(float("nan"))
    if with_values:
        assert values is not None and batch.returns is not None
        target = th.as_tensor(batch.returns.reshape(-1), dtype=th.float32, device=device)
        value_loss = masked_mean((values - target) ** 2, mask)
        loss = loss + vf_coef * value_loss
    optimizer.zero_grad()
    loss.backward()
    if max_grad_norm is not None:
        th.nn.utils.clip_grad_norm_(policy.parameters(), max_grad_norm)
    optimizer.step()
    return float(nll.item()), float(value_loss.item())


def behavior_clone(
    policy: ActorCriticPolicy,
    demos: Demonstrations,
    cfg: WarmStartConfig,
    rng: np.random.Generator,
    device: th.device,
    *,
    gamma: float = 0.99,
    reward_scale: float = 1.0,
    vf_coef: float = 0.5,
    max_grad_norm: float | None = None,
    obs_fn: Callable[[Observations], Observations] = lambda o: o,
) -> dict[str, float]:
    """Fit ``policy`` to ``demos`` (the warm start) with its own Adam; returns the last epoch's mean
    ``loss`` (NLL), ``value_loss`` (NaN without the critic) and the number of ``gradient_steps``.

    :param reward_scale: critic targets are the discounted returns of ``reward_scale * rewards``
    """
    returns = (
        discounted_returns(reward_scale * demos.rewards, demos.episode_lengths, gamma).astype(np.float32)
        if cfg.critic
        else None
    )
    optimizer = th.optim.Adam(policy.parameters(), lr=cfg.learning_rate)
    policy.set_training_mode(True)
    n_steps = 0
    history: list[tuple[float, float]] = []
    for _ in range(cfg.epochs):
        history = []
        if cfg.window_length is None:
            order = rng.permutation(demos.n_episodes)
            chunks = [order[i : i + cfg.batch_size] for i in range(0, len(order), cfg.batch_size)]
            batches = (demo_episodes(demos, c, obs_fn, returns) for c in chunks)
        else:
            n_windows = math.ceil(len(demos) / cfg.window_length)
            sizes = [min(cfg.batch_size, n_windows - i) for i in range(0, n_windows, cfg.batch_size)]
            batches = (demo_windows(demos, s, cfg.window_length, rng, obs_fn, returns) for s in sizes)
        for batch in batches:
            history.append(bc_gradient_step(policy, optimizer, batch, device, max_grad_norm, vf_coef))
            n_steps += 1
    policy.set_training_mode(False)
    losses = np.array(history)
    return {
        "loss": float(losses[:, 0].mean()),
        "value_loss": float(losses[:, 1].mean()),
        "gradient_steps": float(n_steps),
    }


def demo_nll(
    policy: ActorCriticPolicy,
    demos: Demonstrations,
    device: th.device,
    obs_fn: Callable[[Observations], Observations] = lambda o: o,
) -> float:
    """Mean negative log-likelihood of the demonstrations' actions, whole episodes from a zero state."""
    with th.no_grad():
        batch = demo_episodes(demos, np.arange(demos.n_episodes), obs_fn)
        log_prob, mask, _ = sequence_log_prob(policy, batch, device)
        return float(-masked_mean(log_prob, mask).item())

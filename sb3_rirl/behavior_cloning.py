"""Imitation options on top of the adversarial algorithms: a recurrent behaviour-cloning (BC) warm start, a
BC auxiliary loss kept on during RL with an annealed weight (ML-Agents' ``behavioral_cloning``), and
DAgger-style relabelling of the learner's own states by the env's registered (privileged) expert.

All three are off by default, so RIRL/IADRL/GAIL stay paper-faithful unless asked; when off they add no
callback, draw no random number and change no tensor (the model learns bit for bit what it learned before).

**Warm start** (``bc_warm_start=dict(...)``, see :class:`WarmStartConfig`): once, at the first ``learn()``
after the demonstrations are resolved, the policy is fitted to the demonstrations by maximum likelihood
under its own action distribution (Gaussian NLL for Box actions, cross-entropy for discrete ones). Whole
episodes are the sequences by default (zero LSTM state at each episode start, as in an episode of
training); with ``window_length`` they are random windows, each started from a zero state. The batches go
through the policy's own ``evaluate_actions``, sequence-major, i.e. the fast sequence path. Optionally the
critic is regressed on the demonstrations' discounted returns of ``mu * r_env`` (the env part of the
compound reward: the imitation part is unknown before D is trained and taken as 0; truncated demo episodes
are not bootstrapped). It uses its own Adam, discarded afterwards: the PPO optimizer's moments are
untouched (PPO starts with fresh moments on the cloned weights). Under ``VecNormalize`` the demonstrations
are normalised with the statistics of the moment (those of a fresh wrapper at the first ``learn()``), which
then drift under the cloned policy: prefer no observation normalisation, or pre-fitted statistics.

**Auxiliary loss** (``bc_coef > 0``): after each PPO ``train()`` (a separate step, so ``train()`` itself is
unchanged), ``bc_n_updates`` gradient steps on the BC negative log-likelihood of ``bc_batch_size`` windows
of ``bc_window_length`` steps (demonstration windows start from a zero state; DAgger windows from the LSTM
state stored in the rollout buffer). As in ML-Agents, the weight scales the *step size* of BC's own Adam,
``lr_bc = coef(t) * lr_ppo(progress)`` with ``coef(t) = bc_coef * max(0, 1 - t / bc_anneal_steps)``
(constant when ``bc_anneal_steps`` is 0/None): Adam is invariant to the scale of its loss, so a loss
weight would do nothing with a separate optimizer, and sharing PPO's Adam would mix the two losses'
moments. BC's Adam moments are not saved (a resumed run restarts them).

**DAgger** (``dagger=True`` or a dict, see :class:`DaggerConfig`; needs ``bc_coef > 0``): while the learner
collects its rollout, the registered expert (``sb3_rirl.experts``, bound to the training VecEnv, so it may
read privileged state) labels every state the learner visits with the action it would take. The learner
always acts (there is no beta-mixing of actions, so the rollout stays on-policy for PPO). The last
``n_rollouts`` labelled rollouts are kept; a ``fraction`` of every auxiliary batch is windows of them.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.type_aliases import MaybeCallback
from stable_baselines3.common.utils import obs_as_tensor, update_learning_rate
from stable_baselines3.common.vec_env import VecEnv

from sb3_rirl import experts
from sb3_rirl.demos import Demonstrations
from sb3_rirl.recurrent import PaddedRNNStates

__all__ = [
    "BehaviorCloningMixin",
    "DaggerConfig",
    "DaggerMemory",
    "DaggerRecorder",
    "SequenceBatch",
    "WarmStartConfig",
    "bc_coefficient",
    "behavior_clone",
    "concat_batches",
    "demo_episodes",
    "demo_nll",
    "demo_windows",
    "discounted_returns",
    "sequence_log_prob",
]

Observations = np.ndarray | dict[str, np.ndarray]


def _map_obs(obs: Observations, fn: Callable[[np.ndarray], np.ndarray]) -> Observations:
    return {k: fn(v) for k, v in obs.items()} if isinstance(obs, dict) else fn(obs)


def _is_int(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


# ---------------------------------------------------------------------------------------- configuration
@dataclasses.dataclass(frozen=True)
class WarmStartConfig:
    """``bc_warm_start`` settings.

    :param epochs: passes over the demonstrations (whole episodes), or of ``ceil(steps / window_length)``
        windows
    :param batch_size: sequences (episodes or windows) per Adam step
    :param learning_rate: Adam step size of the warm start
    :param window_length: ``None``: whole episodes as sequences; an int: random windows of that many steps
    :param critic: also regress the critic on the demonstrations' discounted returns of ``mu * r_env``
    """

    epochs: int = 50
    batch_size: int = 8
    learning_rate: float = 1e-3
    window_length: int | None = None
    critic: bool = True


@dataclasses.dataclass(frozen=True)
class DaggerConfig:
    """``dagger`` settings.

    :param fraction: share of every auxiliary BC batch drawn from expert-labelled learner windows (the
        rest are demonstration windows); in (0, 1]
    :param n_rollouts: labelled rollouts kept (the oldest is dropped first)
    """

    fraction: float = 0.5
    n_rollouts: int = 4


def _resolve(value: Any, cls: type, name: str) -> Any:
    """``None``/``False`` -> off, ``True`` -> defaults, a dict -> validated overrides."""
    if value is None or value is False:
        return None
    if value is True:
        return cls()
    if not isinstance(value, dict):
        raise TypeError(f"{name} must be None, a bool or a dict, got {type(value).__name__}")
    known = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(value) - set(known))
    if unknown:
        raise ValueError(f"unknown {name} key(s) {unknown}; known: {sorted(known)}")
    return cls(**value)


def resolve_warm_start(value: Any) -> WarmStartConfig | None:
    """Validate ``bc_warm_start`` (``None``/``False``, ``True`` or a dict of :class:`WarmStartConfig`)."""
    cfg = _resolve(value, WarmStartConfig, "bc_warm_start")
    if cfg is None:
        return None
    for key in ("epochs", "batch_size"):
        if not _is_int(getattr(cfg, key)) or getattr(cfg, key) < 1:
            raise ValueError(f"bc_warm_start[{key!r}] must be a positive integer, got {getattr(cfg, key)!r}")
    if not _is_number(cfg.learning_rate) or not cfg.learning_rate > 0:
        raise ValueError(
            f"bc_warm_start['learning_rate'] must be a positive number, got {cfg.learning_rate!r}"
        )
    if cfg.window_length is not None and (not _is_int(cfg.window_length) or cfg.window_length < 1):
        raise ValueError(
            f"bc_warm_start['window_length'] must be None (whole episodes) or a positive integer, "
            f"got {cfg.window_length!r}"
        )
    if not isinstance(cfg.critic, (bool, np.bool_)):
        raise ValueError(f"bc_warm_start['critic'] must be a bool, got {cfg.critic!r}")
    return cfg


def resolve_dagger(value: Any) -> DaggerConfig | None:
    """Validate ``dagger`` (``None``/``False``, ``True`` or a dict of :class:`DaggerConfig`)."""
    cfg = _resolve(value, DaggerConfig, "dagger")
    if cfg is None:
        return None
    if not _is_number(cfg.fraction) or not 0.0 < float(cfg.fraction) <= 1.0:
        raise ValueError(f"dagger['fraction'] must be a number in (0, 1], got {cfg.fraction!r}")
    if not _is_int(cfg.n_rollouts) or cfg.n_rollouts < 1:
        raise ValueError(f"dagger['n_rollouts'] must be a positive integer, got {cfg.n_rollouts!r}")
    return cfg


def bc_coefficient(bc_coef: float, anneal_steps: int | None, num_timesteps: int) -> float:
    """The auxiliary BC weight after ``num_timesteps``: linear from ``bc_coef`` to 0 over ``anneal_steps``
    (``0``/``None``: constant ``bc_coef``)."""
    if not anneal_steps:
        return float(bc_coef)
    return float(bc_coef) * max(0.0, 1.0 - float(num_timesteps) / float(anneal_steps))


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


# ---------------------------------------------------------------------------------------- batches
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

    def cat(get: Callable[[SequenceBatch], np.ndarray]) -> np.ndarray:
        return np.concatenate([get(b) for b in batches])

    obs0 = batches[0].observations
    obs: Observations = (
        {k: cat(lambda b, k=k: b.observations[k]) for k in obs0}  # type: ignore[index]
        if isinstance(obs0, dict)
        else cat(lambda b: b.observations)  # type: ignore[arg-type, return-value]
    )
    state = None
    if state_shape is not None and any(b.initial_state is not None for b in batches):
        layers, hidden = state_shape

        def part(b: SequenceBatch, i: int) -> np.ndarray:
            if b.initial_state is not None:
                return b.initial_state[i]
            return np.zeros((layers, b.n, hidden), dtype=np.float32)

        state = tuple(np.concatenate([part(b, i) for b in batches], axis=1) for i in (0, 1))
    returns = cat(lambda b: b.returns) if all(b.returns is not None for b in batches) else None  # type: ignore[arg-type, return-value]
    return SequenceBatch(
        obs, cat(lambda b: b.actions), cat(lambda b: b.mask), cat(lambda b: b.starts), state, returns
    )  # type: ignore[arg-type]


def _gather(arr: np.ndarray, index: np.ndarray, mask: np.ndarray) -> np.ndarray:
    out = np.asarray(arr)[index]
    out[~mask] = 0
    return out


def _demo_batch(
    demos: Demonstrations,
    index: np.ndarray,
    mask: np.ndarray,
    starts_episode: np.ndarray,
    returns: np.ndarray | None,
    obs_fn: Callable[[Observations], Observations],
) -> SequenceBatch:
    obs = obs_fn(_map_obs(demos.observations, lambda a: _gather(a, index, mask)))
    starts = np.zeros(mask.shape, dtype=np.float32)
    starts[:, 0] = starts_episode
    return SequenceBatch(
        obs,
        _gather(demos.actions, index, mask),
        mask,
        starts,
        None,
        None if returns is None else _gather(returns, index, mask),
    )


def demo_windows(
    demos: Demonstrations,
    n: int,
    length: int,
    rng: np.random.Generator,
    obs_fn: Callable[[Observations], Observations] = lambda o: o,
    returns: np.ndarray | None = None,
) -> SequenceBatch:
    """``n`` random windows (first step uniform over all steps, as ``Demonstrations.windows``), each from
    a zero LSTM state, cut at its episode's end."""
    ends = np.cumsum(demos.episode_lengths)
    first = rng.integers(0, len(demos), size=int(n))
    episode_end = ends[np.searchsorted(ends, first, side="right")]
    index = first[:, None] + np.arange(int(length))[None, :]
    mask = index < episode_end[:, None]
    index = np.where(mask, index, 0)
    begins = ends - demos.episode_lengths
    return _demo_batch(demos, index, mask, np.isin(first, begins).astype(np.float32), returns, obs_fn)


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
    return _demo_batch(demos, index, mask, np.ones(len(episodes), np.float32), returns, obs_fn)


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
        obs = obs_as_tensor(_map_obs(batch.observations, lambda a: flat(a)[keep]), device)
        act = th.as_tensor(flat(actions)[keep], device=device)
        act = act.long().flatten() if discrete else act.float()
        if with_values:
            values, log_prob, _ = policy.evaluate_actions(obs, act)  # type: ignore[arg-type]
            out_values: th.Tensor | None = values.new_zeros(n * length)
            out_values[mask] = values.flatten()  # type: ignore[index]
        else:
            log_prob, out_values = policy.get_distribution(obs).log_prob(act), None  # type: ignore[arg-type]
        out = log_prob.new_zeros(n * length)
        out[mask] = log_prob
        return out, mask.float(), out_values

    obs = obs_as_tensor(_map_obs(batch.observations, flat), device)
    act = th.as_tensor(flat(actions), device=device)
    act = act.long().flatten() if discrete else act.float()
    starts = th.as_tensor(batch.starts.reshape(-1), dtype=th.float32, device=device)
    lstm = policy.lstm_actor
    if batch.initial_state is None:
        zeros = th.zeros((lstm.num_layers, n, lstm.hidden_size), device=device)
        pi = (zeros, zeros)
    else:
        pi = tuple(th.as_tensor(s, dtype=th.float32, device=device) for s in batch.initial_state)  # type: ignore[assignment]
    if with_values:
        vf_zeros = th.zeros((lstm.num_layers, n, lstm.hidden_size), device=device)
        states = PaddedRNNStates(pi, (vf_zeros, vf_zeros), mask)
        values, log_prob, _ = policy.evaluate_actions(obs, act, states, starts)
        return log_prob, mask.float(), values.flatten()
    distribution, _ = policy.get_distribution(obs, pi, starts)
    return distribution.log_prob(act), mask.float(), None


def _masked_mean(x: th.Tensor, mask: th.Tensor) -> th.Tensor:
    return (x * mask).sum() / mask.sum().clamp(min=1.0)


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
    nll = -_masked_mean(log_prob, mask)
    loss, value_loss = nll, th.tensor(float("nan"))
    if with_values:
        assert values is not None and batch.returns is not None
        target = th.as_tensor(batch.returns.reshape(-1), dtype=th.float32, device=device)
        value_loss = _masked_mean((values - target) ** 2, mask)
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
        return float(-_masked_mean(log_prob, mask).item())


# ---------------------------------------------------------------------------------------- DAgger
class DaggerRecorder(BaseCallback):
    """Asks the expert, for every observation the learner will store in the buffer, which action it would take.

    At ``on_step`` the env has already stepped, so the label queried there is for ``new_obs``, i.e. the
    buffer's *next* position; position 0 is labelled at ``on_rollout_start`` from ``_last_obs`` (or reuses the
    label queried at the previous rollout's last step, for the same state, so the expert sees each state
    once). ``labels[t, i]`` is thus the expert's action at ``buffer.observations[t, i]``.
    """

    def __init__(self, expert: Any) -> None:
        super().__init__()
        self.expert = expert
        self.labels = np.zeros((0, 0), dtype=np.float32)
        self.n_recorded = 0
        self.expert_seconds = 0.0
        self._pending: tuple[int, Any, np.ndarray] | None = None

    def _query(self, obs: Any, episode_start: np.ndarray) -> np.ndarray:
        start = time.perf_counter()
        actions, _ = self.expert.predict(obs, episode_start=np.asarray(episode_start, dtype=bool))
        self.expert_seconds += time.perf_counter() - start
        buffer = self.model.rollout_buffer  # type: ignore[attr-defined]
        return np.asarray(actions, dtype=np.float32).reshape(buffer.n_envs, -1)

    def _on_rollout_start(self) -> None:
        model: Any = self.model
        buffer = model.rollout_buffer
        self.labels = np.zeros((buffer.buffer_size, buffer.n_envs, buffer.action_dim), dtype=np.float32)
        self.n_recorded = 0
        pending, self._pending = self._pending, None
        if (
            pending is not None
            and pending[0] == model.num_timesteps
            and _same_obs(pending[1], model._last_obs)
        ):
            self.labels[0] = pending[2]
        else:
            self.labels[0] = self._query(model._last_obs, model._last_episode_starts)

    def _on_step(self) -> bool:
        nxt = self.n_recorded + 1
        label = self._query(self.locals["new_obs"], self.locals["dones"])
        if nxt < self.labels.shape[0]:
            self.labels[nxt] = label
        else:
            self._pending = (self.model.num_timesteps, _copy_obs(self.locals["new_obs"]), label)  # type: ignore[attr-defined]
        self.n_recorded += 1
        return True


def _copy_obs(obs: Any) -> Any:
    return {k: np.array(v) for k, v in obs.items()} if isinstance(obs, dict) else np.array(obs)


def _same_obs(a: Any, b: Any) -> bool:
    if isinstance(a, dict):
        return isinstance(b, dict) and all(np.array_equal(a[k], b[k]) for k in a)
    return np.array_equal(a, b)


class DaggerMemory:
    """The last ``n_rollouts`` expert-labelled rollouts, as ``(n_steps, n_envs, ...)`` arrays, and windows of them."""

    def __init__(self, n_rollouts: int) -> None:
        self.rollouts: collections.deque[dict[str, Any]] = collections.deque(maxlen=n_rollouts)
        self._stacked: dict[str, Any] | None = None

    def __len__(self) -> int:
        return len(self.rollouts)

    def add(self, buffer: RolloutBuffer, labels: np.ndarray) -> None:
        """Copy the (not yet flattened) buffer's observations, episode starts, actor LSTM states and ``labels``."""
        record: dict[str, Any] = {
            "observations": _copy_obs(buffer.observations),
            "starts": buffer.episode_starts.copy(),
            "labels": labels.copy(),
        }
        if hasattr(buffer, "hidden_states_pi"):
            record["state"] = (buffer.hidden_states_pi.copy(), buffer.cell_states_pi.copy())  # type: ignore[attr-defined]
        self.rollouts.append(record)
        self._stacked = None

    def _stack(self) -> dict[str, Any]:
        """The kept rollouts stacked on a new leading axis (cached until the next ``add``)."""
        if self._stacked is None:
            first = self.rollouts[0]
            stacked: dict[str, Any] = {
                key: np.stack([r[key] for r in self.rollouts]) for key in ("starts", "labels")
            }
            obs0 = first["observations"]
            stacked["observations"] = (
                {k: np.stack([r["observations"][k] for r in self.rollouts]) for k in obs0}
                if isinstance(obs0, dict)
                else np.stack([r["observations"] for r in self.rollouts])
            )
            if "state" in first:
                stacked["state"] = tuple(np.stack([r["state"][i] for r in self.rollouts]) for i in (0, 1))
            self._stacked = stacked
        return self._stacked

    def windows(self, n: int, length: int, rng: np.random.Generator) -> SequenceBatch:
        """``n`` windows of one env, first step uniform over all kept steps, cut at episode starts and at
        the rollout's end; each starts from the actor state stored for its first step."""
        n_steps, n_envs = self.rollouts[0]["starts"].shape
        flat = rng.integers(0, len(self.rollouts) * n_steps * n_envs, size=int(n))
        which, rest = flat // (n_steps * n_envs), flat % (n_steps * n_envs)
        t0, env = rest // n_envs, rest % n_envs
        steps = t0[:, None] + np.arange(int(length))[None, :]
        in_rollout = steps < n_steps
        steps = np.minimum(steps, n_steps - 1)
        rows, cols = (which[:, None], steps, env[:, None]), (which, t0, env)

        data = self._stack()
        starts_all = data["starts"]
        inner = starts_all[rows].astype(bool)
        inner[:, 0] = False
        mask = in_rollout & (np.cumsum(inner, axis=1) == 0)
        obs = _map_obs(data["observations"], lambda a: a[rows])
        starts = np.zeros(mask.shape, dtype=np.float32)
        starts[:, 0] = starts_all[cols]
        state = None
        if "state" in data:
            # (n_rollouts, n_steps, n_layers, n_envs, H) -> (n_layers, n, H)
            h, c = (np.ascontiguousarray(s[which, t0, :, env].swapaxes(0, 1)) for s in data["state"])
            state = (h, c)
        return SequenceBatch(obs, data["labels"][rows], mask, starts, state)


# ---------------------------------------------------------------------------------------- the mixin
class BehaviorCloningMixin:
    """BC warm start, BC auxiliary loss and DAgger relabelling for an on-policy SB3 algorithm that has
    demonstrations (:class:`~sb3_rirl.gail_recurrent.AdversarialMixin` inherits it).

    :param bc_warm_start: ``None``/``False`` (off), ``True`` (defaults) or a dict of :class:`WarmStartConfig`
    :param bc_coef: weight of the auxiliary BC updates after each PPO update (0: off); it scales BC's Adam
        step size relative to the PPO learning rate
    :param bc_anneal_steps: anneal ``bc_coef`` linearly to 0 over that many timesteps (0/None: constant)
    :param bc_batch_size: windows (recurrent policies) or transitions (feed-forward ones) per BC step;
        ``None``: 16 windows or 512 transitions
    :param bc_window_length: steps per auxiliary window (recurrent policies; 1 for feed-forward ones);
        ``None``: 32, or ``n_steps`` when shorter
    :param bc_n_updates: auxiliary gradient steps after each PPO update (``None``: ``n_epochs``)
    :param dagger: ``None``/``False`` (off), ``True`` or a dict of :class:`DaggerConfig`: label the learner's
        states with the env's registered expert and train on them in the auxiliary loss
    """

    policy: Any
    env: VecEnv | None
    device: th.device
    n_steps: int
    n_epochs: int
    gamma: float
    seed: int | None
    logger: Any
    verbose: int
    num_timesteps: int
    rollout_buffer: RolloutBuffer
    _current_progress_remaining: float

    def __init__(
        self,
        policy: Any,
        env: Any,
        *,
        bc_warm_start: bool | dict[str, Any] | None = None,
        bc_coef: float = 0.0,
        bc_anneal_steps: int | None = None,
        bc_batch_size: int | None = None,
        bc_window_length: int | None = None,
        bc_n_updates: int | None = None,
        dagger: bool | dict[str, Any] | None = False,
        **kwargs: Any,
    ) -> None:
        self.bc_warm_start = bc_warm_start
        self.bc_coef = bc_coef
        self.bc_anneal_steps = bc_anneal_steps
        self.bc_batch_size = bc_batch_size
        self.bc_window_length = bc_window_length
        self.bc_n_updates = bc_n_updates
        self.dagger = dagger
        self.bc_warm_started = False
        self._bc_rng: np.random.Generator | None = None
        self._dagger_expert: Any = None
        self._dagger_expert_env: Any = None
        super().__init__(policy, env, **kwargs)  # type: ignore[call-arg]

    # ------------------------------------------------------------------ set-up
    def _bc_is_recurrent(self) -> bool:
        policy_class = getattr(self, "policy_class", None)
        return isinstance(getattr(self, "policy", None), RecurrentActorCriticPolicy) or (
            isinstance(policy_class, type) and issubclass(policy_class, RecurrentActorCriticPolicy)
        )

    def _check_bc_arguments(self) -> None:
        self._warm_start_config = resolve_warm_start(self.bc_warm_start)
        self._dagger_config = resolve_dagger(self.dagger)
        if not _is_number(self.bc_coef) or not float(self.bc_coef) >= 0 or not math.isfinite(self.bc_coef):
            raise ValueError(f"bc_coef must be a finite number >= 0, got {self.bc_coef!r}")
        anneal = self.bc_anneal_steps
        integral = _is_int(anneal) or (_is_number(anneal) and float(anneal).is_integer())
        if anneal is not None and (not integral or anneal < 0):
            raise ValueError(f"bc_anneal_steps must be None or an integer >= 0, got {anneal!r}")
        recurrent = self._bc_is_recurrent()
        for name, default in (
            ("bc_batch_size", 16 if recurrent else 512),
            ("bc_window_length", min(32, int(self.n_steps)) if recurrent else 1),
            ("bc_n_updates", int(self.n_epochs)),
        ):
            value = getattr(self, name)
            if value is not None and (not _is_int(value) or value < 1):
                raise ValueError(f"{name} must be None or a positive integer, got {value!r}")
            setattr(self, f"_{name}", int(default if value is None else value))
        if not recurrent and self._bc_window_length != 1:
            raise ValueError("bc_window_length must be 1 (or None) for a feed-forward policy")
        if self._dagger_config is not None:
            if float(self.bc_coef) == 0.0:
                raise ValueError(
                    "dagger needs bc_coef > 0: the expert's labels train the policy through the BC auxiliary loss"
                )
            if self._bc_window_length > self.n_steps:
                raise ValueError(
                    f"bc_window_length ({self._bc_window_length}) must be <= n_steps ({self.n_steps}) with "
                    "dagger: learner windows are cut from one rollout"
                )
            if self.env is not None and experts.get_expert(experts.env_id(self.env)) is None:
                raise ValueError(self._no_expert_message())

    def _no_expert_message(self) -> str:
        env_id = None if self.env is None else experts.env_id(self.env)
        return (
            f"dagger needs the env's registered scripted expert to label the learner's states, but env "
            f"{env_id!r} has none (registered: {experts.registered_experts()}); register one with "
            "sb3_rirl.experts.register_expert(env_id, factory) or set dagger=False"
        )

    def _bc_seed(self, stream: int) -> int:
        entropy = None if self.seed is None else [int(self.seed) % 2**32, 0xBC, stream]
        return int(np.random.SeedSequence(entropy).generate_state(1)[0])

    def _setup_model(self) -> None:
        self._check_bc_arguments()
        super()._setup_model()  # type: ignore[misc]
        if self._bc_rng is None:
            self._bc_rng = np.random.default_rng(self._bc_seed(1))
        self.bc_optimizer = (
            th.optim.Adam(self.policy.parameters(), lr=1e-3) if float(self.bc_coef) > 0 else None
        )
        self._dagger_memory = DaggerMemory(self._dagger_config.n_rollouts) if self._dagger_config else None
        self._dagger_recorder: DaggerRecorder | None = None

    # ------------------------------------------------------------------ hooks for the host algorithm
    def _bc_demonstrations(self) -> Demonstrations:
        demos = getattr(self, "expert_demonstrations", None)
        if demos is None:
            raise RuntimeError("behaviour cloning needs the demonstrations, resolved at learn()")
        return demos

    def _bc_observations(self, obs: Observations) -> Observations:
        """Demonstration observations as the policy sees them (the host may normalise them)."""
        fn = getattr(self, "_expert_observations", None)
        return obs if fn is None else fn(obs)

    def _bc_reward_scale(self) -> float:
        return float(getattr(self, "mu", 1.0))

    # ------------------------------------------------------------------ SB3 hooks
    def _setup_learn(self, *args: Any, **kwargs: Any) -> tuple[int, BaseCallback]:
        if self._dagger_config is not None:
            self._bind_dagger_expert()  # before the callbacks are set up
        result = super()._setup_learn(*args, **kwargs)  # type: ignore[misc]
        if self._warm_start_config is not None and not self.bc_warm_started:
            self.warm_start()
        return result

    def _bind_dagger_expert(self) -> None:
        if self._dagger_expert is not None and self._dagger_expert_env is self.env:
            return
        factory = None if self.env is None else experts.get_expert(experts.env_id(self.env))
        if factory is None:
            raise ValueError(self._no_expert_message())
        self._dagger_expert = factory(self.env, seed=self._bc_seed(2), noise=0.0)
        self._dagger_expert_env = self.env
        self._dagger_recorder = None

    def _init_callback(self, callback: MaybeCallback, progress_bar: bool = False) -> BaseCallback:
        if self._dagger_config is not None:
            if self._dagger_recorder is None:
                self._dagger_recorder = DaggerRecorder(self._dagger_expert)
            callbacks = callback if isinstance(callback, list) else ([] if callback is None else [callback])
            callback = [self._dagger_recorder, *callbacks]
        return super()._init_callback(callback, progress_bar)  # type: ignore[misc]

    def collect_rollouts(
        self, env: VecEnv, callback: BaseCallback, rollout_buffer: RolloutBuffer, n_rollout_steps: int
    ) -> bool:
        if not super().collect_rollouts(env, callback, rollout_buffer, n_rollout_steps):  # type: ignore[misc]
            return False
        if self._dagger_config is not None:
            recorder = self._dagger_recorder
            assert recorder is not None and self._dagger_memory is not None
            if recorder.n_recorded != rollout_buffer.buffer_size:
                raise RuntimeError(
                    f"the DAgger recorder saw {recorder.n_recorded} steps for a rollout of "
                    f"{rollout_buffer.buffer_size}; collect_rollouts must run inside learn()"
                )
            self._dagger_memory.add(rollout_buffer, recorder.labels)
            self.logger.record("bc/dagger_expert_seconds", recorder.expert_seconds)
        return True

    def train(self) -> None:
        super().train()  # type: ignore[misc]
        if float(self.bc_coef) > 0:
            self.train_behavior_cloning()

    def _excluded_save_params(self) -> list[str]:
        return [
            *super()._excluded_save_params(),  # type: ignore[misc]
            "bc_optimizer",
            "_dagger_expert",
            "_dagger_expert_env",
            "_dagger_recorder",
            "_dagger_memory",
            "_warm_start_config",
            "_dagger_config",
        ]

    # ------------------------------------------------------------------ the updates
    def warm_start(self) -> dict[str, float]:
        """Run the BC warm start now (``learn()`` does it once); logs ``bc/warm_start_*``."""
        cfg = self._warm_start_config or WarmStartConfig()
        start = time.perf_counter()
        demos = self._bc_demonstrations()
        assert self._bc_rng is not None
        stats = behavior_clone(
            self.policy,
            demos,
            cfg,
            self._bc_rng,
            self.device,
            gamma=float(self.gamma),
            reward_scale=self._bc_reward_scale(),
            vf_coef=float(getattr(self, "vf_coef", 0.5)),
            max_grad_norm=getattr(self, "max_grad_norm", None),
            obs_fn=self._bc_observations,
        )
        self.bc_warm_started = True
        stats["seconds"] = time.perf_counter() - start
        log_std = getattr(self.policy, "log_std", None)
        if isinstance(log_std, th.Tensor):
            stats["log_std"] = float(log_std.mean().item())
        if getattr(self, "_logger", None) is not None:  # set up by learn()
            for key, value in stats.items():
                self.logger.record(f"bc/warm_start_{key}", value)
        if self.verbose >= 1:
            print(f"BC warm start: {int(stats['gradient_steps'])} steps, NLL {stats['loss']:.3f}")
        return stats

    def _bc_batch(self) -> SequenceBatch:
        assert self._bc_rng is not None
        n, length = self._bc_batch_size, self._bc_window_length
        memory = self._dagger_memory
        n_dagger = 0
        if memory is not None and len(memory) > 0 and self._dagger_config is not None:
            n_dagger = min(n, max(1, round(self._dagger_config.fraction * n)))
        parts = []
        if n - n_dagger > 0:
            parts.append(
                demo_windows(
                    self._bc_demonstrations(), n - n_dagger, length, self._bc_rng, self._bc_observations
                )
            )
        if n_dagger > 0:
            assert memory is not None
            parts.append(memory.windows(n_dagger, length, self._bc_rng))
        lstm = getattr(self.policy, "lstm_actor", None)
        return concat_batches(parts, None if lstm is None else (lstm.num_layers, lstm.hidden_size))

    def train_behavior_cloning(self) -> None:
        """The auxiliary BC updates (after PPO's): ``bc_n_updates`` steps at ``coef(t) * lr_ppo``."""
        coef = bc_coefficient(float(self.bc_coef), self.bc_anneal_steps, self.num_timesteps)
        self.logger.record("bc/coef", coef)
        if coef == 0.0:
            return
        assert self.bc_optimizer is not None
        learning_rate = coef * float(self.lr_schedule(self._current_progress_remaining))  # type: ignore[attr-defined]
        update_learning_rate(self.bc_optimizer, learning_rate)
        self.policy.set_training_mode(True)
        losses = [
            bc_gradient_step(
                self.policy,
                self.bc_optimizer,
                self._bc_batch(),
                self.device,
                getattr(self, "max_grad_norm", None),
            )[0]
            for _ in range(self._bc_n_updates)
        ]
        self.policy.set_training_mode(False)
        self.logger.record("bc/loss", float(np.mean(losses)))
        self.logger.record("bc/learning_rate", learning_rate)

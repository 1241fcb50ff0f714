"""Discriminators D(o, a) for adversarial imitation: an LSTM one for RIRL and an MLP one for IADRL/GAIL.

Convention (paper eq. 2, Ho & Ermon): the network outputs a **logit** ``l``; ``D = sigmoid(l)`` is the
probability that a step comes from the **expert**, so D -> 1 on expert data and D -> 0 on policy data.

Both take observations and actions as Stable-Baselines3 stores them and build their input the same way:

- observations go through SB3's :func:`~stable_baselines3.common.preprocessing.preprocess_obs` (images
  scaled, Discrete / MultiDiscrete one-hot) and are flattened; Dict observations are flattened per key,
  in the space's key order, and concatenated (like SB3's ``CombinedExtractor`` with flatten extractors);
- Box actions are clipped to the action space's bounds (the rollout buffer stores the unclipped Gaussian
  sample), Discrete actions are one-hot, MultiDiscrete actions one-hot per component, MultiBinary as 0/1.

Inputs carry leading batch dimensions: ``(B, ...)`` for single steps and ``(n, L, ...)`` for windows.
"""

from __future__ import annotations

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.preprocessing import get_action_dim, get_flattened_obs_dim, preprocess_obs
from stable_baselines3.common.torch_layers import create_mlp
from stable_baselines3.common.type_aliases import TensorDict
from torch import nn
from torch.nn import functional as F

from sb3_rirl.networks.recurrent import process_sequence

__all__ = [
    "SUPPORTED_ACTION_SPACES",
    "SUPPORTED_OBSERVATION_SPACES",
    "Discriminator",
    "MlpDiscriminator",
    "RecurrentDiscriminator",
    "check_discriminator_spaces",
]

SUPPORTED_OBSERVATION_SPACES = (spaces.Box, spaces.Discrete, spaces.MultiDiscrete, spaces.MultiBinary)
SUPPORTED_ACTION_SPACES = (spaces.Box, spaces.Discrete, spaces.MultiDiscrete, spaces.MultiBinary)

LSTMState = tuple[th.Tensor, th.Tensor]


def check_discriminator_spaces(observation_space: spaces.Space, action_space: spaces.Space) -> None:
    """Raise ``ValueError`` if a discriminator cannot take these spaces.

    Observations: Box, Discrete, MultiDiscrete, MultiBinary, or a (flat) Dict of those.
    Actions: Box, Discrete, MultiDiscrete, MultiBinary.
    """
    obs_spaces = (
        observation_space.spaces.items()
        if isinstance(observation_space, spaces.Dict)
        else [("", observation_space)]
    )
    for key, space in obs_spaces:
        if not isinstance(space, SUPPORTED_OBSERVATION_SPACES):
            where = f" (key {key!r} of the Dict observation space)" if key else ""
            raise ValueError(
                f"the discriminator does not support {type(space).__name__} observations{where}; supported: "
                "Box, Discrete, MultiDiscrete, MultiBinary, or a flat Dict of those"
            )
    if not isinstance(action_space, SUPPORTED_ACTION_SPACES):
        raise ValueError(
            f"the discriminator does not support {type(action_space).__name__} actions; supported: "
            "Box, Discrete, MultiDiscrete, MultiBinary"
        )


def _check_slice(value: tuple[int, int] | list[int] | None, obs_dim: int) -> tuple[int, int] | None:
    """``value`` as a ``(start, stop)`` pair with ``0 <= start < stop <= obs_dim``, or a ``ValueError``."""
    if value is None:
        return None
    ok = isinstance(value, (tuple, list)) and len(value) == 2
    ok = ok and all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in value)
    if not ok or not 0 <= value[0] < value[1] <= obs_dim:
        raise ValueError(
            f"discriminator_kwargs['observation_slice'] must be a pair (start, stop) with 0 <= start < stop <= "
            f"{obs_dim} (the flat observation size), got {value!r}"
        )
    return int(value[0]), int(value[1])


class Discriminator(nn.Module):
    """Shared input encoding and MLP head; subclasses say how a window of features becomes logits.

    :param observation_space: the env's observation space
    :param action_space: the env's action space
    :param net_arch: hidden layer sizes of the head, after the (optional) LSTM
    :param activation_fn: activation of the head's hidden layers
    :param observation_slice: ``(start, stop)``: D sees only the flat observation features ``[start, stop)``
        (e.g. not a sensor the expert's demonstrations give away); ``None``: all of them
    """

    is_recurrent = False
    action_low: th.Tensor
    action_high: th.Tensor
    #: the Adam optimizer, attached by the algorithm (saved as ``discriminator.optimizer``)
    optimizer: th.optim.Optimizer

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        net_arch: list[int] | tuple[int, ...] = (128, 128),
        activation_fn: type[nn.Module] = nn.ReLU,
        observation_slice: tuple[int, int] | list[int] | None = None,
    ) -> None:
        super().__init__()
        check_discriminator_spaces(observation_space, action_space)
        self.observation_space = observation_space
        self.action_space = action_space
        self.net_arch = list(net_arch)
        self.activation_fn = activation_fn
        self.action_dim = get_action_dim(action_space)
        if isinstance(observation_space, spaces.Dict):
            obs_dim = sum(get_flattened_obs_dim(s) for s in observation_space.spaces.values())
        else:
            obs_dim = get_flattened_obs_dim(observation_space)
        self.observation_slice = _check_slice(observation_slice, int(obs_dim))
        if self.observation_slice is not None:
            obs_dim = self.observation_slice[1] - self.observation_slice[0]
        self.input_dim = int(obs_dim + self._action_feature_dim())
        if isinstance(action_space, spaces.Box):
            self.register_buffer(
                "action_low", th.as_tensor(action_space.low, dtype=th.float32).flatten(), persistent=False
            )
            self.register_buffer(
                "action_high", th.as_tensor(action_space.high, dtype=th.float32).flatten(), persistent=False
            )

    def _action_feature_dim(self) -> int:
        space = self.action_space
        if isinstance(space, spaces.Discrete):
            return int(space.n)
        if isinstance(space, spaces.MultiDiscrete):
            return int(np.sum(space.nvec))
        return int(get_action_dim(space))

    def _head(self, in_dim: int) -> nn.Sequential:
        return nn.Sequential(*create_mlp(in_dim, 1, self.net_arch, self.activation_fn))

    # ------------------------------------------------------------------ inputs
    def observation_features(self, obs: th.Tensor | TensorDict, batch_shape: tuple[int, ...]) -> th.Tensor:
        """``(*batch_shape, obs_dim)`` float features of observations with leading dims ``batch_shape``."""
        n = int(np.prod(batch_shape))
        if isinstance(self.observation_space, spaces.Dict):
            assert isinstance(obs, dict), "Dict observation space needs a dict of tensors"
            parts = []
            for key, space in self.observation_space.spaces.items():
                value = obs[key].reshape(n, *obs[key].shape[len(batch_shape) :])
                parts.append(self._flat(preprocess_obs(value, space, normalize_images=True), n))
            flat = th.cat(parts, dim=1)
        else:
            assert isinstance(obs, th.Tensor)
            value = obs.reshape(n, *obs.shape[len(batch_shape) :])
            flat = self._flat(preprocess_obs(value, self.observation_space, normalize_images=True), n)
        if self.observation_slice is not None:
            flat = flat[:, self.observation_slice[0] : self.observation_slice[1]]
        return flat.reshape(*batch_shape, -1)

    @staticmethod
    def _flat(x: th.Tensor | TensorDict, n: int) -> th.Tensor:
        assert isinstance(x, th.Tensor)
        return x.float().reshape(n, -1)

    def action_features(self, actions: th.Tensor, batch_shape: tuple[int, ...]) -> th.Tensor:
        """``(*batch_shape, act_features)``: Box clipped to bounds, Discrete/MultiDiscrete one-hot."""
        n = int(np.prod(batch_shape))
        act = actions.reshape(n, self.action_dim)
        space = self.action_space
        if isinstance(space, spaces.Box):
            out = th.clamp(act.float(), self.action_low, self.action_high)
        elif isinstance(space, spaces.Discrete):
            out = F.one_hot(act.long().reshape(n), int(space.n)).float()
        elif isinstance(space, spaces.MultiDiscrete):
            idx = act.long()
            out = th.cat(
                [F.one_hot(idx[:, i], int(k)).float() for i, k in enumerate(space.nvec.flatten())], dim=1
            )
        else:
            out = act.float()
        return out.reshape(*batch_shape, -1)

    def features(
        self, obs: th.Tensor | TensorDict, actions: th.Tensor, batch_shape: tuple[int, ...]
    ) -> th.Tensor:
        """Concatenated observation and action features, ``(*batch_shape, input_dim)``."""
        return th.cat(
            [self.observation_features(obs, batch_shape), self.action_features(actions, batch_shape)], dim=-1
        )

    # ------------------------------------------------------------------ to be provided by subclasses
    def initial_state(self, n_envs: int, device: th.device | str = "cpu") -> LSTMState | None:
        """The recurrent state of ``n_envs`` fresh episodes (``None`` without memory)."""
        return None

    def window_logits(self, features: th.Tensor, state: LSTMState | None = None) -> th.Tensor:
        """Logits ``(n, L)`` of windows of features ``(n, L, input_dim)``, each starting from a zero state
        or, for the recurrent D, from ``state`` (``(n_layers, n, hidden)`` each)."""
        raise NotImplementedError

    def sequence_logits(
        self, features: th.Tensor, episode_starts: th.Tensor, state: LSTMState | None
    ) -> tuple[th.Tensor, LSTMState | None]:
        """Logits of ``n_seq`` sequences flattened sequence-major, ``(n_seq * T, input_dim)``.

        The state (one per sequence) is reset where ``episode_starts`` is 1, exactly as the recurrent
        policy's; returns the logits ``(n_seq * T,)`` and the final state.
        """
        raise NotImplementedError


class MlpDiscriminator(Discriminator):
    """Feed-forward D(o_t, a_t) for the non-recurrent baselines (IADRL, GAIL)."""

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        net_arch: list[int] | tuple[int, ...] = (128, 128),
        activation_fn: type[nn.Module] = nn.ReLU,
        observation_slice: tuple[int, int] | list[int] | None = None,
    ) -> None:
        super().__init__(observation_space, action_space, net_arch, activation_fn, observation_slice)
        self.head = self._head(self.input_dim)

    def window_logits(self, features: th.Tensor, state: LSTMState | None = None) -> th.Tensor:
        return self.head(features).squeeze(-1)

    def sequence_logits(
        self, features: th.Tensor, episode_starts: th.Tensor, state: LSTMState | None
    ) -> tuple[th.Tensor, LSTMState | None]:
        return self.head(features).squeeze(-1), state


class RecurrentDiscriminator(Discriminator):
    """D(a_t, O_t) of the RIRL paper: an LSTM over observation+action, then an MLP head (eq. 2).

    :param lstm_hidden_size: LSTM units (paper: 128)
    :param n_lstm_layers: stacked LSTM layers
    :param skip_connection: the head also sees the current step's features beside the LSTM output, so D
        can score a step as the MLP D does and use the history on top; ``False``: the LSTM output only
        (the paper's D)
    :param lstm_actions: the LSTM runs over observations and actions (the paper's D); ``False``: over the
        observations only, and the step's action joins the LSTM output at the head, so D scores
        ``(a_t, o_1..o_t)`` without the history of the actions (a sampled policy's jitter)
    """

    is_recurrent = True

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        net_arch: list[int] | tuple[int, ...] = (128, 128),
        activation_fn: type[nn.Module] = nn.ReLU,
        lstm_hidden_size: int = 128,
        n_lstm_layers: int = 1,
        observation_slice: tuple[int, int] | list[int] | None = None,
        skip_connection: bool = False,
        lstm_actions: bool = True,
    ) -> None:
        super().__init__(observation_space, action_space, net_arch, activation_fn, observation_slice)
        self.skip_connection = bool(skip_connection)
        self.lstm_actions = bool(lstm_actions)
        #: features are (observation, action): the LSTM sees the whole of them or the observation part
        self.lstm_input_dim = (
            self.input_dim if self.lstm_actions else self.input_dim - self._action_feature_dim()
        )
        #: the head sees the LSTM output and the last ``head_step_dim`` features of the step itself
        self.head_step_dim = self.input_dim if self.skip_connection else self.input_dim - self.lstm_input_dim
        self.lstm = nn.LSTM(self.lstm_input_dim, lstm_hidden_size, num_layers=n_lstm_layers)
        self.head = self._head(lstm_hidden_size + self.head_step_dim)

    def _lstm_in(self, features: th.Tensor) -> th.Tensor:
        """The part of ``features`` the LSTM runs over."""
        return features if self.lstm_actions else features[..., : self.lstm_input_dim]

    def _score(self, out: th.Tensor, features: th.Tensor) -> th.Tensor:
        """Logits from the LSTM output ``out`` and the steps' own ``features`` (same leading dims)."""
        if self.head_step_dim:
            out = th.cat([out, features[..., self.input_dim - self.head_step_dim :]], dim=-1)
        return self.head(out).squeeze(-1)

    def initial_state(self, n_envs: int, device: th.device | str = "cpu") -> LSTMState:
        shape = (self.lstm.num_layers, n_envs, self.lstm.hidden_size)
        return th.zeros(shape, device=device), th.zeros(shape, device=device)

    def window_logits(self, features: th.Tensor, state: LSTMState | None = None) -> th.Tensor:
        # (n, L, F) -> (L, n, F); masked positions only follow the valid ones (causal)
        steps = features.transpose(0, 1)
        out, _ = self.lstm(self._lstm_in(steps), state)
        return self._score(out, steps).transpose(0, 1)

    def window_state(self, features: th.Tensor, state: LSTMState | None = None) -> LSTMState:
        """The state after running windows ``(n, L, input_dim)`` from ``state`` (``None``: zero)."""
        _, new_state = self.lstm(self._lstm_in(features).transpose(0, 1), state)
        return new_state

    def grid_states(
        self, features: th.Tensor, episode_starts: th.Tensor, state: LSTMState, interval: int
    ) -> tuple[LSTMState, LSTMState]:
        """The state entering every ``interval``-th step (0, interval, ...) of ``n_seq`` sequences
        ``(n_seq, T, input_dim)``, reset to zero where ``episode_starts`` ``(n_seq, T)`` is 1: ``(h, c)`` of
        shape ``(ceil(T / interval), n_layers, n_seq, hidden)``, and the state after the last step (what
        :meth:`sequence_logits` carries)."""
        h, c = state
        hs, cs = [], []
        for t in range(0, features.shape[1], interval):
            keep = (1.0 - episode_starts[:, t]).view(1, -1, 1)
            hs.append(h * keep)
            cs.append(c * keep)
            chunk = self._lstm_in(features[:, t : t + interval])
            _, (h, c) = process_sequence(
                chunk.reshape(-1, chunk.shape[-1]), (h, c), episode_starts[:, t : t + interval], self.lstm
            )
        return (th.stack(hs), th.stack(cs)), (h, c)

    def burn_in(self, features: th.Tensor, active: th.Tensor, state: LSTMState) -> LSTMState:
        """``state`` run through the ``active`` steps of ``features`` ``(n, B, input_dim)``; ``active``
        ``(n, B)`` marks, per sequence, a run of steps that ends at the last one (the state is held before)."""
        h, c = state
        for k in range(features.shape[1]):
            _, (h_next, c_next) = self.lstm(self._lstm_in(features[:, k])[None], (h, c))
            step = active[:, k].view(1, -1, 1)
            h, c = th.where(step, h_next, h), th.where(step, c_next, c)
        return h, c

    def sequence_logits(
        self, features: th.Tensor, episode_starts: th.Tensor, state: LSTMState | None
    ) -> tuple[th.Tensor, LSTMState | None]:
        assert state is not None, "the recurrent discriminator needs a state (initial_state(n_envs))"
        out, new_state = process_sequence(self._lstm_in(features), state, episode_starts, self.lstm)
        return self._score(out, features), new_state

    def bounded_logits(
        self, features: th.Tensor, episode_starts: th.Tensor, n_history: int, context: int, stride: int = 1
    ) -> th.Tensor:
        """Logits of the last ``T`` steps of each sequence, each from a context of at most ``context`` steps.

        The steps are scored in blocks of ``stride``: each block from one window of ``context`` steps that
        ends at the block's last step and starts from a zero state (reset again at episode starts), the
        context D is trained on. Every step thus sees between ``context - stride + 1`` and ``context``
        steps of its episode (fewer near the episode's start); ``stride=1`` is the exact sliding window.

        :param features: ``(n_seq, n_history + T, input_dim)``: ``n_history`` steps that precede the scored
            ones (they are only context), then the ``T`` steps to score
        :param episode_starts: ``(n_seq, n_history + T)``, 1 at the first step of an episode
        :param n_history: leading steps of context; must be at least ``context - stride``
        :return: logits ``(n_seq, T)``
        """
        n_seq, total, n_features = features.shape
        n_steps = total - n_history
        if not 1 <= stride <= context or n_history < context - stride or n_steps < 1:
            raise ValueError(
                f"bounded_logits needs 1 <= stride ({stride}) <= context ({context}), n_history ({n_history}) "
                f">= context - stride and at least one step to score (got {n_steps})"
            )
        ends = np.minimum(np.arange(1, -(-n_steps // stride) + 1) * stride, n_steps)  # exclusive, per block
        index = th.as_tensor(n_history + ends[:, None] - context + np.arange(context)[None, :])
        windows = features[:, index].reshape(-1, n_features)  # (n_seq * n_blocks * context, F)
        starts = episode_starts[:, index].clone()
        starts[..., 0] = 1.0  # every window from a zero state
        n_windows = n_seq * len(ends)
        state = self.initial_state(n_windows, features.device)
        out, _ = process_sequence(self._lstm_in(windows), state, starts.reshape(-1), self.lstm)
        logits = self._score(out, windows).reshape(n_seq, len(ends), context)
        # step j lies in block j // stride, at position context - (end of its block - j) of its window
        step = np.arange(n_steps)
        block = step // stride
        position = context - (ends[block] - step)
        return logits[:, th.as_tensor(block), th.as_tensor(position)]

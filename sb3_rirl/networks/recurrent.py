"""Exact, fast LSTM processing of flattened batches of sequences.

sb3-contrib's ``RecurrentActorCriticPolicy._process_sequence`` runs the LSTM one time step at a time
whenever any episode starts inside the batch (sb3-contrib issue #113), although in training the
recurrent rollout buffer cuts sequences at episode starts, so resets only ever happen at the first step
of a sequence.

:func:`process_sequence` has the same signature and results, but calls the LSTM once per *stretch*
between distinct reset time indices instead of once per time step:

- no reset, or resets only at the first step of sequences (the training case): one LSTM call, with the
  initial states of the sequences that start an episode multiplied by ``1 - episode_start``;
- resets strictly inside sequences: one call per stretch between the time indices where any sequence
  resets, applying ``state *= 1 - episode_start[t]`` at each such index for all sequences at once.

Both are exact: the state update at a time index without resets is a multiplication by one, so the
outputs, final states and gradients are those of the per-time-step loop (up to float rounding of the
batched input projection, ~1e-7).

Training minibatches are padded to ``n_seq * max_len`` steps. :func:`use_padding_mask` swaps a
RecurrentPPO's buffer for one whose minibatches are identical but whose LSTM states carry the padding mask
(:class:`PaddedRNNStates`); the policies of :mod:`sb3_rirl.networks.policies` then run their MLP heads on the real
steps only, which RecurrentPPO's masked losses cannot tell apart.

:func:`use_sequence_length` (``RecurrentPPO(..., sequence_length=L)`` in :mod:`sb3_rirl.recurrent_ppo`) is the
one option here that changes training: the buffer also cuts sequences every ``L`` steps, each starting from
its stored LSTM state (truncated BPTT, ML-Agents' ``sequence_length``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from sb3_contrib import RecurrentPPO
from sb3_contrib.common.recurrent.buffers import RecurrentDictRolloutBuffer, RecurrentRolloutBuffer
from sb3_contrib.common.recurrent.type_aliases import RNNStates
from torch import nn

__all__ = [
    "MaskedRecurrentDictRolloutBuffer",
    "MaskedRecurrentRolloutBuffer",
    "PaddedRNNStates",
    "SequenceRecurrentDictRolloutBuffer",
    "SequenceRecurrentRolloutBuffer",
    "check_sequence_length",
    "process_sequence",
    "reset_time_indices",
    "use_padding_mask",
    "use_sequence_length",
]


def reset_time_indices(episode_starts: th.Tensor) -> list[int]:
    """Time indices where at least one sequence starts an episode.

    :param episode_starts: time-major episode starts, shape ``(T, n_seq)``
    :return: sorted time indices ``t`` with ``episode_starts[t] != 0`` for some sequence
    """
    return th.nonzero((episode_starts != 0.0).any(dim=1)).flatten().tolist()


def process_sequence(
    features: th.Tensor,
    lstm_states: tuple[th.Tensor, th.Tensor],
    episode_starts: th.Tensor,
    lstm: nn.LSTM,
) -> tuple[th.Tensor, tuple[th.Tensor, th.Tensor]]:
    """Run ``lstm`` over a flattened, sequence-major batch, resetting states at episode starts.

    Drop-in replacement for sb3-contrib's ``RecurrentActorCriticPolicy._process_sequence``.

    :param features: ``(n_seq * T, input_size)``, sequence-major (all steps of sequence 0 first)
    :param lstm_states: initial ``(h, c)``, each ``(num_layers, n_seq, hidden_size)``; ``n_seq`` is read
        from ``lstm_states[0].shape[1]``
    :param episode_starts: ``(n_seq * T,)`` (or any shape with that many elements), 1 where the step is the
        first of an episode: the state fed into that step is multiplied by ``1 - episode_start``
    :param lstm: a time-major ``nn.LSTM`` (``batch_first=False``)
    :return: the LSTM output ``(n_seq * T, output_size)`` in the same order, and the final ``(h, c)``
    """
    if getattr(lstm, "batch_first", False):
        raise ValueError("process_sequence needs a time-major LSTM; got an nn.LSTM with batch_first=True")
    n_seq = lstm_states[0].shape[1]
    if n_seq == 0 or features.shape[0] % n_seq != 0:
        raise ValueError(
            f"features has {features.shape[0]} rows, which is not a positive multiple of "
            f"n_seq={n_seq} (lstm_states[0].shape[1])"
        )
    if episode_starts.numel() != features.shape[0]:
        raise ValueError(
            f"episode_starts has {episode_starts.numel()} elements but features has {features.shape[0]} rows"
        )
    # (n_seq * T, F) -> (n_seq, T, F) -> (T, n_seq, F)
    features_sequence = features.reshape((n_seq, -1, lstm.input_size)).swapaxes(0, 1)
    starts = episode_starts.reshape((n_seq, -1)).swapaxes(0, 1)
    n_steps = features_sequence.shape[0]

    resets = reset_time_indices(starts)
    boundaries = sorted({0, *resets, n_steps})

    hidden, cell = lstm_states
    outputs = []
    for start, end in zip(boundaries[:-1], boundaries[1:], strict=True):
        if resets and start == resets[0]:
            resets.pop(0)
            keep = (1.0 - starts[start].to(hidden.dtype)).view(1, n_seq, 1)
            hidden, cell = keep * hidden, keep * cell
        output, (hidden, cell) = lstm(features_sequence[start:end], (hidden, cell))
        outputs.append(output)
    lstm_output = outputs[0] if len(outputs) == 1 else th.cat(outputs)
    # (T, n_seq, H) -> (n_seq * T, H)
    return th.flatten(lstm_output.transpose(0, 1), start_dim=0, end_dim=1), (hidden, cell)


class PaddedRNNStates(RNNStates):
    """``RNNStates`` of a padded training minibatch that also carry its padding mask.

    ``mask`` is a bool tensor over the padded, flattened batch (True at real steps). Code unaware of it sees
    plain ``RNNStates``; the fast policies use it to skip padded steps after the LSTM.
    """

    mask: th.Tensor

    def __new__(
        cls, pi: tuple[th.Tensor, ...], vf: tuple[th.Tensor, ...], mask: th.Tensor
    ) -> PaddedRNNStates:
        self = super().__new__(cls, pi, vf)
        self.mask = mask
        return self


class _SequenceOptionsMixin:
    """Makes a recurrent rollout buffer cut sequences every ``sequence_length`` steps and/or attach the
    padding mask to the LSTM states of each minibatch; with neither (the defaults) it is sb3-contrib's."""

    #: attach the padding mask to the minibatches' LSTM states (:class:`PaddedRNNStates`)
    padding_mask: bool = False
    #: None: sb3-contrib's sequences; L: also cut at every L-th step of each env's rollout
    sequence_length: int | None = None

    def _get_samples(self, *args: Any, **kwargs: Any) -> Any:
        if self.sequence_length is not None:  # sb3-contrib's get() calls _get_samples(batch_inds, env_change)
            batch_inds, env_change, *rest = args
            args = (batch_inds, self._cut_every_sequence_length(env_change), *rest)
        samples = super()._get_samples(*args, **kwargs)  # type: ignore[misc]
        if not self.padding_mask:
            return samples
        states = samples.lstm_states
        # Same threshold as RecurrentPPO.train().
        return samples._replace(lstm_states=PaddedRNNStates(states.pi, states.vf, samples.mask > 1e-8))

    def _cut_every_sequence_length(self, env_change: np.ndarray) -> np.ndarray:
        """``env_change`` (flattened env-major: row i is step i % buffer_size of an env) also set at every
        ``sequence_length``-th step of each env."""
        assert self.sequence_length is not None
        steps = np.arange(env_change.shape[0]) % self.buffer_size  # type: ignore[attr-defined]
        cuts = (steps % self.sequence_length == 0).reshape(env_change.shape)
        return np.maximum(env_change, cuts.astype(env_change.dtype))


class SequenceRecurrentRolloutBuffer(_SequenceOptionsMixin, RecurrentRolloutBuffer):
    """sb3-contrib's ``RecurrentRolloutBuffer`` with the ``sequence_length`` and ``padding_mask`` options."""


class SequenceRecurrentDictRolloutBuffer(_SequenceOptionsMixin, RecurrentDictRolloutBuffer):
    """sb3-contrib's ``RecurrentDictRolloutBuffer`` with the ``sequence_length`` and ``padding_mask`` options."""


class MaskedRecurrentRolloutBuffer(SequenceRecurrentRolloutBuffer):
    """sb3-contrib's ``RecurrentRolloutBuffer``, minibatches identical, states as :class:`PaddedRNNStates`."""

    padding_mask = True


class MaskedRecurrentDictRolloutBuffer(SequenceRecurrentDictRolloutBuffer):
    """sb3-contrib's ``RecurrentDictRolloutBuffer``, minibatches identical, states as :class:`PaddedRNNStates`."""

    padding_mask = True


def check_sequence_length(sequence_length: Any) -> int | None:
    """``sequence_length`` if it is None or a positive int, else a ValueError naming the problem."""
    if sequence_length is None:
        return None
    if isinstance(sequence_length, bool) or not isinstance(sequence_length, int | np.integer):
        raise ValueError(f"sequence_length must be a positive int or None, got {sequence_length!r}")
    if sequence_length < 1:
        raise ValueError(f"sequence_length must be >= 1, got {sequence_length}")
    return int(sequence_length)


def _replace_buffer(model: RecurrentPPO, masked: bool) -> None:
    """Swap ``model.rollout_buffer`` for a :class:`SequenceRecurrentRolloutBuffer` (or its Dict / masked
    variant): same sizes, same minibatches, same RNG use; an option the old buffer had is kept."""
    old = model.rollout_buffer
    if not isinstance(old, RecurrentRolloutBuffer | RecurrentDictRolloutBuffer):
        raise TypeError(f"needs a recurrent rollout buffer, got {type(old).__name__}")
    is_dict = isinstance(old, RecurrentDictRolloutBuffer)
    buffer_cls: type[RecurrentRolloutBuffer | RecurrentDictRolloutBuffer]
    if masked:
        buffer_cls = MaskedRecurrentDictRolloutBuffer if is_dict else MaskedRecurrentRolloutBuffer
    else:
        buffer_cls = SequenceRecurrentDictRolloutBuffer if is_dict else SequenceRecurrentRolloutBuffer
    new = buffer_cls(
        old.buffer_size,
        old.observation_space,
        old.action_space,
        old.hidden_state_shape,
        old.device,
        gae_lambda=old.gae_lambda,
        gamma=old.gamma,
        n_envs=old.n_envs,
    )
    new.sequence_length = getattr(old, "sequence_length", None)
    model.rollout_buffer = new


def use_padding_mask(model: RecurrentPPO) -> None:
    """Swap ``model.rollout_buffer`` for its masked variant (same sizes, same minibatches, same RNG use).

    With the policies of :mod:`sb3_rirl.networks.policies`, ``evaluate_actions`` then runs the MLP heads on the real
    steps only instead of on every padded step; other policies ignore the mask. Call it after
    ``_setup_model`` (which ``load`` runs again), e.g. at the end of an algorithm's ``_setup_model``.
    """
    if not getattr(model.rollout_buffer, "padding_mask", False):
        try:
            _replace_buffer(model, masked=True)
        except TypeError as error:
            raise TypeError(f"use_padding_mask {error}") from None


def use_sequence_length(model: RecurrentPPO, sequence_length: int | None) -> None:
    """Train ``model`` on sequences of at most ``sequence_length`` steps (truncated BPTT).

    sb3-contrib cuts a training minibatch into sequences at episode starts, env changes and the
    minibatch's own edges, so an LSTM runs (and back-propagates) through up to ``n_steps`` steps one after
    the other. With ``sequence_length = L`` the buffer also cuts at every L-th step of each env's rollout:
    each piece starts from the LSTM state stored at its first step during collection, like ML-Agents'
    ``sequence_length``. The minibatches hold the same steps; only the gradient is truncated, and the LSTM
    runs over many short sequences side by side instead of a few long ones (faster on CPU).
    ``None`` restores sb3-contrib's sequences. Call it after ``_setup_model``.
    """
    sequence_length = check_sequence_length(sequence_length)
    if not isinstance(model.rollout_buffer, _SequenceOptionsMixin):
        try:
            _replace_buffer(model, masked=False)
        except TypeError as error:
            raise TypeError(f"use_sequence_length {error}") from None
    buffer = model.rollout_buffer
    assert isinstance(buffer, _SequenceOptionsMixin)
    buffer.sequence_length = sequence_length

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
"""

from __future__ import annotations

from typing import Any

import torch as th
from sb3_contrib import RecurrentPPO
from sb3_contrib.common.recurrent.buffers import RecurrentDictRolloutBuffer, RecurrentRolloutBuffer
from sb3_contrib.common.recurrent.type_aliases import RNNStates
from torch import nn

__all__ = [
    "MaskedRecurrentDictRolloutBuffer",
    "MaskedRecurrentRolloutBuffer",
    "PaddedRNNStates",
    "process_sequence",
    "reset_time_indices",
    "use_padding_mask",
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


class _PaddingMaskMixin:
    """Makes a recurrent rollout buffer attach the padding mask to the LSTM states of each minibatch."""

    def _get_samples(self, *args: Any, **kwargs: Any) -> Any:
        samples = super()._get_samples(*args, **kwargs)  # type: ignore[misc]
        states = samples.lstm_states
        # Same threshold as RecurrentPPO.train().
        return samples._replace(lstm_states=PaddedRNNStates(states.pi, states.vf, samples.mask > 1e-8))


class MaskedRecurrentRolloutBuffer(_PaddingMaskMixin, RecurrentRolloutBuffer):
    """sb3-contrib's ``RecurrentRolloutBuffer``, minibatches identical, states as :class:`PaddedRNNStates`."""


class MaskedRecurrentDictRolloutBuffer(_PaddingMaskMixin, RecurrentDictRolloutBuffer):
    """sb3-contrib's ``RecurrentDictRolloutBuffer``, minibatches identical, states as :class:`PaddedRNNStates`."""


def use_padding_mask(model: RecurrentPPO) -> None:
    """Swap ``model.rollout_buffer`` for its masked variant (same sizes, same minibatches, same RNG use).

    With the policies of :mod:`sb3_rirl.networks.policies`, ``evaluate_actions`` then runs the MLP heads on the real
    steps only instead of on every padded step; other policies ignore the mask. Call it after
    ``_setup_model`` (which ``load`` runs again), e.g. at the end of an algorithm's ``_setup_model``.
    """
    old = model.rollout_buffer
    if not isinstance(old, RecurrentRolloutBuffer | RecurrentDictRolloutBuffer):
        raise TypeError(f"use_padding_mask needs a recurrent rollout buffer, got {type(old).__name__}")
    if isinstance(old, MaskedRecurrentRolloutBuffer | MaskedRecurrentDictRolloutBuffer):
        return
    buffer_cls = (
        MaskedRecurrentDictRolloutBuffer
        if isinstance(old, RecurrentDictRolloutBuffer)
        else MaskedRecurrentRolloutBuffer
    )
    model.rollout_buffer = buffer_cls(
        old.buffer_size,
        old.observation_space,
        old.action_space,
        old.hidden_state_shape,
        old.device,
        gae_lambda=old.gae_lambda,
        gamma=old.gamma,
        n_envs=old.n_envs,
    )

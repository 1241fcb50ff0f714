"""Recurrent actor-critic policies that use the fast, exact LSTM path of :mod:`sb3_rirl.networks.recurrent`.

They are sb3-contrib's recurrent policies with ``_process_sequence`` replaced by
:func:`sb3_rirl.networks.recurrent.process_sequence` (same defaults, parameters and state dict), so they plug into
``RecurrentPPO`` and load weights saved from the stock classes. The only other change is opt-in: with
:func:`sb3_rirl.networks.recurrent.use_padding_mask`, ``evaluate_actions`` skips padded steps after the LSTM::

    import copy
    from sb3_contrib import RecurrentPPO
    from sb3_rirl.networks.policies import MlpLstmPolicy, PAPER_POLICY_KWARGS
    from sb3_rirl.networks.recurrent import use_padding_mask

    model = RecurrentPPO(MlpLstmPolicy, env, policy_kwargs=copy.deepcopy(PAPER_POLICY_KWARGS))
    use_padding_mask(model)  # optional
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol, cast

import torch as th
from sb3_contrib.common.recurrent.policies import (
    RecurrentActorCriticCnnPolicy,
    RecurrentActorCriticPolicy,
    RecurrentMultiInputActorCriticPolicy,
)
from sb3_contrib.common.recurrent.type_aliases import RNNStates
from stable_baselines3.common.policies import BasePolicy
from torch import nn

from sb3_rirl.networks.recurrent import process_sequence

__all__ = [
    "PAPER_POLICY_KWARGS",
    "POLICY_ALIASES",
    "CnnLstmPolicy",
    "FastSequenceMixin",
    "MlpLstmPolicy",
    "MultiInputLstmPolicy",
]

#: Policy sizes of the RIRL paper: an LSTM of 128 units, then three 512-unit layers for the actor and the
#: critic. The policy classes keep sb3-contrib's defaults; algorithms apply these when the user passes no
#: ``policy_kwargs``. Treat it as read-only: copy it (``copy.deepcopy``) before changing anything.
PAPER_POLICY_KWARGS: dict[str, Any] = {
    "net_arch": {"pi": [512, 512, 512], "vf": [512, 512, 512]},
    "lstm_hidden_size": 128,
}


def _scatter_rows(values: th.Tensor, mask: th.Tensor) -> th.Tensor:
    """Rows of ``values`` placed at the True positions of ``mask``, zeros elsewhere (differentiable)."""
    out = values.new_zeros((mask.shape[0], *values.shape[1:]))
    out[mask] = values
    return out


if TYPE_CHECKING:
    # For the type checker the mixin is the policy it is mixed into, so that its overrides are checked against
    # (and its ``super()`` calls resolve to) sb3-contrib's; at run time it derives from ``object`` only.
    _PolicyBase = RecurrentActorCriticPolicy
else:
    _PolicyBase = object


class _ProcessSequence(Protocol):
    """``RecurrentActorCriticPolicy._process_sequence`` as sb3-contrib annotates it: its return annotation says
    two tensors, but it returns the output and the ``(h, c)`` tuple, as ``process_sequence`` does."""

    def __call__(
        self,
        features: th.Tensor,
        lstm_states: tuple[th.Tensor, th.Tensor],
        episode_starts: th.Tensor,
        lstm: nn.LSTM,
    ) -> tuple[th.Tensor, th.Tensor]: ...


class FastSequenceMixin(_PolicyBase):
    """Replaces sb3-contrib's per-time-step LSTM loop by :func:`~sb3_rirl.networks.recurrent.process_sequence`.

    Put it first in the bases of a ``RecurrentActorCriticPolicy`` subclass. When the LSTM states of a
    training minibatch carry its padding mask (:class:`~sb3_rirl.networks.recurrent.PaddedRNNStates`, from the
    buffers installed by :func:`~sb3_rirl.networks.recurrent.use_padding_mask`), ``evaluate_actions`` also runs the
    MLP heads on the real steps only and returns zeros at padded steps (which ``RecurrentPPO.train`` masks).
    """

    _process_sequence = staticmethod(cast(_ProcessSequence, process_sequence))

    # sb3-contrib's signature (which adds the LSTM states to SB3's ``ActorCriticPolicy.evaluate_actions``)
    def evaluate_actions(  # type: ignore[override]
        self, obs: th.Tensor, actions: th.Tensor, lstm_states: RNNStates, episode_starts: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """``RecurrentActorCriticPolicy.evaluate_actions``, skipping padded steps after the LSTM.

        As from sb3-contrib's (whose annotation omits the case), the entropy is None for a distribution without
        one; ``RecurrentPPO.train`` handles that.
        """
        mask = getattr(lstm_states, "mask", None)
        if mask is None or bool(mask.all()):
            return super().evaluate_actions(obs, actions, lstm_states, episode_starts)
        features = self.extract_features(obs)
        if self.share_features_extractor:
            assert isinstance(features, th.Tensor), "a shared features extractor returns one tensor"
            pi_features, vf_features = features, features
        else:
            pi_features, vf_features = features
        pi_states, vf_states = lstm_states
        assert len(pi_states) == 2 and len(vf_states) == 2, "LSTM states are (h, c) pairs"
        latent_pi, _ = self._process_sequence(pi_features, pi_states, episode_starts, self.lstm_actor)
        if self.lstm_critic is not None:
            latent_vf, _ = self._process_sequence(vf_features, vf_states, episode_starts, self.lstm_critic)
        elif self.shared_lstm:
            latent_vf = latent_pi.detach()
        else:
            assert self.critic is not None, "without a critic LSTM the policy has a linear critic"
            latent_vf = self.critic(vf_features)

        latent_pi = self.mlp_extractor.forward_actor(latent_pi[mask])
        latent_vf = self.mlp_extractor.forward_critic(latent_vf[mask])
        distribution = self._get_action_dist_from_latent(latent_pi)
        log_prob = distribution.log_prob(actions[mask])
        entropy = distribution.entropy()
        values = self.value_net(latent_vf)
        return (
            _scatter_rows(values, mask),
            _scatter_rows(log_prob, mask),
            # sb3-contrib annotates the entropy as a tensor; it is None for distributions without one
            cast(th.Tensor, None if entropy is None else _scatter_rows(entropy, mask)),
        )


class MlpLstmPolicy(FastSequenceMixin, RecurrentActorCriticPolicy):
    """sb3-contrib's ``MlpLstmPolicy`` with the fast sequence path."""


class CnnLstmPolicy(FastSequenceMixin, RecurrentActorCriticCnnPolicy):
    """sb3-contrib's ``CnnLstmPolicy`` with the fast sequence path."""


class MultiInputLstmPolicy(FastSequenceMixin, RecurrentMultiInputActorCriticPolicy):
    """sb3-contrib's ``MultiInputLstmPolicy`` with the fast sequence path."""


#: Name -> class, in the form of SB3's ``policy_aliases`` (so ``"MlpLstmPolicy"`` selects the fast one).
POLICY_ALIASES: dict[str, type[BasePolicy]] = {
    "MlpLstmPolicy": MlpLstmPolicy,
    "CnnLstmPolicy": CnnLstmPolicy,
    "MultiInputLstmPolicy": MultiInputLstmPolicy,
}

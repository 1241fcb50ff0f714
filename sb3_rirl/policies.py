"""Recurrent actor-critic policies that use the fast, exact LSTM path of :mod:`sb3_rirl.recurrent`.

They are sb3-contrib's recurrent policies with ``_process_sequence`` replaced by
:func:`sb3_rirl.recurrent.process_sequence` (same defaults, parameters and state dict), so they plug into
``RecurrentPPO`` and load weights saved from the stock classes. The only other change is opt-in: with
:func:`sb3_rirl.recurrent.use_padding_mask`, ``evaluate_actions`` skips padded steps after the LSTM::

    import copy
    from sb3_contrib import RecurrentPPO
    from sb3_rirl.policies import MlpLstmPolicy, PAPER_POLICY_KWARGS
    from sb3_rirl.recurrent import use_padding_mask

    model = RecurrentPPO(MlpLstmPolicy, env, policy_kwargs=copy.deepcopy(PAPER_POLICY_KWARGS))
    use_padding_mask(model)  # optional
"""

from __future__ import annotations

from typing import Any

import torch as th
from sb3_contrib.common.recurrent.policies import (
    RecurrentActorCriticCnnPolicy,
    RecurrentActorCriticPolicy,
    RecurrentMultiInputActorCriticPolicy,
)
from sb3_contrib.common.recurrent.type_aliases import RNNStates
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import PyTorchObs

from sb3_rirl.recurrent import process_sequence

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


class FastSequenceMixin:
    """Replaces sb3-contrib's per-time-step LSTM loop by :func:`~sb3_rirl.recurrent.process_sequence`.

    Put it first in the bases of a ``RecurrentActorCriticPolicy`` subclass. When the LSTM states of a
    training minibatch carry its padding mask (:class:`~sb3_rirl.recurrent.PaddedRNNStates`, from the
    buffers installed by :func:`~sb3_rirl.recurrent.use_padding_mask`), ``evaluate_actions`` also runs the
    MLP heads on the real steps only and returns zeros at padded steps (which ``RecurrentPPO.train`` masks).
    """

    _process_sequence = staticmethod(process_sequence)

    def evaluate_actions(
        self, obs: PyTorchObs, actions: th.Tensor, lstm_states: RNNStates, episode_starts: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor | None]:
        """``RecurrentActorCriticPolicy.evaluate_actions``, skipping padded steps after the LSTM."""
        mask = getattr(lstm_states, "mask", None)
        if mask is None or bool(mask.all()):
            return super().evaluate_actions(obs, actions, lstm_states, episode_starts)  # type: ignore[misc]
        policy: RecurrentActorCriticPolicy = self  # type: ignore[assignment]
        features = policy.extract_features(obs)
        pi_features, vf_features = (features, features) if policy.share_features_extractor else features
        latent_pi, _ = policy._process_sequence(
            pi_features, lstm_states.pi, episode_starts, policy.lstm_actor
        )
        if policy.lstm_critic is not None:
            latent_vf, _ = policy._process_sequence(
                vf_features, lstm_states.vf, episode_starts, policy.lstm_critic
            )
        elif policy.shared_lstm:
            latent_vf = latent_pi.detach()
        else:
            latent_vf = policy.critic(vf_features)

        latent_pi = policy.mlp_extractor.forward_actor(latent_pi[mask])
        latent_vf = policy.mlp_extractor.forward_critic(latent_vf[mask])
        distribution = policy._get_action_dist_from_latent(latent_pi)
        log_prob = distribution.log_prob(actions[mask])
        entropy = distribution.entropy()
        values = policy.value_net(latent_vf)
        return (
            _scatter_rows(values, mask),
            _scatter_rows(log_prob, mask),
            None if entropy is None else _scatter_rows(entropy, mask),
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

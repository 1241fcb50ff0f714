"""What the mixins (the adversarial core and the imitation options) need of the algorithm they are mixed
into, declared once.

The mixins sit before an SB3 on-policy algorithm in the MRO (``class RIRL(ImitationMixin, RecurrentPPO)``)
and call its hooks through ``super()``. A ``typing.Protocol`` can list the attributes but cannot type
``super()`` calls, so for the type checker :class:`HostAlgorithm` is SB3's ``OnPolicyAlgorithm`` plus the
PPO attributes the mixins read; at run time it is ``object`` and adds nothing to the MRO.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

__all__ = ["HostAlgorithm"]

if TYPE_CHECKING:
    from typing import Any

    from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

    class HostAlgorithm(OnPolicyAlgorithm):
        """The host as the type checker sees it: ``OnPolicyAlgorithm``, PPO's settings and RecurrentPPO's
        LSTM states (read only when the policy is recurrent)."""

        n_epochs: int
        _last_lstm_states: Any  # RecurrentPPO's RNNStates (None before the first rollout)
else:
    HostAlgorithm = object

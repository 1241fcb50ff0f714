"""sb3-contrib's ``RecurrentPPO`` with one option more: ``sequence_length`` (truncated BPTT).

With ``sequence_length=None`` (the default) it is sb3-contrib's class, step for step. With ``sequence_length=L``
training cuts every rollout into sequences of at most ``L`` steps, each started from the LSTM state stored
when it was collected (:func:`sb3_rirl.networks.recurrent.use_sequence_length`), as ML-Agents'
``network_settings.memory.sequence_length`` does. ``RIRL`` and the ``ppo_lstm`` entry of
:data:`sb3_rirl.algos.ALGOS` derive from it, so ``-params sequence_length:32`` means the same for both.
"""

from __future__ import annotations

from typing import Any

from sb3_contrib import RecurrentPPO as ContribRecurrentPPO

from sb3_rirl.networks.recurrent import check_sequence_length, use_sequence_length

__all__ = ["RecurrentPPO"]


class RecurrentPPO(ContribRecurrentPPO):
    """``sb3_contrib.RecurrentPPO`` plus ``sequence_length``.

    :param sequence_length: None (default): sb3-contrib's sequences, cut only at episode starts, env changes
        and minibatch edges; an int L >= 1: also cut at every L-th step of each env's rollout, so gradients
        flow back at most L steps and the LSTM runs over many short sequences side by side (faster on CPU)
    :param kwargs: every argument of ``sb3_contrib.RecurrentPPO``
    """

    #: class default, so that models saved without the option load as sb3-contrib's
    sequence_length: int | None = None

    def __init__(
        self,
        policy: Any,
        env: Any,
        *args: Any,
        sequence_length: int | None = None,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        # mypy: *args could reach the base's last positional parameter, _init_setup_model
        super().__init__(policy, env, *args, _init_setup_model=False, **kwargs)  # type: ignore[misc]
        self.sequence_length = check_sequence_length(sequence_length)
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        super()._setup_model()
        if self.sequence_length is not None:
            use_sequence_length(self, self.sequence_length)

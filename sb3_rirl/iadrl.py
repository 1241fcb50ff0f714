"""IADRL: PPO trained on ``mu * r_env + (1 - mu) * r_im`` with a feed-forward discriminator (no memory).

The RIRL paper's "RL and IL combined method without the LSTM layers" (its ref [17]). For the paper's fair
comparison the actor and critic default to three 512-unit layers, like RIRL's (which adds an LSTM of 128).
"""

from __future__ import annotations

from typing import Any, ClassVar, TypeVar

from stable_baselines3 import PPO
from stable_baselines3.common.type_aliases import MaybeCallback

from sb3_rirl.cloning import ImitationMixin
from sb3_rirl.networks.discriminator import MlpDiscriminator

__all__ = ["IADRL", "MLP_PAPER_POLICY_KWARGS"]

SelfIADRL = TypeVar("SelfIADRL", bound="IADRL")

#: Actor and critic of three 512-unit layers (the paper's sizes without the LSTM).
MLP_PAPER_POLICY_KWARGS: dict[str, Any] = {"net_arch": {"pi": [512, 512, 512], "vf": [512, 512, 512]}}


class IADRL(ImitationMixin, PPO):
    """PPO with an MLP discriminator and the mixed reward ``mu * r_env + (1 - mu) * r_im``.

    Arguments as :class:`~sb3_rirl.rirl.RIRL` (``discriminator_kwargs`` without the LSTM and window keys:
    the MLP D trains on single transitions, 512 per class per update by default), plus every argument of
    ``stable_baselines3.PPO``. ``policy_kwargs=None`` gives three 512-unit layers for actor and critic.
    """

    discriminator_class = MlpDiscriminator
    default_policy_kwargs: ClassVar[dict[str, Any]] = MLP_PAPER_POLICY_KWARGS

    def learn(
        self: SelfIADRL,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str = "IADRL",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfIADRL:
        return super().learn(
            total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar
        )

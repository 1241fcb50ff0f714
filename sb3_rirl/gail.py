"""GAIL: PPO trained on the discriminator reward only (IADRL with ``mu`` fixed at 0)."""

from __future__ import annotations

import os
from typing import Any, ClassVar, TypeVar

from stable_baselines3 import PPO
from stable_baselines3.common.type_aliases import MaybeCallback

from sb3_rirl.cloning import ImitationMixin
from sb3_rirl.demos import Demonstrations
from sb3_rirl.iadrl import MLP_PAPER_POLICY_KWARGS
from sb3_rirl.networks.discriminator import MlpDiscriminator

__all__ = ["GAIL"]

SelfGAIL = TypeVar("SelfGAIL", bound="GAIL")


class GAIL(ImitationMixin, PPO):
    """Generative Adversarial Imitation Learning (Ho & Ermon 2016) on SB3's PPO, with an MLP discriminator.

    The env reward is ignored for learning (``mu = 0``; ``rollout/ep_rew_mean`` still reports it). Takes the
    arguments of :class:`~sb3_rirl.iadrl.IADRL` except ``mu``; use IADRL for a mixed reward.
    """

    discriminator_class = MlpDiscriminator
    default_policy_kwargs: ClassVar[dict[str, Any]] = MLP_PAPER_POLICY_KWARGS

    def __init__(
        self,
        policy: Any,
        env: Any,
        *args: Any,
        demonstrations: Demonstrations | str | os.PathLike[str] | None = None,
        **kwargs: Any,
    ) -> None:
        if "mu" in kwargs:
            raise TypeError("GAIL learns from the discriminator reward only (mu = 0); use IADRL to set mu")
        super().__init__(policy, env, *args, demonstrations=demonstrations, mu=0.0, **kwargs)

    def learn(
        self: SelfGAIL,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str = "GAIL",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfGAIL:
        return super().learn(
            total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar
        )

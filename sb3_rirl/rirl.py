"""RIRL: Recurrent Imitation and Reinforcement Learning (RecurrentPPO + an LSTM GAIL discriminator).

The policy is sb3-contrib's RecurrentPPO with the fast sequence path of :mod:`sb3_rirl.networks.policies`; the
reward is ``mu * r_env + (1 - mu) * log D(a_t, O_t)`` with D an LSTM discriminator (paper eqs 1-4). All the
adversarial machinery lives in :class:`~sb3_rirl.gail_recurrent.AdversarialMixin`, the imitation options
(BC warm start, BC auxiliary loss, DAgger) in :class:`~sb3_rirl.cloning.ImitationMixin`, which builds on it.
"""

from __future__ import annotations

import copy
from typing import Any, ClassVar, TypeVar

from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import MaybeCallback

from sb3_rirl.cloning import ImitationMixin
from sb3_rirl.networks.discriminator import RecurrentDiscriminator
from sb3_rirl.networks.policies import PAPER_POLICY_KWARGS, POLICY_ALIASES
from sb3_rirl.recurrent_ppo import RecurrentPPO

__all__ = ["RIRL"]

SelfRIRL = TypeVar("SelfRIRL", bound="RIRL")


class RIRL(ImitationMixin, RecurrentPPO):
    """RecurrentPPO trained on ``mu * r_env + (1 - mu) * r_im`` with a recurrent discriminator.

    :param policy: ``"MlpLstmPolicy"`` / ``"MultiInputLstmPolicy"`` (the fast sb3_rirl classes) or a class
    :param env: the training env (a VecEnv, a gymnasium Env or a registered id)
    :param demonstrations: Demonstrations, a path to a saved dataset, or None (record with the env's
        registered scripted expert at the first ``learn()``)
    :param mu: weight of the env reward in [0, 1] (paper: 0.1; 1 is RecurrentPPO, 0 is recurrent GAIL)
    :param reward_form: ``"log_d"`` (paper), ``"neg_log_1m_d"`` or ``"logit"``
    :param imitation_reward_clip: clip r_im to ``[-c, c]`` (None: off)
    :param normalize_imitation_reward: standardise r_im with running statistics
    :param n_demo_episodes: episodes recorded when ``demonstrations`` is None
    :param demo_noise: action noise of the expert that records them (0, the default: none)
    :param discriminator_kwargs: see :class:`~sb3_rirl.gail_recurrent.DiscriminatorConfig` (default: LSTM 128,
        two 128-unit layers, Adam 3e-4, 4 updates of 16 windows of 32 steps per rollout)
    :param bc_warm_start: ``None`` (default, off), ``True`` or a dict: behaviour-cloning warm start of the
        LSTM policy on the demonstrations at the first ``learn()`` (see
        :class:`~sb3_rirl.cloning.WarmStartConfig`)
    :param bc_coef: weight of the behaviour-cloning updates after each PPO update (0, the default: off);
        with ``bc_anneal_steps``, ``bc_batch_size``, ``bc_window_length`` and ``bc_n_updates`` (see
        :class:`~sb3_rirl.cloning.ImitationMixin`)
    :param dagger: ``False`` (default), ``True`` or a dict: label the learner's own states with the env's
        registered expert and add them to the behaviour-cloning updates (needs ``bc_coef > 0``)
    :param policy_kwargs: None gives the paper's sizes (LSTM 128, three 512-unit layers for actor and critic)
    :param kwargs: every other argument of ``sb3_contrib.RecurrentPPO`` (n_steps, batch_size, seed, ...) and
        ``sequence_length`` (truncated BPTT, see :class:`sb3_rirl.recurrent_ppo.RecurrentPPO`)
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {**RecurrentPPO.policy_aliases, **POLICY_ALIASES}
    discriminator_class = RecurrentDiscriminator
    default_policy_kwargs: ClassVar[dict[str, Any]] = copy.deepcopy(PAPER_POLICY_KWARGS)

    def learn(
        self: SelfRIRL,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str = "RIRL",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfRIRL:
        return super().learn(
            total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar
        )

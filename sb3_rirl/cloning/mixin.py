"""The imitation options built on the adversarial core: ``class RIRL(ImitationMixin, RecurrentPPO)``."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import torch as th
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.type_aliases import MaybeCallback
from stable_baselines3.common.utils import update_learning_rate
from stable_baselines3.common.vec_env import VecEnv

from sb3_rirl import experts
from sb3_rirl.cloning.config import WarmStartConfig, bc_coefficient, resolve_dagger, resolve_warm_start
from sb3_rirl.cloning.dagger import DaggerMemory, DaggerRecorder
from sb3_rirl.cloning.losses import (
    SequenceBatch,
    bc_gradient_step,
    behavior_clone,
    concat_batches,
    demo_windows,
)
from sb3_rirl.common.seeding import derive_seed
from sb3_rirl.common.utils import is_int, is_number
from sb3_rirl.demos import Demonstrations
from sb3_rirl.gail_recurrent import AdversarialMixin

__all__ = ["ImitationMixin"]


class ImitationMixin(AdversarialMixin):
    """The adversarial core plus the imitation options: BC warm start, BC auxiliary loss and DAgger
    relabelling (see :mod:`sb3_rirl.cloning`). RIRL, IADRL and GAIL are this mixin on their base algorithm.

    :param bc_warm_start: ``None``/``False`` (off), ``True`` (defaults) or a dict of :class:`WarmStartConfig`
    :param bc_coef: weight of the auxiliary BC updates after each PPO update (0: off); it scales BC's Adam
        step size relative to the PPO learning rate
    :param bc_anneal_steps: anneal ``bc_coef`` linearly to 0 over that many timesteps (0/None: constant)
    :param bc_batch_size: windows (recurrent policies) or transitions (feed-forward ones) per BC step;
        ``None``: 16 windows or 512 transitions
    :param bc_window_length: steps per auxiliary window (recurrent policies; 1 for feed-forward ones);
        ``None``: 32, or ``n_steps`` when shorter
    :param bc_n_updates: auxiliary gradient steps after each PPO update (``None``: ``n_epochs``)
    :param dagger: ``None``/``False`` (off), ``True`` or a dict of :class:`DaggerConfig`: label the learner's
        states with the env's registered expert and train on them in the auxiliary loss
    :param kwargs: the adversarial core's arguments (:class:`~sb3_rirl.gail_recurrent.AdversarialMixin`),
        then every argument of the base algorithm
    """

    def __init__(
        self,
        policy: Any,
        env: Any,
        *args: Any,
        bc_warm_start: bool | dict[str, Any] | None = None,
        bc_coef: float = 0.0,
        bc_anneal_steps: int | None = None,
        bc_batch_size: int | None = None,
        bc_window_length: int | None = None,
        bc_n_updates: int | None = None,
        dagger: bool | dict[str, Any] | None = False,
        **kwargs: Any,
    ) -> None:
        self.bc_warm_start = bc_warm_start
        self.bc_coef = bc_coef
        self.bc_anneal_steps = bc_anneal_steps
        self.bc_batch_size = bc_batch_size
        self.bc_window_length = bc_window_length
        self.bc_n_updates = bc_n_updates
        self.dagger = dagger
        self.bc_warm_started = False
        self._bc_rng: np.random.Generator | None = None
        self._dagger_expert: Any = None
        self._dagger_expert_env: Any = None
        super().__init__(policy, env, *args, **kwargs)

    # ------------------------------------------------------------------ set-up
    def _bc_is_recurrent(self) -> bool:
        policy_class = self.policy_class
        return isinstance(getattr(self, "policy", None), RecurrentActorCriticPolicy) or (
            isinstance(policy_class, type) and issubclass(policy_class, RecurrentActorCriticPolicy)
        )

    def _check_bc_arguments(self) -> None:
        self._warm_start_config = resolve_warm_start(self.bc_warm_start)
        self._dagger_config = resolve_dagger(self.dagger)
        if not is_number(self.bc_coef) or not float(self.bc_coef) >= 0 or not math.isfinite(self.bc_coef):
            raise ValueError(f"bc_coef must be a finite number >= 0, got {self.bc_coef!r}")
        anneal = self.bc_anneal_steps
        integral = is_int(anneal) or (is_number(anneal) and float(anneal or 0).is_integer())
        if anneal is not None and (not integral or float(anneal) < 0):
            raise ValueError(f"bc_anneal_steps must be None or an integer >= 0, got {anneal!r}")
        recurrent = self._bc_is_recurrent()

        def resolved(name: str, value: int | None, default: int) -> int:
            if value is not None and (not is_int(value) or value < 1):
                raise ValueError(f"{name} must be None or a positive integer, got {value!r}")
            return int(default if value is None else value)

        self._bc_batch_size = resolved("bc_batch_size", self.bc_batch_size, 16 if recurrent else 512)
        self._bc_window_length = resolved(
            "bc_window_length", self.bc_window_length, min(32, int(self.n_steps)) if recurrent else 1
        )
        self._bc_n_updates = resolved("bc_n_updates", self.bc_n_updates, int(self.n_epochs))
        if not recurrent and self._bc_window_length != 1:
            raise ValueError("bc_window_length must be 1 (or None) for a feed-forward policy")
        if self._dagger_config is not None:
            if float(self.bc_coef) == 0.0:
                raise ValueError(
                    "dagger needs bc_coef > 0: the expert's labels train the policy through the BC auxiliary loss"
                )
            if self._bc_window_length > self.n_steps:
                raise ValueError(
                    f"bc_window_length ({self._bc_window_length}) must be <= n_steps ({self.n_steps}) with "
                    "dagger: learner windows are cut from one rollout"
                )
            if (
                self.env is not None
                and experts.get_expert(experts.env_id(self.env), self._dagger_expert_name) is None
            ):
                raise ValueError(self._no_expert_message())

    @property
    def _dagger_expert_name(self) -> str:
        return self._dagger_config.expert if self._dagger_config is not None else experts.DEFAULT_EXPERT

    def _no_expert_message(self) -> str:
        env_id = None if self.env is None else experts.env_id(self.env)
        name = self._dagger_expert_name
        return (
            f"dagger needs the env's registered {name} expert to label the learner's states, but env "
            f"{env_id!r} has none (ids with one: {experts.registered_experts(name)}); register one with "
            "sb3_rirl.experts.register_expert(env_id, factory, name=...) or set dagger=False"
        )

    def _bc_seed(self, stream: int) -> int:
        return derive_seed(self.seed, 0xBC, stream)

    def _setup_model(self) -> None:
        self._check_bc_arguments()
        super()._setup_model()
        if self._bc_rng is None:
            self._bc_rng = np.random.default_rng(self._bc_seed(1))
        self.bc_optimizer = (
            th.optim.Adam(self.policy.parameters(), lr=1e-3) if float(self.bc_coef) > 0 else None
        )
        self._dagger_memory = DaggerMemory(self._dagger_config.n_rollouts) if self._dagger_config else None
        self._dagger_recorder: DaggerRecorder | None = None

    def _bc_demonstrations(self) -> Demonstrations:
        demos = self.expert_demonstrations
        if demos is None:
            raise RuntimeError("behaviour cloning needs the demonstrations, resolved at learn()")
        return demos

    # ------------------------------------------------------------------ SB3 hooks
    def _setup_learn(self, *args: Any, **kwargs: Any) -> tuple[int, BaseCallback]:
        if self._dagger_config is not None:
            self._bind_dagger_expert()  # before the callbacks are set up
        result = super()._setup_learn(*args, **kwargs)
        if self._warm_start_config is not None and not self.bc_warm_started:
            self.warm_start()
        return result

    def _bind_dagger_expert(self) -> None:
        if self._dagger_expert is not None and self._dagger_expert_env is self.env:
            return
        factory = (
            None
            if self.env is None
            else experts.get_expert(experts.env_id(self.env), self._dagger_expert_name)
        )
        if factory is None:
            raise ValueError(self._no_expert_message())
        self._dagger_expert = factory(self.env, seed=self._bc_seed(2), noise=0.0)
        self._dagger_expert_env = self.env
        self._dagger_recorder = None

    def _init_callback(self, callback: MaybeCallback, progress_bar: bool = False) -> BaseCallback:
        if self._dagger_config is not None:
            if self._dagger_recorder is None:
                self._dagger_recorder = DaggerRecorder(self._dagger_expert)
            callbacks = callback if isinstance(callback, list) else ([] if callback is None else [callback])
            callback = [self._dagger_recorder, *callbacks]
        return super()._init_callback(callback, progress_bar)

    def collect_rollouts(
        self, env: VecEnv, callback: BaseCallback, rollout_buffer: RolloutBuffer, n_rollout_steps: int
    ) -> bool:
        if not super().collect_rollouts(env, callback, rollout_buffer, n_rollout_steps):
            return False
        if self._dagger_config is not None:
            recorder = self._dagger_recorder
            assert recorder is not None and self._dagger_memory is not None
            if recorder.n_recorded != rollout_buffer.buffer_size:
                raise RuntimeError(
                    f"the DAgger recorder saw {recorder.n_recorded} steps for a rollout of "
                    f"{rollout_buffer.buffer_size}; collect_rollouts must run inside learn()"
                )
            self._dagger_memory.add(rollout_buffer, recorder.labels)
            self.logger.record("bc/dagger_expert_seconds", recorder.expert_seconds)
        return True

    def train(self) -> None:
        super().train()
        if float(self.bc_coef) > 0:
            self.train_behavior_cloning()

    def _excluded_save_params(self) -> list[str]:
        return [
            *super()._excluded_save_params(),
            "bc_optimizer",
            "_dagger_expert",
            "_dagger_expert_env",
            "_dagger_recorder",
            "_dagger_memory",
            "_warm_start_config",
            "_dagger_config",
        ]

    # ------------------------------------------------------------------ the updates
    def warm_start(self) -> dict[str, float]:
        """Run the BC warm start now (``learn()`` does it once); logs ``bc/warm_start_*``."""
        cfg = self._warm_start_config or WarmStartConfig()
        start = time.perf_counter()
        demos = self._bc_demonstrations()
        assert self._bc_rng is not None
        stats = behavior_clone(
            self.policy,
            demos,
            cfg,
            self._bc_rng,
            self.device,
            gamma=float(self.gamma),
            reward_scale=float(self.mu),
            vf_coef=float(self.vf_coef),
            max_grad_norm=self.max_grad_norm,
            obs_fn=self._expert_observations,
        )
        self.bc_warm_started = True
        stats["seconds"] = time.perf_counter() - start
        log_std = getattr(self.policy, "log_std", None)
        if isinstance(log_std, th.Tensor):
            stats["log_std"] = float(log_std.mean().item())
        if getattr(self, "_logger", None) is not None:  # set up by learn()
            for key, value in stats.items():
                self.logger.record(f"bc/warm_start_{key}", value)
        if self.verbose >= 1:
            print(f"BC warm start: {int(stats['gradient_steps'])} steps, NLL {stats['loss']:.3f}")
        return stats

    def _bc_batch(self) -> SequenceBatch:
        assert self._bc_rng is not None
        n, length = self._bc_batch_size, self._bc_window_length
        memory = self._dagger_memory
        n_dagger = 0
        if memory is not None and len(memory) > 0 and self._dagger_config is not None:
            n_dagger = min(n, max(1, round(self._dagger_config.fraction * n)))
        parts = []
        if n - n_dagger > 0:
            parts.append(
                demo_windows(
                    self._bc_demonstrations(), n - n_dagger, length, self._bc_rng, self._expert_observations
                )
            )
        if n_dagger > 0:
            assert memory is not None
            parts.append(memory.windows(n_dagger, length, self._bc_rng))
        if not isinstance(self.policy, RecurrentActorCriticPolicy):
            return concat_batches(parts, None)
        lstm = self.policy.lstm_actor
        return concat_batches(parts, (lstm.num_layers, lstm.hidden_size))

    def train_behavior_cloning(self) -> None:
        """The auxiliary BC updates (after PPO's): ``bc_n_updates`` steps at ``coef(t) * lr_ppo``."""
        coef = bc_coefficient(float(self.bc_coef), self.bc_anneal_steps, self.num_timesteps)
        self.logger.record("bc/coef", coef)
        if coef == 0.0:
            return
        assert self.bc_optimizer is not None
        learning_rate = coef * float(self.lr_schedule(self._current_progress_remaining))
        update_learning_rate(self.bc_optimizer, learning_rate)
        self.policy.set_training_mode(True)
        losses = [
            bc_gradient_step(
                self.policy,
                self.bc_optimizer,
                self._bc_batch(),
                self.device,
                self.max_grad_norm,
            )[0]
            for _ in range(self._bc_n_updates)
        ]
        self.policy.set_training_mode(False)
        self.logger.record("bc/loss", float(np.mean(losses)))
        self.logger.record("bc/learning_rate", learning_rate)

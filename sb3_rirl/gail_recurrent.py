"""The adversarial core shared by RIRL, IADRL and GAIL (the role of imitation's ``adversarial/common.py``).

One training iteration (after the base class has filled the rollout buffer with env rewards)::

    env_r      = the env rewards copied at every on_step (EnvRewardRecorder), before SB3's time-out bootstrap
    bootstrap  = buffer.rewards - env_r          # gamma * V(s_T) on truncated steps, 0 elsewhere
    train D    : policy windows from the buffer vs expert windows from the demonstrations
    r_im       = reward_form(D's logits on the whole buffer)      # D state carried per env across rollouts
    rewards    = mu * env_r + (1 - mu) * r_im + bootstrap
    GAE        : recomputed with last values recomputed from the model (RecurrentPPO's are stale)

Reward forms, with ``D = sigmoid(logit)`` the probability that a step is the expert's (D -> 1 on expert data):

- ``"log_d"`` (the paper's, default): ``log D <= 0``, a per-step *penalty*: it favours ending episodes early;
- ``"neg_log_1m_d"`` (ML-Agents, imitation): ``-log(1 - D) >= 0``, a per-step *bonus*: it favours survival;
- ``"logit"``: ``log D - log(1 - D)``, with no fixed sign.

Both the reward and the discriminator are regularisable: clipping of ``r_im`` (``imitation_reward_clip``),
running normalisation of ``r_im`` (``normalize_imitation_reward``: subtract the running mean, divide by the
running std, then clip), and for D a gradient penalty, one-sided label smoothing, a cap on its updates per
rollout (``n_updates``) and an optional early stop once it is accurate enough (``max_accuracy``).

Under ``VecNormalize``, D sees observations as the policy does: the buffer's (normalised) ones, and the
expert's normalised with the current statistics at each update. With ``norm_reward=True`` the env reward
that is mixed in is the normalised one while ``r_im`` is not; prefer ``norm_reward=False`` here.

The discriminator has its own random streams (a numpy ``Generator`` for its batches, its initial weights
drawn inside ``torch.random.fork_rng`` from a seed derived from the model's), so it never changes the
policy's: with ``mu=1`` the policy learns exactly what the base algorithm learns with the same seed.
"""

from __future__ import annotations

import copy
import dataclasses
import inspect
import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar, cast

import gymnasium as gym
import numpy as np
import torch as th
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.type_aliases import MaybeCallback, Schedule
from stable_baselines3.common.utils import (
    ConstantSchedule,
    LinearSchedule,
    obs_as_tensor,
    update_learning_rate,
)
from stable_baselines3.common.vec_env import (
    VecEnv,
    VecFrameStack,
    VecNormalize,
    VecTransposeImage,
    unwrap_vec_wrapper,
)
from torch import nn
from torch.nn import functional as F

from sb3_rirl import experts
from sb3_rirl.common.host import HostAlgorithm
from sb3_rirl.common.seeding import derive_seed, global_rng_preserved
from sb3_rirl.common.utils import Observations, map_obs, masked_mean, number_in, positive_int
from sb3_rirl.demos import Demonstrations, describe_space, record
from sb3_rirl.demos.record import STORE_ACTIONS
from sb3_rirl.demos.stacking import frame_stacked
from sb3_rirl.demos.windows import Windows, sample_windows
from sb3_rirl.networks.discriminator import (
    Discriminator,
    LSTMState,
    MlpDiscriminator,
    RecurrentDiscriminator,
    check_discriminator_spaces,
)

__all__ = [
    "REWARD_FORMS",
    "CONTEXTS",
    "DISCRIMINATOR_ALIASES",
    "STATE_INTERVAL",
    "AdversarialMixin",
    "CompoundRewardNormalizer",
    "DiscriminatorConfig",
    "EnvRewardRecorder",
    "imitation_reward",
    "relabel_rewards",
    "resolve_discriminator_class",
    "resolve_discriminator_kwargs",
]


def _fits(demos: Demonstrations, env: VecEnv) -> bool:
    """Whether ``demos`` match ``env``'s spaces."""
    try:
        demos.check_compatible(env)
    except ValueError:
        return False
    return True


def _log_d(logits: np.ndarray) -> np.ndarray:
    return -np.logaddexp(0.0, -logits)


def _neg_log_1m_d(logits: np.ndarray) -> np.ndarray:
    return np.logaddexp(0.0, logits)


def _logit(logits: np.ndarray) -> np.ndarray:
    return logits.copy()


#: reward form -> function of D's logits (numerically stable: log D = -softplus(-l), -log(1-D) = softplus(l)).
REWARD_FORMS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "log_d": _log_d,
    "neg_log_1m_d": _neg_log_1m_d,
    "logit": _logit,
}


# ---------------------------------------------------------------------------------------- configuration
@dataclasses.dataclass(frozen=True)
class DiscriminatorConfig:
    """Discriminator settings (``discriminator_kwargs``); the defaults follow the paper (LSTM 128, 2x128).

    :param net_arch: hidden layers of D's head (after the LSTM for the recurrent D)
    :param activation_fn: activation of those layers
    :param lstm_hidden_size: LSTM units (recurrent D only)
    :param n_lstm_layers: stacked LSTM layers (recurrent D only)
    :param skip_connection: recurrent D only: its head also sees the current step's features beside the
        LSTM output (a skip connection past the LSTM); ``False``: the LSTM output only, as in the paper
    :param lstm_actions: recurrent D only: its LSTM runs over observations and actions (the paper's D);
        ``False``: over the observations only, the step's action joining the LSTM output at the head (D
        then does not see the history of a sampled policy's actions)
    :param window_length: steps per training window (recurrent D only; the MLP D trains on single steps);
        ``None``: 32, or ``n_steps`` when the rollout is shorter
    :param learning_rate: Adam learning rate: a float, a schedule of the progress remaining, or ``"lin_<x>"``
    :param n_updates: gradient steps per rollout (the cap on D's updates); 0 freezes D
    :param batch_size: windows (recurrent D) or transitions (MLP D) per class per gradient step;
        ``None``: 16 windows or 512 transitions
    :param gradient_penalty: weight of a WGAN-GP style penalty ``(|grad_x logit| - 1)^2`` on inputs
        interpolated between expert and policy samples (0 disables it); ``None``: 10 for the recurrent D
        (it keeps the recurrent D's reward informative: ``docs/results.md``), 0 for the MLP D
    :param gradient_penalty_interval: lazy regularisation (Karras et al. 2020, StyleGAN2): the penalty is
        computed on every ``k``-th update of D (counted across rollouts) and weighted ``k`` times, so its
        average weight is unchanged; it is most of a recurrent D's training time (a double backward
        through the LSTM), and 1 computes it on every update
    :param gradient_penalty_steps: recurrent D: the penalty is taken at the inputs of this many consecutive
        steps of each interpolated window (at a random offset drawn per update; the steps before them are
        run without gradient, as context), so the double backward runs through that many steps instead of
        the whole window; ``None``: the whole window
    :param label_smoothing: one-sided smoothing: expert targets are ``1 - label_smoothing``
    :param max_accuracy: stop this rollout's D updates once the batch accuracy reaches it (``None``: never)
    :param context: how the recurrent D scores the buffer. ``"window"`` (default): every step from a window
        of at most ``window_length`` steps that ends at it and starts from a zero state, the context D is
        trained on (the windows reach back into the previous rollout); ``"carried"``: D's state carried per
        env across rollouts and reset only at episode starts, like the policy's (a step deep into a long
        episode is then scored from a state D never saw in training); ``"stored"``: scored as
        ``"carried"``, and trained as R2D2 trains a recurrent Q-network (Kapturowski et al. 2019): each
        window starts from the state D carried into its episode up to there (stored every
        ``STATE_INTERVAL`` steps by a pass over the rollout and over the whole expert episodes before D's
        updates), run through the last ``burn_in`` to ``burn_in + STATE_INTERVAL - 1`` steps by the current
        D, so D is trained on the contexts it scores with
    :param context_stride: with ``context="window"``, score ``context_stride`` steps per window: each step
        then sees between ``window_length - context_stride + 1`` and ``window_length`` steps; 1 is the
        exact sliding window, larger strides cost ``window_length / context_stride`` times less;
        ``None``: ``window_length // 4``
    :param burn_in: with ``context="stored"``, the fewest steps before each training window run through
        the current D (without loss) from a stored state, cut at the episode's start; ``None``:
        ``window_length // 4``
    :param input_noise: standard deviation of Gaussian noise added to D's inputs (features) in training
        (a regulariser: 0 disables it)
    :param observation_slice: ``(start, stop)``: D sees only the flat observation features ``[start, stop)``,
        e.g. ``(0, 169)`` keeps the store's coverage sensor from D; ``None``: every feature
    """

    net_arch: tuple[int, ...] = (128, 128)
    activation_fn: type[nn.Module] = nn.ReLU
    lstm_hidden_size: int = 128
    n_lstm_layers: int = 1
    skip_connection: bool = False
    lstm_actions: bool = True
    window_length: int | None = None
    learning_rate: float | str | Schedule = 3e-4
    n_updates: int = 4
    batch_size: int | None = None
    gradient_penalty: float | None = None
    gradient_penalty_interval: int = 1
    gradient_penalty_steps: int | None = None
    label_smoothing: float = 0.0
    max_accuracy: float | None = None
    context: str = "window"
    context_stride: int | None = None
    burn_in: int | None = None
    input_noise: float = 0.0
    observation_slice: tuple[int, int] | None = None


_RECURRENT_ONLY = (
    "lstm_hidden_size",
    "n_lstm_layers",
    "skip_connection",
    "lstm_actions",
    "window_length",
    "context",
    "context_stride",
    "burn_in",
    "gradient_penalty_steps",
)
#: the recurrent D's ways of scoring a rollout (``discriminator_kwargs["context"]``)
CONTEXTS = ("window", "carried", "stored")
#: context "stored": steps between two of D's stored states (the burn-in covers the steps after one)
STATE_INTERVAL = 16


#: names ``discriminator_class`` accepts (YAML and ``-params``), besides a Discriminator subclass
DISCRIMINATOR_ALIASES: dict[str, type[Discriminator]] = {
    "mlp": MlpDiscriminator,
    "lstm": RecurrentDiscriminator,
}


def resolve_discriminator_class(
    value: type[Discriminator] | str | None, default: type[Discriminator]
) -> type[Discriminator]:
    """``discriminator_class`` as a class: ``None`` is the algorithm's own, a name is looked up in
    :data:`DISCRIMINATOR_ALIASES`."""
    if value is None:
        return default
    if isinstance(value, str):
        if value not in DISCRIMINATOR_ALIASES:
            raise ValueError(
                f"unknown discriminator_class {value!r}; choose one of {sorted(DISCRIMINATOR_ALIASES)} "
                "or pass a sb3_rirl.networks.discriminator.Discriminator subclass"
            )
        return DISCRIMINATOR_ALIASES[value]
    if not (isinstance(value, type) and issubclass(value, Discriminator)):
        raise TypeError(
            f"discriminator_class must be a Discriminator subclass, one of {sorted(DISCRIMINATOR_ALIASES)} "
            f"or None, got {value!r}"
        )
    return value


def _learning_rate_schedule(value: float | str | Schedule) -> Schedule:
    """A float, a callable of the progress remaining, or rl-zoo3's ``"lin_<x>"`` string."""
    if isinstance(value, str):
        if not value.startswith("lin_"):
            raise ValueError(
                f"discriminator_kwargs['learning_rate'] string must look like 'lin_3e-4', got {value!r}"
            )
        try:
            start = float(value[len("lin_") :])
        except ValueError as e:
            raise ValueError(
                f"discriminator_kwargs['learning_rate']: cannot read a number in {value!r}"
            ) from e
        if not 0 < start < math.inf:
            raise ValueError(f"discriminator_kwargs['learning_rate'] must be positive, got {value!r}")
        return LinearSchedule(start, 0.0, 1.0)
    if callable(value):
        return value
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float, np.floating))
        or not 0 < value < math.inf
    ):
        raise ValueError(
            f"discriminator_kwargs['learning_rate'] must be a positive finite number, got {value!r}"
        )
    return ConstantSchedule(float(value))


def resolve_discriminator_kwargs(
    kwargs: dict[str, Any] | None, recurrent: bool, n_steps: int
) -> DiscriminatorConfig:
    """Validate ``discriminator_kwargs`` (unknown keys, types, ranges) and fill in the defaults.

    :param n_steps: rollout length per env, the longest possible policy window
    """
    if kwargs is None:
        kwargs = {}
    if not isinstance(kwargs, dict):
        raise TypeError(f"discriminator_kwargs must be a dict or None, got {type(kwargs).__name__}")
    known = [
        f.name for f in dataclasses.fields(DiscriminatorConfig) if recurrent or f.name not in _RECURRENT_ONLY
    ]
    unknown = sorted(set(kwargs) - set(known))
    if unknown:
        which = "recurrent" if recurrent else "MLP"
        raise ValueError(
            f"unknown discriminator_kwargs key(s) {unknown} for the {which} discriminator; known: {sorted(known)}"
        )
    cfg = DiscriminatorConfig(**kwargs)
    net_arch = cfg.net_arch
    if not isinstance(net_arch, (list, tuple)) or not all(
        isinstance(u, (int, np.integer)) and not isinstance(u, bool) and u > 0 for u in net_arch
    ):
        raise ValueError(
            f"discriminator_kwargs['net_arch'] must be a list of positive integers, got {net_arch!r}"
        )
    if not (isinstance(cfg.activation_fn, type) and issubclass(cfg.activation_fn, nn.Module)):
        raise ValueError(
            f"discriminator_kwargs['activation_fn'] must be an nn.Module class, got {cfg.activation_fn!r}"
        )
    positive_int("discriminator_kwargs['lstm_hidden_size']", cfg.lstm_hidden_size)
    positive_int("discriminator_kwargs['n_lstm_layers']", cfg.n_lstm_layers)
    for key in ("skip_connection", "lstm_actions"):
        if not isinstance(getattr(cfg, key), (bool, np.bool_)):
            raise ValueError(
                f"discriminator_kwargs['{key}'] must be True or False, got {getattr(cfg, key)!r}"
            )
    window_length = cfg.window_length if cfg.window_length is not None else min(32, int(n_steps))
    positive_int("discriminator_kwargs['window_length']", window_length)
    if recurrent and window_length > n_steps:
        raise ValueError(
            f"discriminator_kwargs['window_length'] ({window_length}) must be <= n_steps ({n_steps}): "
            "policy windows are cut from one rollout"
        )
    positive_int("discriminator_kwargs['n_updates']", cfg.n_updates, minimum=0)
    batch_size = cfg.batch_size if cfg.batch_size is not None else (16 if recurrent else 512)
    positive_int("discriminator_kwargs['batch_size']", batch_size)
    _learning_rate_schedule(cfg.learning_rate)
    # the recurrent D separates a perfect learner from the expert by signatures that are not the task; the
    # penalty keeps its reward informative (docs/results.md, "The discriminator's reward")
    penalty = cfg.gradient_penalty if cfg.gradient_penalty is not None else (10.0 if recurrent else 0.0)
    number_in("discriminator_kwargs['gradient_penalty']", penalty, 0.0, float("inf"))
    positive_int("discriminator_kwargs['gradient_penalty_interval']", cfg.gradient_penalty_interval)
    penalty_steps = cfg.gradient_penalty_steps if cfg.gradient_penalty_steps is not None else window_length
    positive_int("discriminator_kwargs['gradient_penalty_steps']", penalty_steps)
    if penalty_steps > window_length:
        raise ValueError(
            f"discriminator_kwargs['gradient_penalty_steps'] ({penalty_steps}) must be <= window_length "
            f"({window_length})"
        )
    number_in("discriminator_kwargs['label_smoothing']", cfg.label_smoothing, 0.0, 0.5, high_open=True)
    if cfg.max_accuracy is not None:
        number_in("discriminator_kwargs['max_accuracy']", cfg.max_accuracy, 0.5, 1.0)
    if cfg.context not in CONTEXTS:
        raise ValueError(
            f"discriminator_kwargs['context'] must be one of {list(CONTEXTS)}, got {cfg.context!r}"
        )
    stride = cfg.context_stride if cfg.context_stride is not None else max(1, window_length // 4)
    positive_int("discriminator_kwargs['context_stride']", stride)
    if stride > window_length:
        raise ValueError(
            f"discriminator_kwargs['context_stride'] ({stride}) must be <= window_length ({window_length})"
        )
    burn_in = cfg.burn_in if cfg.burn_in is not None else window_length // 4
    positive_int("discriminator_kwargs['burn_in']", burn_in, minimum=0)
    number_in("discriminator_kwargs['input_noise']", cfg.input_noise, 0.0, float("inf"))
    return DiscriminatorConfig(
        **{
            **{f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg)},
            "net_arch": tuple(int(u) for u in net_arch),
            "batch_size": batch_size,
            "window_length": window_length,
            "context_stride": stride,
            "burn_in": burn_in,
            "gradient_penalty": float(penalty),
            "gradient_penalty_steps": penalty_steps,
        }
    )


# ---------------------------------------------------------------------------------------- reward maths
def imitation_reward(
    logits: np.ndarray,
    reward_form: str,
    clip: float | None = None,
    running_stats: RunningMeanStd | None = None,
) -> np.ndarray:
    """``r_im`` from D's logits: the reward form, then optional running normalisation, then clipping.

    :param running_stats: when given, it is updated with the raw rewards, which are then standardised
    """
    reward = REWARD_FORMS[reward_form](np.asarray(logits, dtype=np.float64))
    if running_stats is not None:
        running_stats.update(reward.reshape(-1))
        reward = (reward - running_stats.mean) / np.sqrt(running_stats.var + 1e-8)
    if clip is not None:
        reward = np.clip(reward, -clip, clip)
    return reward.astype(np.float32)


def relabel_rewards(rewards: np.ndarray, env_rewards: np.ndarray, imitation: np.ndarray, mu: float) -> None:
    """In place: ``rewards <- mu * env_r + (1 - mu) * r_im + bootstrap`` with ``bootstrap = rewards - env_r``.

    Written as ``rewards + (1 - mu) * (r_im - env_r)``, the same quantity, so that ``mu = 1`` leaves the
    buffer bit-for-bit unchanged. The bootstrap is not scaled: the critic already predicts compound returns.
    """
    rewards += ((1.0 - mu) * (imitation.astype(np.float64) - env_rewards.astype(np.float64))).astype(
        rewards.dtype
    )


# ---------------------------------------------------------------------------------------- callback
class EnvRewardRecorder(BaseCallback):
    """Copies the env rewards of every step at ``on_step``, i.e. before SB3 adds the time-out bootstrap
    ``gamma * V(s_T)`` to that same array in place (so ``buffer.rewards - rewards`` is the bootstrap).

    Under a ``VecNormalize`` that normalises rewards it also keeps the raw env rewards (``raw_rewards``,
    from ``get_original_reward``), which the compound reward is built from; otherwise ``raw_rewards`` is None.
    """

    def __init__(self) -> None:
        super().__init__()
        self.rewards = np.zeros((0, 0), dtype=np.float32)
        self.raw_rewards: np.ndarray | None = None
        self.n_recorded = 0
        self._vec_normalize: VecNormalize | None = None  # the one normalising rewards, looked up per rollout

    def _on_rollout_start(self) -> None:
        assert isinstance(self.model, OnPolicyAlgorithm), "the recorder runs inside an on-policy learn()"
        buffer = self.model.rollout_buffer
        self.rewards = np.zeros((buffer.buffer_size, buffer.n_envs), dtype=np.float32)
        vec_normalize = self.model.get_vec_normalize_env()
        self._vec_normalize = (
            vec_normalize if vec_normalize is not None and vec_normalize.norm_reward else None
        )
        self.raw_rewards = None if self._vec_normalize is None else np.zeros_like(self.rewards)
        self.n_recorded = 0

    def _on_step(self) -> bool:
        rewards = np.asarray(self.locals["rewards"], dtype=np.float64)
        if not np.isfinite(rewards).all():
            envs = np.flatnonzero(~np.isfinite(rewards)).tolist()
            raise ValueError(
                f"non-finite env reward {rewards[envs].tolist()} from env index(es) {envs} at step "
                f"{self.n_recorded} of the rollout (timestep {self.num_timesteps}): the env must return finite "
                "rewards (wrap it in stable_baselines3's VecCheckNan to find the source)"
            )
        if self.n_recorded < self.rewards.shape[0]:
            self.rewards[self.n_recorded] = self.locals["rewards"]
            if self.raw_rewards is not None and self._vec_normalize is not None:
                self.raw_rewards[self.n_recorded] = self._vec_normalize.get_original_reward()
        self.n_recorded += 1
        return True


class CompoundRewardNormalizer:
    """``VecNormalize``'s reward normalisation, applied to the compound reward instead of the env's.

    Under ``VecNormalize(norm_reward=True)`` the buffer holds ``r_env / std(return of r_env)`` while ``r_im``
    is not scaled, so ``mu`` would weigh quantities of arbitrary relative scale. Instead the compound reward
    ``mu * r_env + (1 - mu) * r_im`` is built from the *raw* env rewards and normalised here, step by step in
    the order VecNormalize does it (discounted return per env, running variance, divide, clip, return reset
    at episode ends), as imitation does by wrapping the reward inside the normaliser. With ``mu = 1`` the
    result is bit-for-bit VecNormalize's own. The statistics are saved with the model.
    """

    def __init__(self, n_envs: int) -> None:
        self.returns = np.zeros(n_envs)
        self.ret_rms = RunningMeanStd(shape=())

    def __call__(self, rewards: np.ndarray, dones: np.ndarray, vec_normalize: VecNormalize) -> np.ndarray:
        """Normalised ``rewards`` ``(n_steps, n_envs)``; ``dones[t]`` is whether step ``t`` ended its episode."""
        out = np.empty(rewards.shape, dtype=np.float32)
        for t in range(rewards.shape[0]):
            self.returns = self.returns * vec_normalize.gamma + rewards[t]
            self.ret_rms.update(self.returns)
            scale = np.sqrt(self.ret_rms.var + vec_normalize.epsilon)
            clip = vec_normalize.clip_reward
            out[t] = np.clip(rewards[t] / scale, -clip, clip).astype(np.float32)
            self.returns[dones[t]] = 0
        return out


# ---------------------------------------------------------------------------------------- helpers


def _share(env_part: np.ndarray, imitation_part: np.ndarray) -> float:
    """``E|mu r_env| / (E|mu r_env| + E|(1 - mu) r_im|)``: how much of the compound reward is the env's."""
    env_size, im_size = float(np.mean(np.abs(env_part))), float(np.mean(np.abs(imitation_part)))
    return env_size / (env_size + im_size) if env_size + im_size > 0 else 0.0


# ---------------------------------------------------------------------------------------- the mixin
class AdversarialMixin(HostAlgorithm):
    """Adversarial imitation on top of an on-policy SB3 algorithm; the imitation options build on it
    (:class:`~sb3_rirl.cloning.ImitationMixin`), and ``class RIRL(ImitationMixin, RecurrentPPO)``.

    :param demonstrations: a :class:`~sb3_rirl.demos.Demonstrations`, a path to one saved with
        ``Demonstrations.save``, or ``None`` to record ``n_demo_episodes`` with the env's registered scripted
        expert at the first ``learn()`` (a separate env built from the training env's spec, seed derived
        from the model's). Never pickled into the saved zip (a path is kept; ``None`` re-records).
    :param mu: weight of the env reward, in [0, 1]: ``mu * r_env + (1 - mu) * r_im`` (paper: 0.1)
    :param reward_form: ``"log_d"`` (paper), ``"neg_log_1m_d"`` (ML-Agents/imitation) or ``"logit"``
    :param imitation_reward_clip: clip ``r_im`` to ``[-c, c]`` (``None``: no clipping)
    :param normalize_imitation_reward: standardise ``r_im`` with running statistics (before clipping)
    :param n_demo_episodes: episodes recorded when ``demonstrations`` is None
    :param demo_expert: the registered expert that records them (``sb3_rirl.experts``): ``"scripted"``
        (the privileged planner) or ``"explorer"`` (acts on the robot's own observations only)
    :param demo_noise: standard deviation of the Gaussian action noise of the expert that records them (added to
        the expert's action, executed and stored; the registered store experts still finish with it, so the
        demonstrations show collisions and the expert's answers to them; ``docs/expert.md``)
    :param demo_store_action: with ``demo_noise``: ``"executed"`` stores the noisy action the env executed,
        ``"intended"`` the expert's own before the noise (DART-style labels; ``sb3_rirl.demos.record``)
    :param discriminator_kwargs: see :class:`DiscriminatorConfig`
    :param discriminator_class: D's network: ``None`` (the algorithm's own: an LSTM D for RIRL, an MLP D for
        IADRL and GAIL), ``"lstm"``, ``"mlp"`` or a :class:`~sb3_rirl.networks.discriminator.Discriminator` subclass
    :param kwargs: every argument of the base algorithm
    """

    #: the algorithm's default discriminator class (an instance holds the one it uses)
    discriminator_class: type[Discriminator] = RecurrentDiscriminator
    #: policy_kwargs used when the user passes none
    default_policy_kwargs: ClassVar[dict[str, Any]] = {}

    def __init__(
        self,
        policy: Any,
        env: Any,
        *args: Any,
        demonstrations: Demonstrations | str | os.PathLike[str] | None = None,
        mu: float = 0.1,
        reward_form: str = "log_d",
        imitation_reward_clip: float | None = 10.0,
        normalize_imitation_reward: bool = False,
        n_demo_episodes: int = 50,
        demo_expert: str = "scripted",
        demo_noise: float = 0.0,
        demo_store_action: str = "executed",
        discriminator_kwargs: dict[str, Any] | None = None,
        discriminator_class: type[Discriminator] | str | None = None,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        kwargs = self._positional_as_keywords(args, kwargs)
        if demonstrations is not None and not isinstance(demonstrations, (Demonstrations, str, os.PathLike)):
            raise TypeError(
                "demonstrations must be a sb3_rirl.demos.Demonstrations, a path to a saved dataset, or None; "
                f"got {type(demonstrations).__name__}"
            )
        if isinstance(demonstrations, (str, os.PathLike)):
            # resolved now: a saved model keeps a path that still works when loaded from another directory
            demonstrations = os.path.abspath(os.fspath(demonstrations))
        self.demonstrations = demonstrations
        self.mu = mu
        self.reward_form = reward_form
        self.imitation_reward_clip = imitation_reward_clip
        self.normalize_imitation_reward = normalize_imitation_reward
        self.n_demo_episodes = n_demo_episodes
        self.demo_expert = demo_expert
        self.demo_noise = demo_noise
        self.demo_store_action = demo_store_action
        self.discriminator_kwargs = discriminator_kwargs
        self.discriminator_class = resolve_discriminator_class(
            discriminator_class, type(self).discriminator_class
        )
        self.disc_seconds_total = 0.0
        #: D's gradient steps so far (saved: the lazy penalty's phase survives save/load and resume)
        self.disc_updates_total = 0
        self._disc_rng: np.random.Generator | None = None
        self._compound_normalizer: CompoundRewardNormalizer | None = None
        self._imitation_reward_rms: RunningMeanStd | None = None
        self._demonstrations: Demonstrations | None = None
        self._demonstrations_source: Any = None
        for name, minimum in (("n_steps", 1), ("batch_size", 2)):  # checked before the base class asserts
            value = kwargs.get(name, minimum)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
                # SB3's PPO asserts batch_size > 1; RecurrentPPO does not, and a 1-sample normalisation is NaN
                raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
        if kwargs.get("policy_kwargs") is None:
            kwargs["policy_kwargs"] = copy.deepcopy(self.default_policy_kwargs)
        super().__init__(policy, env, _init_setup_model=False, **kwargs)
        if _init_setup_model:
            self._setup_model()

    @classmethod
    def _positional_as_keywords(cls, args: tuple[Any, ...], kwargs: dict[str, Any]) -> dict[str, Any]:
        """The base algorithm's positional parameters after ``policy, env`` (``learning_rate, n_steps, ...``
        in its own order), as keywords: a drop-in for the base class. Ours are keyword-only."""
        if not args:
            return kwargs
        base = next(c for c in cls.__mro__ if c.__module__.startswith(("stable_baselines3", "sb3_contrib")))
        names = [
            p.name
            for p in list(inspect.signature(base).parameters.values())[2:]
            if p.kind is inspect.Parameter.POSITIONAL_OR_KEYWORD
        ]
        if len(args) > len(names):
            raise TypeError(
                f"{cls.__name__} takes at most {len(names) + 2} positional arguments ({base.__name__}'s: "
                f"policy, env, {', '.join(names)}); got {len(args) + 2}"
            )
        both = [n for n in names[: len(args)] if n in kwargs]
        if both:
            raise TypeError(f"{cls.__name__} got multiple values for argument(s) {both}")
        return {**dict(zip(names, args, strict=False)), **kwargs}

    # ------------------------------------------------------------------ set-up, validation, seeds
    def _check_adversarial_arguments(self) -> None:
        self._disc_config = resolve_discriminator_kwargs(
            self.discriminator_kwargs, self.discriminator_class.is_recurrent, self.n_steps
        )
        number_in("mu", self.mu, 0.0, 1.0)
        if self.reward_form not in REWARD_FORMS:
            raise ValueError(
                f"unknown reward_form {self.reward_form!r}; choose one of {sorted(REWARD_FORMS)}"
            )
        if self.imitation_reward_clip is not None:
            clip = self.imitation_reward_clip
            if isinstance(clip, bool) or not isinstance(clip, (int, float, np.floating)) or not clip > 0:
                raise ValueError(f"imitation_reward_clip must be a positive number or None, got {clip!r}")
        if not isinstance(self.normalize_imitation_reward, (bool, np.bool_)):
            raise ValueError(
                f"normalize_imitation_reward must be a bool, got {self.normalize_imitation_reward!r}"
            )
        n_demo = self.n_demo_episodes
        if isinstance(n_demo, bool) or not isinstance(n_demo, (int, np.integer)) or n_demo < 1:
            raise ValueError(f"n_demo_episodes must be a positive integer, got {n_demo!r}")
        noise = self.demo_noise
        if (
            isinstance(noise, bool)
            or not isinstance(noise, (int, float, np.floating))
            or not 0 <= noise < math.inf
        ):
            raise ValueError(f"demo_noise must be a finite number >= 0, got {noise!r}")
        if noise and self.demonstrations is not None:
            raise ValueError(
                "demo_noise is the noise of the expert that records the demonstrations (demonstrations=None); "
                "these demonstrations are given: record them with noise instead (sb3_rirl.demos.record(..., noise=)), "
                "or pass demo_noise=0 with them (also at load, for a model recorded with noise)"
            )
        if self.demo_store_action not in STORE_ACTIONS:
            raise ValueError(
                f"demo_store_action must be one of {STORE_ACTIONS}, got {self.demo_store_action!r}"
            )
        check_discriminator_spaces(self.observation_space, self.action_space)

    def _derived_seed(self, stream: int) -> int:
        """A seed for one of the discriminator's random streams, derived from the model's seed."""
        return derive_seed(self.seed, 0x5B3D15C, stream)

    def _setup_model(self) -> None:
        self._check_adversarial_arguments()
        super()._setup_model()
        cfg = self._disc_config
        disc_kwargs: dict[str, Any] = {
            "net_arch": list(cfg.net_arch),
            "activation_fn": cfg.activation_fn,
            "observation_slice": cfg.observation_slice,
        }
        if self.discriminator_class.is_recurrent:
            disc_kwargs.update(lstm_hidden_size=cfg.lstm_hidden_size, n_lstm_layers=cfg.n_lstm_layers)
            # only when set, so a subclass without these arguments still works
            if cfg.skip_connection:
                disc_kwargs["skip_connection"] = True
            if not cfg.lstm_actions:
                disc_kwargs["lstm_actions"] = False
        self._disc_lr_schedule = _learning_rate_schedule(cfg.learning_rate)
        # D's initial weights come from their own seed and leave the global torch stream untouched
        with th.random.fork_rng(devices=[]):
            th.random.default_generator.manual_seed(self._derived_seed(1))
            discriminator = self.discriminator_class(self.observation_space, self.action_space, **disc_kwargs)
        self.discriminator = discriminator.to(self.device)
        self.discriminator.optimizer = th.optim.Adam(
            self.discriminator.parameters(), lr=self._disc_lr_schedule(1.0)
        )
        self._disc_state = self.discriminator.initial_state(self.n_envs, self.device)
        self._disc_context: tuple[th.Tensor, th.Tensor] | None = None
        #: context "stored": D's per-step states of this rollout and of the expert episodes
        self._stored_states: dict[str, LSTMState] | None = None
        if self._compound_normalizer is None:  # set in __init__; restored from the file by load
            self._compound_normalizer = CompoundRewardNormalizer(self.n_envs)
        if self._disc_rng is None:
            self._disc_rng = np.random.default_rng(self._derived_seed(2))
        if self.normalize_imitation_reward and self._imitation_reward_rms is None:
            self._imitation_reward_rms = RunningMeanStd(shape=())
        self._env_reward_recorder = EnvRewardRecorder()

    # ------------------------------------------------------------------ demonstrations
    @property
    def expert_demonstrations(self) -> Demonstrations | None:
        """The demonstrations in use (``None`` until the first ``learn()`` resolves them)."""
        return self._demonstrations

    def _resolve_demonstrations(self) -> Demonstrations:
        source = self.demonstrations
        if self._demonstrations is not None and self._demonstrations_source is source:
            return self._demonstrations
        if isinstance(source, Demonstrations):
            demos = source
        elif isinstance(source, (str, os.PathLike)):
            if not os.path.isfile(source):
                raise FileNotFoundError(
                    f"{type(self).__name__}: the demonstrations file {os.fspath(source)!r} does not exist. Pass "
                    f"demonstrations=<a Demonstrations or the path of one> (also at load: "
                    f"{type(self).__name__}.load(path, env=env, demonstrations=...))"
                )
            demos = Demonstrations.load(source)
        else:
            demos = self._record_demonstrations()
        if self.env is not None:
            demos = self._as_env_sees_them(demos, self.env)
        self._demonstrations, self._demonstrations_source = demos, source
        return demos

    @staticmethod
    def _as_env_sees_them(demos: Demonstrations, env: VecEnv) -> Demonstrations:
        """``demos`` checked against ``env``; observations recorded on the env under a ``VecFrameStack``
        (rl-zoo3's ``frame_stack``) are stacked as it stacks the env's, and channel-last image observations
        recorded on the raw env are transposed as SB3's ``VecTransposeImage`` (which wraps image envs)
        transposes the env's."""
        frame_stack = unwrap_vec_wrapper(env, VecFrameStack)
        if isinstance(frame_stack, VecFrameStack) and _fits(demos, frame_stack.venv):
            normalize = unwrap_vec_wrapper(frame_stack.venv, VecNormalize)
            if isinstance(normalize, VecNormalize) and normalize.norm_obs:
                raise ValueError(
                    "expert demonstrations under a VecFrameStack over a VecNormalize that normalises "
                    "observations: the env stacks normalised observations, while the discriminator would "
                    "normalise the expert's stacked ones with statistics of single observations. Use "
                    "normalize: false with frame_stack (or norm_obs=False)"
                )
            demos = frame_stacked(demos, frame_stack)
        transpose = unwrap_vec_wrapper(env, VecTransposeImage)
        if not isinstance(transpose, VecTransposeImage):
            demos.check_compatible(env)
            return demos
        try:
            demos.check_compatible(env)
            return demos  # recorded on the transposed env already
        except ValueError as err:
            try:
                demos.check_compatible(transpose.venv)
            except ValueError:
                raise err from None

        def channel_first(obs: Observations) -> Observations:
            return transpose.transpose_observations(dict(obs) if isinstance(obs, dict) else obs)

        metadata = copy.deepcopy(demos.metadata)
        metadata["observation_space"] = describe_space(env.observation_space)
        transposed = Demonstrations(
            channel_first(demos.observations),
            demos.actions,
            demos.rewards,
            demos.episode_lengths,
            channel_first(demos.final_observations),
            demos.infos,
            metadata,
        )
        transposed.check_compatible(env)
        return transposed

    def _record_demonstrations(self) -> Demonstrations:
        env_id = None if self.env is None else experts.env_id(self.env)
        name = type(self).__name__
        if self.env is None or experts.get_expert(env_id, self.demo_expert) is None:
            raise ValueError(
                f"{name} needs expert demonstrations: env {env_id!r} has no registered {self.demo_expert!r} expert "
                f"(ids with one: {experts.registered_experts(self.demo_expert)}). Pass demonstrations=<sb3_rirl.demos.Demonstrations "
                "or the path of one saved with .save()>, e.g. recorded with "
                "sb3_rirl.demos.record(env_id, expert=<SB3 model or policy>, n_episodes=50, seed=0), or register "
                "an expert with sb3_rirl.experts.register_expert(env_id, factory)."
            )
        spec = experts.env_spec(self.env)
        assert spec is not None, "an env with a registered expert has a spec"
        # the registered env (id, kwargs, time limit) without the wrappers added on top (Monitor, ...),
        # which gymnasium cannot always rebuild; check_compatible catches any change of spaces they make
        spec = dataclasses.replace(spec, additional_wrappers=())
        with global_rng_preserved():
            demo_env = gym.make(spec)
            try:
                demos = record(
                    demo_env,
                    expert=self.demo_expert,
                    n_episodes=int(self.n_demo_episodes),
                    seed=self._derived_seed(3),
                    noise=float(self.demo_noise),
                    store_action=self.demo_store_action,
                )
            finally:
                demo_env.close()
        if self.verbose >= 1:
            print(f"{name}: recorded {demos.n_episodes} expert episodes ({len(demos)} steps) on {env_id}")
        return demos

    # ------------------------------------------------------------------ SB3 hooks
    def _setup_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> tuple[int, BaseCallback]:
        self._resolve_demonstrations()
        return super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)

    def _init_callback(self, callback: MaybeCallback, progress_bar: bool = False) -> BaseCallback:
        callbacks = callback if isinstance(callback, list) else ([] if callback is None else [callback])
        callbacks = [cb if isinstance(cb, BaseCallback) else ConvertCallback(cb) for cb in callbacks]
        return super()._init_callback(CallbackList([self._env_reward_recorder, *callbacks]), progress_bar)

    def collect_rollouts(
        self, env: VecEnv, callback: BaseCallback, rollout_buffer: RolloutBuffer, n_rollout_steps: int
    ) -> bool:
        if not super().collect_rollouts(env, callback, rollout_buffer, n_rollout_steps):
            return False
        self.relabel_rollout(rollout_buffer)
        return True

    def save(self, path: Any, exclude: Any = None, include: Any = None) -> None:
        """SB3's ``save``, written to a temporary file first and then renamed over ``path``: a run killed
        while saving leaves the previous file whole (a file object is written to directly)."""
        if not isinstance(path, (str, os.PathLike)):
            return super().save(path, exclude, include)
        final = Path(path)
        if final.suffix == "":  # SB3's convention: "model" is saved as "model.zip"
            final = Path(f"{final}.zip")
        final.parent.mkdir(parents=True, exist_ok=True)
        tmp = final.with_name(f".{final.name}.{os.getpid()}.tmp.zip")
        try:
            super().save(tmp, exclude, include)
            os.replace(tmp, final)
        finally:
            tmp.unlink(missing_ok=True)
        return None

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, other = super()._get_torch_save_params()
        return [*state_dicts, "discriminator", "discriminator.optimizer"], other

    def _excluded_save_params(self) -> list[str]:
        excluded = [
            *super()._excluded_save_params(),
            "_disc_state",
            "_disc_context",
            "_stored_states",
            "last_relabel_stats",
            "_env_reward_recorder",
            "_demonstrations",
            "_demonstrations_source",
            "_disc_config",
            "_disc_lr_schedule",
        ]
        if not isinstance(self.demonstrations, (str, os.PathLike)):
            excluded.append("demonstrations")  # datasets are not pickled: re-recorded or passed again
        return excluded

    # ------------------------------------------------------------------ the relabelling
    def relabel_rollout(self, buffer: RolloutBuffer) -> None:
        """Train D, score the buffer, write the compound rewards and recompute returns and advantages."""
        recorder = self._env_reward_recorder
        if recorder.n_recorded != buffer.buffer_size:
            raise RuntimeError(
                f"the env-reward recorder saw {recorder.n_recorded} steps for a rollout of {buffer.buffer_size}; "
                "collect_rollouts must run inside learn() (the recorder callback is added by _init_callback)"
            )
        start = time.perf_counter()
        env_rewards = recorder.rewards
        stats = self.train_discriminator(buffer)
        logits = self.score_rollout(buffer)
        r_im = imitation_reward(
            logits, self.reward_form, self.imitation_reward_clip, self._imitation_reward_rms
        )
        assert self._last_episode_starts is not None
        vec_normalize = self.get_vec_normalize_env()
        if recorder.raw_rewards is not None and vec_normalize is not None:
            # scale-consistent mix: the compound of the *raw* env reward, normalised as VecNormalize would
            compound = self.mu * recorder.raw_rewards.astype(np.float64) + (1.0 - self.mu) * r_im.astype(
                np.float64
            )
            dones = np.concatenate([buffer.episode_starts[1:], self._last_episode_starts[None]]).astype(bool)
            assert self._compound_normalizer is not None
            target = self._compound_normalizer(compound, dones, vec_normalize)
            buffer.rewards += (target.astype(np.float64) - env_rewards.astype(np.float64)).astype(
                buffer.rewards.dtype
            )
            raw_env = recorder.raw_rewards
        else:
            relabel_rewards(buffer.rewards, env_rewards, r_im, self.mu)
            raw_env = env_rewards
        buffer.compute_returns_and_advantage(last_values=self._last_values(), dones=self._last_episode_starts)
        elapsed = time.perf_counter() - start
        self.disc_seconds_total += elapsed

        rewards = {
            "env": float(np.mean(raw_env)),
            "imitation": float(np.mean(r_im)),
            "compound": float(np.mean(self.mu * raw_env + (1.0 - self.mu) * r_im)),
            "env_share": _share(self.mu * raw_env, (1.0 - self.mu) * r_im),
        }
        #: the last rollout's D statistics and reward magnitudes, as logged (for diagnostics)
        self.last_relabel_stats = {
            **{f"disc/{k}": v for k, v in stats.items()},
            **{f"reward/{k}": v for k, v in rewards.items()},
        }
        for key, value in self.last_relabel_stats.items():
            self.logger.record(key, value)
        self.logger.record("time/disc_seconds", elapsed)

    def _last_values(self) -> th.Tensor:
        """V(s_T) of the observation after the rollout, recomputed (RecurrentPPO's locals are stale)."""
        assert self._last_obs is not None, "set by collect_rollouts"
        # (a dict of tensors for Dict observations: the policies take either, whatever their annotations say)
        obs = cast(th.Tensor, obs_as_tensor(self._last_obs, self.device))
        with th.no_grad():
            if isinstance(self.policy, RecurrentActorCriticPolicy):
                starts = th.tensor(self._last_episode_starts, dtype=th.float32, device=self.device)
                h, c = self._last_lstm_states.vf
                return self.policy.predict_values(obs, (h, c), starts)
            return self.policy.predict_values(obs)

    def _buffer_actions(self, actions: np.ndarray) -> np.ndarray:
        """The buffer's actions as the env received them (before D clips Box actions to bounds)."""
        if isinstance(self.action_space, gym.spaces.Box) and getattr(self.policy, "squash_output", False):
            if not isinstance(self.policy, RecurrentActorCriticPolicy):  # RecurrentPPO never unscales
                return self.policy.unscale_action(actions)
        return actions

    def _expert_observations(self, obs: Observations) -> Observations:
        """Expert observations in the space of the buffer's: normalised with the current VecNormalize stats."""
        vec_normalize = self.get_vec_normalize_env()
        if vec_normalize is not None and vec_normalize.norm_obs:
            return vec_normalize.normalize_obs(obs)
        return obs

    def _features(self, obs: Observations, actions: np.ndarray, batch_shape: tuple[int, ...]) -> th.Tensor:
        return self.discriminator.features(
            obs_as_tensor(obs, self.device), th.as_tensor(actions, device=self.device), batch_shape
        )

    def _policy_windows(
        self, buffer: RolloutBuffer, n: int, length: int
    ) -> tuple[Observations, np.ndarray, np.ndarray, LSTMState | None]:
        """``n`` windows of ``length`` steps of one env, cut at episode starts and at the rollout's end.

        Sampled like the expert's (:func:`~sb3_rirl.demos.windows.sample_windows`): first step uniform over
        all buffered steps.
        """
        rng = self._disc_rng
        assert rng is not None
        windows = sample_windows(buffer.episode_starts, n, length, rng)
        obs, actions = buffer.observations, self._buffer_actions(buffer.actions)
        state = self._window_states("policy", windows, buffer.episode_starts, obs, actions)
        return windows.take_obs(obs), windows.take(actions), windows.mask, state

    def _expert_windows(
        self, n: int, length: int
    ) -> tuple[Observations, np.ndarray, np.ndarray, LSTMState | None]:
        demos = self._demonstrations
        assert demos is not None and self._disc_rng is not None, "demonstrations are resolved in learn()"
        windows = demos.sample_windows(n, length, self._disc_rng)
        obs = self._expert_observations(windows.take_obs(demos.observations, zero_padding=True))
        state = self._window_states(
            "expert", windows, demos.episode_starts, demos.observations, demos.actions
        )
        return obs, windows.take(demos.actions, zero_padding=True), windows.mask, state

    # ------------------------------------------------------------------ stored states (context "stored")
    def _store_states(self, buffer: RolloutBuffer) -> dict[str, LSTMState]:
        """D's state entering every ``STATE_INTERVAL``-th step, under the current D: of the rollout
        ``(n_grid, layers, n_envs, H)``, carried from the previous one as D scores it, and of every expert
        episode ``(n_grid, layers, n_episodes, H)``, from a zero state at its start."""
        disc, demos, carried = self.discriminator, self._demonstrations, self._disc_state
        assert isinstance(disc, RecurrentDiscriminator) and demos is not None and carried is not None
        n_steps, n_envs = buffer.buffer_size, buffer.n_envs
        obs = map_obs(buffer.observations, lambda a: a.swapaxes(0, 1))
        actions = self._buffer_actions(buffer.actions).swapaxes(0, 1)
        starts = th.as_tensor(buffer.episode_starts.T, dtype=th.float32, device=self.device)
        # the expert episodes side by side, (n_episodes, longest), padded with their last step
        first, lengths = np.flatnonzero(demos.episode_starts), demos.episode_lengths
        index = first[:, None] + np.minimum(np.arange(lengths.max())[None], lengths[:, None] - 1)
        e_obs = self._expert_observations(map_obs(demos.observations, lambda a: a[index]))
        e_starts = th.zeros(index.shape, device=self.device)
        e_starts[:, 0] = 1.0
        with th.no_grad():
            features = self._features(obs, actions, (n_envs, n_steps))
            policy, _ = disc.grid_states(features, starts, carried, STATE_INTERVAL)
            e_features = self._features(e_obs, demos.actions[index], index.shape)
            zero = disc.initial_state(len(first), self.device)
            expert, _ = disc.grid_states(e_features, e_starts, zero, STATE_INTERVAL)
        return {"policy": policy, "expert": expert}

    def _window_states(
        self,
        key: str,
        windows: Windows,
        episode_starts: np.ndarray,
        observations: Observations,
        actions: np.ndarray,
    ) -> LSTMState | None:
        """The state each window starts from with context ``"stored"`` (else ``None``: a zero state).

        Each window's state is D's stored state at a grid step ``burn_in`` to ``burn_in + STATE_INTERVAL - 1``
        steps before it (or at its episode's start), run through the steps between by the current D.
        Columns are the rollout's envs (``"policy"``) or the expert's episodes (``"expert"``, from the 1-D
        layout of ``episode_starts``).
        """
        if self._stored_states is None:
            return None
        disc = self.discriminator
        assert isinstance(disc, RecurrentDiscriminator)
        h_grid, c_grid = self._stored_states[key]
        t0 = windows.steps[:, 0]
        starts = np.asarray(episode_starts).astype(bool)
        if key == "expert":  # column time: the step within its episode, which starts at time 0
            first = np.flatnonzero(starts)
            column = np.searchsorted(first, t0, side="right") - 1
            origin, time, last = first[column], t0 - first[column], np.zeros_like(t0)
        else:  # column time: the rollout's step; the latest episode start in the column (or the rollout's)
            grid = starts.reshape(len(starts), -1)
            last_start = np.maximum.accumulate(np.where(grid, np.arange(len(grid))[:, None], 0), axis=0)
            column, origin, time = windows.env, np.zeros_like(t0), t0
            last = last_start[t0, column]
        burn, interval = int(self._disc_config.burn_in or 0), STATE_INTERVAL
        g = np.maximum(time - burn, last) // interval * interval  # the grid step the run starts from
        run_from = np.maximum(g, last)  # an episode that starts after the grid step starts from zero
        keep = th.as_tensor(run_from == g, dtype=th.float32, device=self.device).view(1, -1, 1)
        g_t, column_t = th.as_tensor(g // interval), th.as_tensor(column)
        state = (  # (n, layers, H) -> (layers, n, H)
            h_grid[g_t, :, column_t].transpose(0, 1) * keep,
            c_grid[g_t, :, column_t].transpose(0, 1) * keep,
        )
        longest = burn + interval - 1
        if longest == 0:
            return state
        positions = time[:, None] - longest + np.arange(longest)[None]
        active = positions >= run_from[:, None]
        steps = origin[:, None] + np.maximum(positions, 0)
        run = Windows(windows.rollout, steps, windows.env, active, active[:, 0], windows.ndim)
        obs = run.take_obs(observations)
        if key == "expert":
            obs = self._expert_observations(obs)
        with th.no_grad():
            features = self._features(obs, run.take(actions), active.shape)
            return disc.burn_in(features, th.as_tensor(active, device=self.device), state)

    def _noisy(self, features: th.Tensor) -> th.Tensor:
        """``features`` plus Gaussian noise of std ``input_noise`` (from D's own stream), or as they are."""
        std = self._disc_config.input_noise
        if std <= 0:
            return features
        assert self._disc_rng is not None
        noise = self._disc_rng.standard_normal(tuple(features.shape), dtype=np.float32)
        return features + std * th.as_tensor(noise, device=features.device)

    def _gradient_penalty(
        self,
        expert: th.Tensor,
        policy: th.Tensor,
        mask: th.Tensor,
        states: tuple[LSTMState, LSTMState] | None = None,
    ) -> th.Tensor:
        """WGAN-GP's ``(|grad_x logit| - 1)^2`` at inputs on random lines between expert and policy windows
        (and, given the windows' start ``states``, from the states on the same lines).

        The interpolated windows get their own forward pass: in one batch with the others, the double
        backward would run through all of them. With ``gradient_penalty_steps`` shorter than the windows,
        the penalty covers that many steps at a random offset, entered from the state D reaches there.
        """
        assert self._disc_rng is not None
        eps = th.as_tensor(
            self._disc_rng.random((expert.shape[0], 1, 1)), dtype=th.float32, device=self.device
        )
        mixed = (eps * expert + (1.0 - eps) * policy).detach()
        state = None
        if states is not None:
            w = eps.view(1, -1, 1)
            (he, ce), (hp, cp) = states
            state = (w * he + (1.0 - w) * hp, w * ce + (1.0 - w) * cp)
        steps = self._disc_config.gradient_penalty_steps
        if steps is not None and steps < mixed.shape[1]:
            start = int(self._disc_rng.integers(0, mixed.shape[1] - steps + 1))
            if start > 0:
                assert isinstance(self.discriminator, RecurrentDiscriminator), "only it has windows"
                with th.no_grad():
                    state = self.discriminator.window_state(mixed[:, :start], state)
            mixed, mask = mixed[:, start : start + steps], mask[:, start : start + steps]
        mixed.requires_grad_(True)
        logits = self.discriminator.window_logits(mixed, state)
        (grad,) = th.autograd.grad((logits * mask).sum(), mixed, create_graph=True)
        return masked_mean((grad.norm(dim=-1) - 1.0) ** 2, mask)

    def _discriminator_loss(
        self, buffer: RolloutBuffer, n: int, length: int, penalty_weight: float
    ) -> tuple[th.Tensor, dict[str, float]]:
        """BCE loss (expert -> 1 - label_smoothing, policy -> 0) on fresh batches, and its statistics.

        Expert and policy windows go through D in one batch; ``penalty_weight > 0`` adds the gradient penalty.
        """
        cfg, disc = self._disc_config, self.discriminator
        e_obs, e_act, e_mask, e_state = self._expert_windows(n, length)
        p_obs, p_act, p_mask, p_state = self._policy_windows(buffer, n, length)
        expert = self._noisy(self._features(e_obs, e_act, (n, length)))
        policy = self._noisy(self._features(p_obs, p_act, (n, length)))
        em = th.as_tensor(e_mask, dtype=th.float32, device=self.device)
        pm = th.as_tensor(p_mask, dtype=th.float32, device=self.device)
        states, state = None, None
        if e_state is not None and p_state is not None:  # context "stored"
            states = (e_state, p_state)
            state = (th.cat([e_state[0], p_state[0]], 1), th.cat([e_state[1], p_state[1]], 1))
        le, lp = disc.window_logits(th.cat([expert, policy]), state).split(n)
        target = th.full_like(le, 1.0 - cfg.label_smoothing)
        loss_e = masked_mean(F.binary_cross_entropy_with_logits(le, target, reduction="none"), em)
        loss_p = masked_mean(F.binary_cross_entropy_with_logits(lp, th.zeros_like(lp), reduction="none"), pm)
        loss = 0.5 * (loss_e + loss_p)
        stats = {
            "loss": loss.item(),
            "expert_acc": masked_mean((le > 0).float(), em).item(),
            "policy_acc": masked_mean((lp < 0).float(), pm).item(),
            "expert_estimate": masked_mean(th.sigmoid(le), em).item(),
            "policy_estimate": masked_mean(th.sigmoid(lp), pm).item(),
        }
        if penalty_weight > 0:
            penalty = self._gradient_penalty(expert, policy, em * pm, states)
            stats["grad_penalty"] = penalty.item()
            loss = loss + penalty_weight * penalty
        return loss, stats

    def train_discriminator(self, buffer: RolloutBuffer) -> dict[str, float]:
        """Up to ``n_updates`` Adam steps on fresh expert/policy batches; returns the mean batch statistics
        and the number of steps taken (with ``n_updates=0``, the statistics of one batch)."""
        cfg, disc = self._disc_config, self.discriminator
        learning_rate = self._disc_lr_schedule(self._current_progress_remaining)
        update_learning_rate(disc.optimizer, learning_rate)
        assert cfg.window_length is not None and cfg.batch_size is not None, "resolved in _setup_model"
        length = int(cfg.window_length) if disc.is_recurrent else 1
        n = int(cfg.batch_size)
        penalty = float(cfg.gradient_penalty or 0.0) if cfg.n_updates > 0 else 0.0
        interval = int(cfg.gradient_penalty_interval)
        history: list[dict[str, float]] = []
        n_steps_taken = 0
        stored = disc.is_recurrent and cfg.context == "stored"
        self._stored_states = self._store_states(buffer) if stored else None
        disc.train()
        # cuDNN LSTMs have no double backward, which the gradient penalty needs
        with th.backends.cudnn.flags(enabled=penalty == 0), th.set_grad_enabled(cfg.n_updates > 0):
            for _ in range(max(cfg.n_updates, 1)):
                penalised = self.disc_updates_total % interval == 0
                loss, stats = self._discriminator_loss(
                    buffer, n, length, penalty * interval if penalised else 0.0
                )
                history.append(stats)
                accuracy = 0.5 * (stats["expert_acc"] + stats["policy_acc"])
                if cfg.n_updates == 0 or (cfg.max_accuracy is not None and accuracy >= cfg.max_accuracy):
                    break
                disc.optimizer.zero_grad()
                loss.backward()
                disc.optimizer.step()
                n_steps_taken += 1
                self.disc_updates_total += 1
        disc.eval()
        keys = dict.fromkeys(key for h in history for key in h)  # the lazy penalty is in some batches only
        out = {key: float(np.mean([h[key] for h in history if key in h])) for key in keys}
        out["n_updates"] = float(n_steps_taken)
        out["learning_rate"] = float(learning_rate)
        return out

    def score_rollout(self, buffer: RolloutBuffer) -> np.ndarray:
        """D's logits ``(n_steps, n_envs)`` for the whole buffer.

        The recurrent D scores with the configured ``context``: ``"window"``, each step from a bounded window
        that ends at it (reaching back into the previous rollout); ``"carried"``, D's state carried per env
        across rollouts and reset at episode starts, exactly as the recurrent policy's.
        """
        n_steps, n_envs = buffer.buffer_size, buffer.n_envs
        obs = map_obs(buffer.observations, lambda a: a.swapaxes(0, 1))
        actions = self._buffer_actions(buffer.actions).swapaxes(0, 1)
        starts = th.as_tensor(buffer.episode_starts.T, dtype=th.float32, device=self.device)
        with th.no_grad():
            features = self._features(obs, actions, (n_envs, n_steps))
            if self.discriminator.is_recurrent and self._disc_config.context == "window":
                logits = self._windowed_logits(features, starts)
            else:
                flat, self._disc_state = self.discriminator.sequence_logits(
                    features.reshape(n_envs * n_steps, -1), starts.reshape(-1), self._disc_state
                )
                logits = flat.reshape(n_envs, n_steps)
        return logits.T.cpu().numpy()

    def _windowed_logits(self, features: th.Tensor, starts: th.Tensor, carry: bool = True) -> th.Tensor:
        """Bounded-context logits ``(n_seq, T)`` of ``features`` ``(n_seq, T, F)``.

        With ``carry`` the windows reach back into the previous rollout's last steps, and this rollout's
        last steps are kept for the next one; without it the first step starts a context.
        """
        cfg = self._disc_config
        assert cfg.window_length is not None and cfg.context_stride is not None, "resolved in _setup_model"
        context, stride = int(cfg.window_length), int(cfg.context_stride)
        n_history = context - stride
        previous = self._disc_context if carry else None
        if previous is None:  # nothing before: the first step starts a context
            n_seq, _, n_features = features.shape
            history = features.new_zeros((n_seq, n_history, n_features))
            history_starts = starts.new_ones((n_seq, n_history))
            starts = starts.clone()
            starts[:, 0] = 1.0
        else:
            history, history_starts = previous
        all_features = th.cat([history, features], dim=1)
        all_starts = th.cat([history_starts, starts], dim=1)
        if carry:
            kept = all_features.shape[1] - n_history
            self._disc_context = (all_features[:, kept:], all_starts[:, kept:])
        assert isinstance(self.discriminator, RecurrentDiscriminator), "window context needs the recurrent D"
        return self.discriminator.bounded_logits(all_features, all_starts, n_history, context, stride)

    def discriminator_logits(
        self,
        observations: Observations,
        actions: np.ndarray,
        episode_starts: np.ndarray | None = None,
        context: str | None = None,
    ) -> np.ndarray:
        """D's logits for one sequence of steps ``(T, ...)`` that starts an episode (resets at ``episode_starts``).

        For inspection and evaluation; observations are taken as given (already normalised, if needed).

        :param context: for the recurrent D, ``"carried"`` (state carried from a zero state at the first step)
            or ``"window"`` (each step from its bounded window, as in training); ``None``: the model's setting
        """
        context = self._disc_config.context if context is None else context
        if context not in CONTEXTS:
            raise ValueError(f"context must be one of {list(CONTEXTS)}, got {context!r}")
        n = int(np.asarray(actions).shape[0])
        starts = (
            np.zeros(n, dtype=np.float32)
            if episode_starts is None
            else np.asarray(episode_starts, np.float32)
        )
        starts_t = th.as_tensor(starts, device=self.device)
        with th.no_grad():
            features = self._features(map_obs(observations, np.array), np.array(actions), (n,))
            if self.discriminator.is_recurrent and context == "window":
                return self._windowed_logits(features[None], starts_t[None], carry=False)[0].cpu().numpy()
            state = self.discriminator.initial_state(1, self.device)
            logits, _ = self.discriminator.sequence_logits(features, starts_t, state)
        return logits.cpu().numpy()

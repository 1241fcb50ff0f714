"""Imitation options on top of the adversarial algorithms: a recurrent behaviour-cloning (BC) warm start, a
BC auxiliary loss kept on during RL with an annealed weight (ML-Agents' ``behavioral_cloning``), and
DAgger-style relabelling of the learner's own states by the env's registered (privileged) expert.

All three are off by default, so RIRL/IADRL/GAIL stay paper-faithful unless asked; when off they add no
callback, draw no random number and change no tensor (the model learns bit for bit what it learned before).

**Warm start** (``bc_warm_start=dict(...)``, see :class:`WarmStartConfig`): once, at the first ``learn()``
after the demonstrations are resolved, the policy is fitted to the demonstrations by maximum likelihood
under its own action distribution (Gaussian NLL for Box actions, cross-entropy for discrete ones). Whole
episodes are the sequences by default (zero LSTM state at each episode start, as in an episode of
training); with ``window_length`` they are random windows, each started from a zero state. The batches go
through the policy's own ``evaluate_actions``, sequence-major, i.e. the fast sequence path. Optionally the
critic is regressed on the demonstrations' discounted returns of ``mu * r_env`` (the env part of the
compound reward: the imitation part is unknown before D is trained and taken as 0; truncated demo episodes
are not bootstrapped). It uses its own Adam, discarded afterwards: the PPO optimizer's moments are
untouched (PPO starts with fresh moments on the cloned weights). Under ``VecNormalize`` the demonstrations
are normalised with the statistics of the moment (those of a fresh wrapper at the first ``learn()``), which
then drift under the cloned policy: prefer no observation normalisation, or pre-fitted statistics.

**Auxiliary loss** (``bc_coef > 0``): after each PPO ``train()`` (a separate step, so ``train()`` itself is
unchanged), ``bc_n_updates`` gradient steps on the BC negative log-likelihood of ``bc_batch_size`` windows
of ``bc_window_length`` steps (demonstration windows start from a zero state; DAgger windows from the LSTM
state stored in the rollout buffer). As in ML-Agents, the weight scales the *step size* of BC's own Adam,
``lr_bc = coef(t) * lr_ppo(progress)`` with ``coef(t) = bc_coef * max(0, 1 - t / bc_anneal_steps)``
(constant when ``bc_anneal_steps`` is 0/None): Adam is invariant to the scale of its loss, so a loss
weight would do nothing with a separate optimizer, and sharing PPO's Adam would mix the two losses'
moments. BC's Adam moments are not saved (a resumed run restarts them).

**DAgger** (``dagger=True`` or a dict, see :class:`DaggerConfig`; needs ``bc_coef > 0``): while the learner
collects its rollout, the registered expert (``sb3_rirl.experts``, bound to the training VecEnv, so it may
read privileged state) labels every state the learner visits with the action it would take. The learner
always acts (there is no beta-mixing of actions, so the rollout stays on-policy for PPO). The last
``n_rollouts`` labelled rollouts are kept; a ``fraction`` of every auxiliary batch is windows of them.
"""

from sb3_rirl.cloning.config import (
    DaggerConfig,
    WarmStartConfig,
    bc_coefficient,
    resolve_dagger,
    resolve_warm_start,
)
from sb3_rirl.cloning.dagger import DaggerMemory, DaggerRecorder
from sb3_rirl.cloning.losses import (
    SequenceBatch,
    bc_gradient_step,
    behavior_clone,
    concat_batches,
    demo_episodes,
    demo_nll,
    demo_windows,
    discounted_returns,
    policy_actions,
    sequence_log_prob,
)
from sb3_rirl.cloning.mixin import ImitationMixin

__all__ = [
    "DaggerConfig",
    "DaggerMemory",
    "DaggerRecorder",
    "ImitationMixin",
    "SequenceBatch",
    "WarmStartConfig",
    "bc_coefficient",
    "bc_gradient_step",
    "behavior_clone",
    "concat_batches",
    "demo_episodes",
    "demo_nll",
    "demo_windows",
    "discounted_returns",
    "policy_actions",
    "resolve_dagger",
    "resolve_warm_start",
    "sequence_log_prob",
]

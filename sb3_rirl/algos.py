"""Name -> algorithm class, in the form of rl-zoo3's ``ALGOS`` (``rl_zoo3.utils.ALGOS.update(ALGOS)``)."""

from __future__ import annotations

from stable_baselines3 import PPO
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_rirl.gail import GAIL
from sb3_rirl.gail_recurrent import AdversarialMixin
from sb3_rirl.iadrl import IADRL
from sb3_rirl.recurrent_ppo import RecurrentPPO
from sb3_rirl.rirl import RIRL

__all__ = ["ADVERSARIAL_ALGOS", "ALGOS", "get_algo"]

#: The paper's four methods plus the recurrent baseline: RIRL, IADRL, GAIL, PPO and RecurrentPPO.
#: ``rirl_tuned`` is not a second algorithm: it is RIRL under another name, so that rl-zoo3 reads its own
#: YAML file (``hyperparams/rirl_tuned.yml``: the settings that learn fastest, docs/results.md); ``rirl`` keeps
#: the paper's. ``iadrl_tuned`` is IADRL with ``rirl_tuned``'s adversarial and BC keys: its memoryless twin. ``ppo_lstm`` is sb3-contrib's RecurrentPPO with RIRL's one extra option, ``sequence_length``
#: (:mod:`sb3_rirl.recurrent_ppo`; without it, sb3-contrib's class step for step).
ALGOS: dict[str, type[BaseAlgorithm]] = {
    "rirl": RIRL,
    "rirl_tuned": RIRL,
    "iadrl": IADRL,
    "iadrl_tuned": IADRL,
    "gail": GAIL,
    "ppo": PPO,
    "ppo_lstm": RecurrentPPO,
}

#: the algorithms that take demonstrations and the adversarial settings (mu, reward_form, ...)
ADVERSARIAL_ALGOS: tuple[str, ...] = tuple(n for n, cls in ALGOS.items() if issubclass(cls, AdversarialMixin))


def get_algo(name: str) -> type[BaseAlgorithm]:
    """The algorithm class called ``name``, with a clear error for unknown names."""
    if name not in ALGOS:
        raise ValueError(f"unknown algorithm {name!r}; known: {', '.join(sorted(ALGOS))}")
    return ALGOS[name]

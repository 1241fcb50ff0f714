"""Name -> algorithm class, in the form of rl-zoo3's ``ALGOS`` (``rl_zoo3.utils.ALGOS.update(ALGOS)``)."""

from __future__ import annotations

from sb3_contrib import RecurrentPPO
from stable_baselines3 import PPO
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_rirl.gail import GAIL
from sb3_rirl.iadrl import IADRL
from sb3_rirl.rirl import RIRL

__all__ = ["ALGOS"]

#: The paper's four methods plus the recurrent baseline: RIRL, IADRL, GAIL, PPO and RecurrentPPO.
#: ``rirl_tuned`` is RIRL with the best settings measured (``hyperparams/rirl_tuned.yml``, docs/results.md);
#: ``rirl`` keeps the paper's.
ALGOS: dict[str, type[BaseAlgorithm]] = {
    "rirl": RIRL,
    "rirl_tuned": RIRL,
    "iadrl": IADRL,
    "gail": GAIL,
    "ppo": PPO,
    "ppo_lstm": RecurrentPPO,
}

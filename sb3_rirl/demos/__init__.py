"""Demonstration datasets: the :class:`Demonstrations` container, recording, save/load and interop.

A dataset holds whole episodes, their steps concatenated in episode order::

    observations[t], actions[t], rewards[t]     for t in range(len(d))   (obs before the action)
    episode_lengths[e]                          steps of episode e (> 0, sum == len(d))
    final_observations[e]                       observation after episode e's last action
    infos[key][e]                               per-episode summary: return, length, success, ...
    metadata                                    JSON: env id and config, spaces, expert, seed, version

Typical use::

    from sb3_rirl import demos
    d = demos.record("RFIDStoreSmall-v0", n_episodes=20, seed=0)   # registered expert by default
    d.save("small.npz"); d = demos.Demonstrations.load("small.npz")
    d.check_compatible(env)                                        # ValueError naming any mismatch
    obs, act, mask = d.windows(64, 32, np.random.default_rng(0))   # for recurrent discriminators

Command line: ``python -m sb3_rirl.demos --env RFIDStoreSmall-v0 --episodes 20 --seed 0 --out demos/small.npz``.
"""

from __future__ import annotations

from sb3_rirl.demos.dataset import Demonstrations, Observations
from sb3_rirl.demos.record import record
from sb3_rirl.demos.spaces import describe_space, to_jsonable

__all__ = ["Demonstrations", "Observations", "describe_space", "record", "to_jsonable"]

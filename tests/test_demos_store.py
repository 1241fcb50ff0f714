"""Demonstrations of the registered scripted store expert (single env and StoreVecEnv)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

import sb3_rirl  # noqa: F401  (registers the store ids)
from sb3_rirl import demos
from sb3_rirl.envs import make_store_vec_env
from sb3_rirl.experts import get_expert


def test_record_store_episodes_with_registered_expert(tmp_path):
    assert get_expert("RFIDStoreSmall-v0") is not None
    d = demos.record("RFIDStoreSmall-v0", n_episodes=2, seed=0)
    assert d.n_episodes == 2 and d.metadata["env_id"] == "RFIDStoreSmall-v0"
    assert d.metadata["expert"].startswith("registered:") and d.metadata["env_config"]["name"] == "small"
    assert {"success", "tags_read", "tags_total", "collisions", "terminated", "truncated"} <= set(d.infos)
    # success <=> every tag read <=> terminated (not truncated)
    np.testing.assert_array_equal(d.infos["success"], d.infos["tags_read"] == d.infos["tags_total"])
    np.testing.assert_array_equal(d.infos["success"], d.infos["terminated"])
    assert (d.episode_lengths <= gym.spec("RFIDStoreSmall-v0").max_episode_steps).all()
    assert d.actions.dtype == np.float32 and (np.abs(d.actions) <= 1).all()
    d.check_compatible(gym.make("RFIDStoreSmall-v0"))
    d.save(tmp_path / "small.npz")
    assert demos.Demonstrations.load(tmp_path / "small.npz") == d

    # A StoreVecEnv of 2 gives the same two episodes (sub-env j's first episode is seeded seed + j).
    venv = make_store_vec_env("RFIDStoreSmall-v0", 2, seed=0)
    v = demos.record(venv, n_episodes=2, seed=0)
    d.check_compatible(venv)
    for e in range(2):
        a, b = d.episode(e), v.episode(e)
        for key in ("observations", "actions", "rewards", "final_observation"):
            np.testing.assert_array_equal(a[key], b[key])
        assert a["infos"] == b["infos"]

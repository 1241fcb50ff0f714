"""Fixed-seed RIRL / IADRL / GAIL runs give the parameters recorded in ``tests/data/same_params.json``.

The record guards refactoring: moving code must not change what a seeded run learns. It holds, per
model, a digest of every parameter tensor (exact) and each tensor's sum and sum of squares (compared with a
tolerance, so that a change of BLAS or CPU does not fail the test where the digest would). After an
intended change of behaviour, rewrite it with ``python tests/test_same_params.py --write`` and say why in
the commit.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch as th

RECORD = Path(__file__).parent / "data" / "same_params.json"
TINY_POLICY = {"net_arch": [16], "lstm_hidden_size": 8}
TINY_D = {"net_arch": [16], "lstm_hidden_size": 8, "window_length": 8, "batch_size": 8}
COMMON = {"n_steps": 32, "batch_size": 32, "n_epochs": 1, "seed": 0}


def _runs() -> dict[str, Any]:
    from stable_baselines3.common.env_util import make_vec_env

    from sb3_rirl import GAIL, IADRL, RIRL
    from sb3_rirl.demos import record

    demos = record("RFIDStoreSmall-v0", n_episodes=2, seed=0)

    def env() -> Any:
        return make_vec_env("RFIDStoreSmall-v0", n_envs=2, seed=0)

    rirl_kwargs = {"policy_kwargs": TINY_POLICY, "discriminator_kwargs": TINY_D, **COMMON}
    return {
        "rirl": lambda: RIRL("MlpLstmPolicy", env(), demonstrations=demos, **rirl_kwargs),
        "rirl_bc_dagger": lambda: RIRL(
            "MlpLstmPolicy",
            env(),
            demonstrations=demos,
            mu=0.5,
            reward_form="neg_log_1m_d",
            bc_warm_start={"epochs": 1},
            bc_coef=0.5,
            bc_window_length=8,
            bc_batch_size=4,
            dagger=True,
            **rirl_kwargs,
        ),  # fmt: skip
        "iadrl": lambda: IADRL(
            "MlpPolicy",
            env(),
            demonstrations=demos,
            policy_kwargs={"net_arch": [16]},
            discriminator_kwargs={"net_arch": [16], "batch_size": 32},
            **COMMON,
        ),  # fmt: skip
        "gail": lambda: GAIL(
            "MlpPolicy",
            env(),
            demonstrations=demos,
            policy_kwargs={"net_arch": [16]},
            discriminator_kwargs={"net_arch": [16], "batch_size": 32},
            **COMMON,
        ),  # fmt: skip
    }


def _fingerprint(model: Any) -> dict[str, Any]:
    tensors = {f"policy.{k}": v for k, v in model.policy.state_dict().items()}
    tensors.update({f"discriminator.{k}": v for k, v in model.discriminator.state_dict().items()})
    digest = hashlib.sha256()
    stats = {}
    for name in sorted(tensors):
        array = tensors[name].detach().cpu().numpy().astype(np.float64)
        digest.update(name.encode() + tensors[name].detach().cpu().numpy().tobytes())
        stats[name] = [float(array.sum()), float((array**2).sum())]
    return {"sha256": digest.hexdigest(), "stats": stats}


def measure() -> dict[str, Any]:
    th.set_num_threads(1)
    out = {}
    for name, build in _runs().items():
        model = build()
        model.learn(2 * 2 * COMMON["n_steps"])
        out[name] = _fingerprint(model)
    return out


@pytest.mark.slow
def test_seeded_runs_learn_the_recorded_parameters() -> None:
    expected = json.loads(RECORD.read_text())
    measured = measure()
    assert set(measured) == set(expected)
    for name, record in expected.items():
        got = measured[name]["stats"]
        assert set(got) == set(record["stats"]), name
        for tensor, values in record["stats"].items():
            np.testing.assert_allclose(got[tensor], values, rtol=1e-5, atol=1e-6, err_msg=f"{name}: {tensor}")


if __name__ == "__main__":
    result = measure()
    for name, record in result.items():
        print(name, record["sha256"])
    if "--write" in sys.argv:
        RECORD.write_text(json.dumps(result, indent=1, sort_keys=True) + "\n")
        print("wrote", RECORD)

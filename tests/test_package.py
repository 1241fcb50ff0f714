"""The package's public surface: registration on import and the lazy algorithm exports."""

from __future__ import annotations

import subprocess
import sys

import pytest


def test_import_registers_every_env_as_highway_env_does() -> None:
    """A fresh interpreter: ``gym.register_envs(sb3_rirl)`` is all it takes to make every id."""
    code = (
        "import gymnasium as gym, sb3_rirl\n"
        "gym.register_envs(sb3_rirl)\n"
        "ids = ['RFIDStore-v0', 'RFIDStoreMedium-v0', 'RFIDStoreMediumCoverage-v0', 'RFIDStoreSmall-v0', "
        "'RFIDStoreDynamic-v0', "
        "'RacetrackNoVel-v0']\n"
        "assert all(i in gym.registry for i in ids), [i for i in ids if i not in gym.registry]\n"
        "env = gym.make('RFIDStoreSmall-v0'); env.reset(seed=0); env.step(env.action_space.sample())\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "ok"


def test_algorithms_are_exported_lazily() -> None:
    import sb3_rirl
    from sb3_rirl.algos import ALGOS
    from sb3_rirl.rirl import RIRL

    assert sb3_rirl.RIRL is RIRL and sb3_rirl.ALGOS is ALGOS
    assert {"rirl", "iadrl", "gail", "ppo", "ppo_lstm"} <= set(sb3_rirl.ALGOS)
    assert sb3_rirl.__version__ != "0.0.0"
    with pytest.raises(AttributeError, match="no attribute 'NotAnAlgorithm'"):
        _ = sb3_rirl.NotAnAlgorithm

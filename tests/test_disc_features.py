"""benchmarks/disc_features.py: which observation blocks a memoryless D keys on."""

from __future__ import annotations

import gymnasium as gym
import pytest

from sb3_rirl.iadrl import IADRL
from sb3_rirl.rirl import RIRL


@pytest.fixture
def disc_features(benchmark_module):
    return benchmark_module("disc_features")


def test_prints_accuracy_saliency_per_block_and_the_swap(disc_features, tmp_path, capsys):
    env = gym.make("RFIDStoreSmall-v0", coverage_sectors=4, max_steps=30)
    IADRL("MlpPolicy", env, n_steps=32, batch_size=32, seed=0, device="cpu").save(tmp_path / "m.zip")
    args = [str(tmp_path / "m.zip"), "--algo", "iadrl", "--episodes", "1"]
    disc_features.main([*args, "--env-kwargs", "coverage_sectors:4", "max_steps:30", "--swap", "coverage"])
    out = capsys.readouterr().out
    assert "30 policy steps" in out and "D's accuracy" in out
    for block in ("lidar_distance", "lidar_class", "rfid", "bump", "odometry", "coverage", "action"):
        assert f"{block} " in out.split("summed per block:")[1]
    assert (
        "policy steps with an expert step's coverage block" in out and "mean coverage block, policy: " in out
    )
    with pytest.raises(SystemExit):
        disc_features.main([*args, "--env-kwargs", "coverage_sectors:4", "--swap", "trail"])
    assert "unknown block 'trail'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        disc_features.main(args)  # trained with the sensor, replayed without
    assert "pass the env kwargs it was trained with" in capsys.readouterr().err


def test_a_recurrent_discriminator_is_refused(disc_features, tmp_path, capsys):
    env = gym.make("RFIDStoreSmall-v0")
    RIRL("MlpLstmPolicy", env, n_steps=32, batch_size=32, seed=0, device="cpu").save(tmp_path / "r.zip")
    with pytest.raises(SystemExit):
        disc_features.main([str(tmp_path / "r.zip"), "--algo", "rirl"])
    assert "memoryless (MLP) discriminator" in capsys.readouterr().err

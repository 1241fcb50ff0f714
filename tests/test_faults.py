"""Faults: a run killed (SIGKILL) mid-way or mid-save leaves nothing half-written, and a rerun completes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from adversarial_fixtures import TINY_POLICY, TINY_RECURRENT_D, cartpole_demos, cartpole_env
from stable_baselines3.common import save_util

from sb3_rirl.experiments import cli, report
from sb3_rirl.rirl import RIRL

ARGS = ["compare", "--env", "CartPole-v1", "--algos", "ppo", "--seed-list", "0", "1", "--timesteps", "2048",
        "--eval-episodes", "2", "--jobs", "1", "-q", "-params", "n_envs:1", "n_steps:64", "batch_size:64"]  # fmt: skip


def test_compare_killed_mid_run_resumes_without_redoing_finished_runs(tmp_path):
    out = tmp_path / "cmp"
    proc = subprocess.Popen([sys.executable, "-m", "sb3_rirl.experiments.cli", *ARGS, "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    first = out / "runs" / "ppo" / "seed_0" / "done.json"
    second = out / "runs" / "ppo" / "seed_1"
    deadline = time.time() + 240
    while not (first.is_file() and second.is_dir()) and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert first.is_file() and proc.poll() is None, "the compare should still be training its second run"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    finished = first.stat().st_mtime_ns
    assert not (second / "done.json").exists()
    assert not (out / report.TABLE).exists()  # no table beside half-done runs
    for path in out.rglob("*.tmp"):
        pytest.fail(f"half-written {path}")
    assert cli.main([*ARGS, "--out", str(out)]) == 0
    assert first.stat().st_mtime_ns == finished  # the finished run was kept as it was
    assert json.loads((second / "done.json").read_text())["spec"]["seed"] == 1
    assert len(report.read_rows(out / "runs.csv")) == 2


def test_a_save_killed_half_way_keeps_the_previous_file(tmp_path, monkeypatch):
    model = RIRL("MlpLstmPolicy", cartpole_env(), demonstrations=cartpole_demos(), n_steps=16, batch_size=16,
                 policy_kwargs=TINY_POLICY, discriminator_kwargs=TINY_RECURRENT_D, seed=0)  # fmt: skip
    model.save(tmp_path / "m")
    good = (tmp_path / "m.zip").read_bytes()
    real = save_util.save_to_zip_file

    def dies_half_way(save_path, *args, **kwargs):
        Path(save_path).write_bytes(b"PK\x03\x04 half a zip")
        raise KeyboardInterrupt("killed while saving")

    monkeypatch.setattr("stable_baselines3.common.base_class.save_to_zip_file", dies_half_way)
    with pytest.raises(KeyboardInterrupt):
        model.save(tmp_path / "m")
    assert (tmp_path / "m.zip").read_bytes() == good
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.zip"]  # no temporary file left
    monkeypatch.setattr("stable_baselines3.common.base_class.save_to_zip_file", real)
    RIRL.load(tmp_path / "m.zip")


def test_demos_killed_while_recording_or_saving_never_leave_a_partial_file(tmp_path):
    """SIGKILL `rirl demos` at several moments: the output is absent or a complete, loadable dataset."""
    from sb3_rirl.demos import Demonstrations

    for delay in (0.5, 2.0, 4.0):
        out = tmp_path / f"d{delay}.npz"
        proc = subprocess.Popen([sys.executable, "-m", "sb3_rirl.demos", "--env", "RFIDStoreSmall-v0", "--episodes",
                                 "6", "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
        time.sleep(delay)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        if out.exists():
            assert Demonstrations.load(out).n_episodes == 6
    assert (
        cli.main(
            ["demos", "--env", "RFIDStoreSmall-v0", "--episodes", "1", "--out", str(tmp_path / "ok.npz")]
        )
        == 0
    )

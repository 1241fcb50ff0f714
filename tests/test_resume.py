"""Runs that survive being stopped: SIGKILL a training after a checkpoint, run the same command again.

The resumed run must finish with the whole budget, one continuous episode CSV and a loadable model; where
the envs' state can be saved (DummyVecEnv of picklable envs, our batched StoreVecEnv) it must be the
uninterrupted run exactly (parameters, episodes, curve points); where it cannot (SubprocVecEnv) the
envs start new episodes and only the episodes in progress at the checkpoint are lost.
"""

from __future__ import annotations

import csv
import os
import pickle
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sb3_rirl import train
from sb3_rirl.experiments import callbacks, checkpoints, cli, evaluation, report, zoo


def _kill_after_checkpoint(command: list[str], run_folder, at_least: int, cwd: Path | None = None) -> dict:
    """Start ``command``, SIGKILL it once ``run_folder()`` holds a checkpoint of >= ``at_least`` steps;
    returns that checkpoint's manifest."""
    proc = subprocess.Popen(command, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    manifest = None
    try:
        deadline = time.time() + 600
        while proc.poll() is None and time.time() < deadline:
            folder = run_folder()
            manifest = None if folder is None else checkpoints.read_checkpoint(folder)
            if manifest is not None and manifest["num_timesteps"] >= at_least:
                break
            time.sleep(0.01)
        assert proc.poll() is None, "the run ended before it could be killed mid-way"
        assert manifest is not None
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    return manifest


def _same_parameters(a, b) -> bool:
    sa, sb = a.state_dict(), b.state_dict()
    return sa.keys() == sb.keys() and all(bool((sa[k] == sb[k]).all()) for k in sa)


def _same_optimizer_state(a, b) -> bool:
    sa, sb = a.state_dict()["state"], b.state_dict()["state"]
    return sa.keys() == sb.keys() and all(
        bool((sa[i][k] == sb[i][k]).all()) for i in sa for k in ("step", "exp_avg", "exp_avg_sq")
    )


def _rows(path: Path, columns: tuple[str, ...]) -> list[tuple[str, ...]]:
    with open(path) as f:
        return [tuple(r[c] for c in columns) for r in csv.DictReader(f)]


def _monitor(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    lines = path.read_text().splitlines()
    return [line for line in lines if line.startswith("#")], list(csv.DictReader(lines[1:]))


# ------------------------------------------------------------------------------------------ rirl compare
COMPARE = ["compare", "--env", "CartPole-v1", "--algos", "ppo", "--seed-list", "0", "--timesteps", "8192",
           "--eval-episodes", "2", "--jobs", "1", "-q", "--eval-freq", "2048", "--curve-episodes", "2", "--best-episodes", "2",
           "-params", "n_envs:1", "n_steps:64", "batch_size:64", "n_epochs:1", "policy_kwargs:dict(net_arch=[8])"]  # fmt: skip


@pytest.mark.slow
def test_compare_killed_after_a_checkpoint_continues_as_if_never_stopped(tmp_path, capsys):
    """1 env, seed 0: the killed and resumed comparison ends with the parameters, training episodes and
    curve points of an uninterrupted one that took no checkpoint at all."""
    reference = tmp_path / "reference"
    assert cli.main([*COMPARE, "--checkpoint-freq", "0", "--out", str(reference)]) == 0

    out = tmp_path / "cmp"
    command = [*COMPARE, "--checkpoint-freq", "512", "--out", str(out)]
    run = out / "runs" / "ppo" / "seed_0"
    manifest = _kill_after_checkpoint(
        [sys.executable, "-m", "sb3_rirl.experiments.cli", *command],
        lambda: checkpoints.resumable_run(run / "zoo", "ppo", "CartPole-v1"),
        at_least=1024,
    )
    assert manifest["env"]["exact"], manifest["env"]["reason"]
    zoo_run = checkpoints.resumable_run(run / "zoo", "ppo", "CartPole-v1")
    assert zoo_run is not None
    # only the latest is kept (the one before it too, if the kill came between committing the new
    # manifest and removing the old files: the resume removes it)
    kept = sorted(p.name for p in zoo_run.glob("checkpoint_*_steps.zip"))
    assert manifest["model"] in kept and len(kept) <= 2
    assert not (run / "trained.json").exists() and not (out / report.TABLE).exists()
    # the same folder with another budget would delete the checkpointed work: refused, naming it
    other = [*command]
    other[other.index("--timesteps") + 1] = "4096"
    files = {p: p.stat().st_mtime_ns for p in run.rglob("*") if p.is_file()}
    assert cli.main(other) == 2
    assert "ppo/seed_0 (checkpoint at" in capsys.readouterr().err
    assert {p: p.stat().st_mtime_ns for p in run.rglob("*") if p.is_file()} == files

    assert cli.main(command) == 0
    trained = report.read_rows(out / "runs.csv")
    assert [int(r["timesteps"]) for r in trained] == [8192]
    marker = (run / "trained.json").read_text()
    log = (run / "train.log").read_text()
    assert '"resumed_from"' in marker and "Resuming" in log
    # a line per checkpoint, before and after the kill, in the one log: the run's progress
    assert "checkpoint at 512 of 8,192 steps (6.2 %)" in log and "checkpoint at 7,680 of 8,192 steps" in log
    assert not list(run.rglob("checkpoint*")), "a finished run keeps no checkpoint"
    columns = ("episode", "timesteps", "return", "length")
    ref_run = reference / "runs" / "ppo" / "seed_0"
    assert _rows(run / "train_episodes.csv", columns) == _rows(ref_run / "train_episodes.csv", columns)
    curve = ("timesteps", "mode", "mean_return", "full_scan_rate")
    assert _rows(run / "curve.csv", curve) == _rows(ref_run / "curve.csv", curve)
    # the best models on validation: the same points, models and final tests as without the kill
    best = run / "best"
    assert _rows(best / "validation_curve.csv", curve) == _rows(
        ref_run / "best" / "validation_curve.csv", curve
    )
    assert callbacks.read_best(best) == callbacks.read_best(ref_run / "best")
    assert {p.name for p in best.iterdir() if p.is_dir()} == {
        b["dir"] for b in callbacks.read_best(best).values()
    }
    test = ("mode", "episode", "episode_return")
    assert _rows(out / report.BEST_EVALUATION, test) == _rows(reference / report.BEST_EVALUATION, test)
    headers, episodes = _monitor(zoo_run / "0.monitor.csv")
    assert len(headers) == 1 and len(episodes) == len(_rows(ref_run / "train_episodes.csv", columns))
    resumed, _ = evaluation.load_model(run, "CartPole-v1", "ppo")
    uninterrupted, _ = evaluation.load_model(ref_run, "CartPole-v1", "ppo")
    assert resumed.num_timesteps == 8192
    assert _same_parameters(resumed.policy, uninterrupted.policy)
    assert _same_optimizer_state(resumed.policy.optimizer, uninterrupted.policy.optimizer)


# -------------------------------------------------------------------------------------------- rirl train
SMALL = ["n_envs:2", "n_steps:64", "batch_size:64", "n_epochs:1", "policy_kwargs:dict(net_arch=[16],lstm_hidden_size=16)",
         "discriminator_kwargs:dict(net_arch=[16],lstm_hidden_size=16,window_length=16)",
         "normalize:dict(norm_obs=True,norm_reward=True)", "bc_coef:0.5"]  # fmt: skip
ENV = "RFIDStoreSmall-v0"


def _train_args(budget: int, log_folder: str) -> list[str]:
    return ["--algo", "rirl", "--env", ENV, "-n", str(budget), "--seed", "0", "--eval-freq", "-1",
            "--num-threads", "1", "-f", log_folder, "--checkpoint-freq", "512", "--resume",
            "-params", *SMALL, "demonstrations:'demos.npz'"]  # fmt: skip


@pytest.mark.slow
def test_train_killed_after_a_checkpoint_resumes_rirl_exactly(tmp_path, monkeypatch):
    """RIRL on the batched store env with VecNormalize (rewards too: the compound-reward normaliser) and the
    BC auxiliary loss (its Adam): the resumed run is the uninterrupted one, parameter for parameter."""
    monkeypatch.chdir(tmp_path)
    assert cli.main(["demos", "--env", ENV, "--episodes", "2", "--seed", "0", "--out", "demos.npz"]) == 0
    train.main(_train_args(4096, "reference"))
    reference = tmp_path / "reference" / "rirl" / f"{ENV}_1"
    assert not list(reference.glob("checkpoint*")), "a finished run keeps no checkpoint"

    run = tmp_path / "logs" / "rirl" / f"{ENV}_1"
    manifest = _kill_after_checkpoint(
        [sys.executable, "-m", "sb3_rirl.train", *_train_args(4096, "logs")],
        lambda: run if run.is_dir() else None,
        at_least=1024,
        cwd=tmp_path,
    )
    assert manifest["env"]["exact"] and manifest["vecnormalize"]
    # what a kill between committing a checkpoint and removing the one before it leaves
    (run / "checkpoint_1_steps.zip").write_bytes(b"superseded")
    before = {p.name: p.stat().st_mtime_ns for p in run.iterdir()}
    # another budget cannot continue it (the schedules depend on the budget): refused, nothing touched
    assert cli.main(["train", *_train_args(8192, "logs")]) == 2
    assert {p.name: p.stat().st_mtime_ns for p in run.iterdir()} == before

    train.main(_train_args(4096, "logs"))  # the same command again
    assert sorted(p.name for p in run.parent.iterdir()) == [f"{ENV}_1"]  # continued, not a new run
    assert not list(run.glob("checkpoint*"))
    resumed = zoo.get_algo("rirl").load(run / f"{ENV}.zip", device="cpu")
    uninterrupted = zoo.get_algo("rirl").load(reference / f"{ENV}.zip", device="cpu")
    assert resumed.num_timesteps == uninterrupted.num_timesteps == 4096
    assert resumed._total_timesteps == 4096  # learn(remaining, reset_num_timesteps=False): same progress
    assert _same_parameters(resumed.policy, uninterrupted.policy)
    assert _same_parameters(resumed.discriminator, uninterrupted.discriminator)
    assert _same_optimizer_state(resumed.discriminator.optimizer, uninterrupted.discriminator.optimizer)
    headers, episodes = _monitor(run / "monitor.csv")
    _, expected = _monitor(reference / "monitor.csv")
    assert len(headers) == 1 and [(e["r"], e["l"]) for e in episodes] == [(e["r"], e["l"]) for e in expected]
    times = [float(e["t"]) for e in episodes]
    assert times == sorted(times)
    stats = [pickle.loads((p / ENV / "vecnormalize.pkl").read_bytes()) for p in (run, reference)]
    assert np.array_equal(stats[0].obs_rms.mean, stats[1].obs_rms.mean)
    assert stats[0].ret_rms.var == stats[1].ret_rms.var
    model, normalize = evaluation.load_model(run, ENV, "rirl")  # loadable as any finished run
    assert normalize is not None and model.num_timesteps == 4096


# ------------------------------------------------------------------------------- state SB3 cannot restore
@pytest.mark.slow
def test_resume_without_the_envs_state_starts_new_episodes(tmp_path, monkeypatch):
    """SubprocVecEnv keeps its envs in other processes: the checkpoint says so, the resumed run resets
    them (new episodes; each env's random stream and Monitor clock go on), and still ends with the whole
    budget and one continuous Monitor CSV per env, short only of the episodes in progress at the checkpoint."""
    monkeypatch.chdir(tmp_path)
    args = ["--algo", "ppo", "--env", "CartPole-v1", "-n", "6144", "--seed", "0", "--eval-freq", "-1",
            "--num-threads", "1", "--vec-env", "subproc", "--checkpoint-freq", "1024", "--resume", "-f", "logs",
            "-params", "n_envs:2", "n_steps:64", "batch_size:64", "n_epochs:1", "policy_kwargs:dict(net_arch=[8])"]  # fmt: skip
    run = tmp_path / "logs" / "ppo" / "CartPole-v1_1"
    manifest = _kill_after_checkpoint(
        [sys.executable, "-m", "sb3_rirl.train", *args], lambda: run if run.is_dir() else None, 1024, tmp_path
    )
    assert not manifest["env"]["exact"] and "SubprocVecEnv" in manifest["env"]["reason"]
    assert manifest["env"]["np_random"] is not None
    train.main(args)
    model = zoo.get_algo("ppo").load(run / "CartPole-v1.zip", device="cpu")
    assert model.num_timesteps == 6144
    total = 0
    for path in sorted(run.glob("*.monitor.csv")):
        headers, episodes = _monitor(path)
        times = [float(e["t"]) for e in episodes]
        assert len(headers) == 1 and times == sorted(times)
        total += sum(int(e["l"]) for e in episodes)
    assert 6144 - 2 * 500 <= total <= 6144  # at most one unfinished (<= 500-step) episode per env lost


def test_checkpoint_arguments_and_damaged_manifests(tmp_path, capsys):
    assert zoo.split_checkpoint_args(["--algo", "ppo", "--resume"]) == (
        checkpoints.CHECKPOINT_FREQ,
        "latest",
        ["--algo", "ppo"],
    )
    assert zoo.split_checkpoint_args(["--resume", "runs/x", "--checkpoint-freq", "0"])[:2] == (0, "runs/x")
    with pytest.raises(SystemExit) as err:
        zoo.split_checkpoint_args(["--checkpoint-freq", "-5"])
    assert err.value.code == 2 and "--checkpoint-freq must be an integer >= 0" in capsys.readouterr().err
    args = ["train", "--algo", "ppo", "--env", "CartPole-v1", "-f", str(tmp_path), "--resume", str(tmp_path)]
    assert cli.main(args) == 2
    assert "no checkpoint there" in capsys.readouterr().err
    (tmp_path / checkpoints.CHECKPOINT_MANIFEST).write_bytes(b"\x80\x04 half a pickle")
    assert checkpoints.read_checkpoint(tmp_path) is None  # a damaged checkpoint counts as none
    with pytest.raises(SystemExit):
        cli.main(["compare", "--env", "CartPole-v1", "--out", str(tmp_path / "c"), "--checkpoint-freq", "-1"])

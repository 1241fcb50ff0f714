"""`rirl compare --backend ray`: every run a Ray task on a local Ray instance (2 CPUs), with the results and
folder layout of the local process pool, and a run whose Ray worker is SIGKILLed mid-training retried by
Ray from its checkpoint.

Every Ray process a test starts carries a marker in its environment, so the test can check that none is
left behind (and end any that is: they are its own)."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from sb3_rirl.experiments import checkpoints, cli, compare, evaluation, report

ray = pytest.importorskip("ray")  # a guard only: ray is in the dev extra, so CI always has it

ENV = "CartPole-v1"
PARAMS = {"n_envs": 1, "n_steps": 64, "batch_size": 64, "n_epochs": 1, "policy_kwargs": "dict(net_arch=[8])"}
MARK = "SB3_RIRL_RAY_TEST"


def _marked(mark: str) -> list[int]:
    """Processes (other than this one) with ``MARK=mark`` in their environment."""
    pids = []
    needle = f"{MARK}={mark}".encode()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            if needle in (entry / "environ").read_bytes().split(b"\0"):
                pids.append(int(entry.name))
        except OSError:  # gone, or not ours to read
            continue
    return pids


def _assert_none_left(mark: str, timeout: float = 30) -> None:
    deadline = time.time() + timeout
    while (left := _marked(mark)) and time.time() < deadline:
        time.sleep(0.2)
    for pid in left:  # ours (they carry our marker): end them, then fail
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    assert not left, f"Ray processes left behind: {left}"


@pytest.fixture
def mark(monkeypatch) -> Iterator[str]:
    """A marker inherited by every process started from here on (Ray's included)."""
    value = uuid.uuid4().hex
    monkeypatch.setenv(MARK, value)
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    yield value
    if ray.is_initialized():
        ray.shutdown()
    _assert_none_left(value)


def _layout(out: Path) -> list[str]:
    return sorted(str(p.relative_to(out)) for p in (out / "runs").rglob("*") if p.is_file())


def _rows(path: Path, columns: tuple[str, ...]) -> list[tuple[str, ...]]:
    with open(path) as f:
        return [tuple(r[c] for c in columns) for r in csv.DictReader(f)]


def test_ray_runs_match_the_local_ones(tmp_path, mark, monkeypatch):
    """The same specs on Ray (this process's Ray, which run_specs must leave running) and in-process: the
    same files, the same training episodes and the same test numbers."""
    specs = compare.make_specs(ENV, ["ppo"], [0, 1], 2048, params=PARAMS, eval_episodes=3)
    assert compare.run_specs(specs, tmp_path / "local", jobs=1, progress=False) == specs

    monkeypatch.setenv("RAY_worker_niceness", "0")  # as run_specs does for its own instance
    ray.init(address="local", num_cpus=2, include_dashboard=False)
    start = time.time()
    assert compare.run_specs(specs, tmp_path / "ray", progress=False, backend="ray") == specs
    print(f"2 runs on Ray: {time.time() - start:.1f} s")
    assert ray.is_initialized(), "run_specs shut down a Ray it did not start"
    assert compare.run_specs(specs, tmp_path / "ray", backend="ray") == []  # resume: all done, skipped
    ray.shutdown()

    local, remote = tmp_path / "local", tmp_path / "ray"
    assert _layout(remote) == _layout(local)
    for spec in specs:
        a, b = compare.run_dir(local, spec), compare.run_dir(remote, spec)
        assert compare.is_done(remote, spec)
        columns = ("episode", "timesteps", "return", "length")
        assert _rows(b / "train_episodes.csv", columns) == _rows(a / "train_episodes.csv", columns)
        assert (b / "eval_episodes.csv").read_text() == (a / "eval_episodes.csv").read_text()
        summaries = [json.loads((f / "summary.json").read_text()) for f in (a, b)]
        assert summaries[0]["summary"] == summaries[1]["summary"]
        assert summaries[0]["timesteps"] == summaries[1]["timesteps"] == 2048


def _ray_worker_of(folder: Path, task: str) -> int | None:
    """The Ray worker executing ``task`` (process title ``ray::<task>``) with a file open in ``folder``."""
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            if not (entry / "cmdline").read_bytes().startswith(f"ray::{task}".encode()):
                continue
            if any(
                str(link.readlink()).startswith(str(folder.resolve())) for link in (entry / "fd").iterdir()
            ):
                return int(entry.name)
        except OSError:
            continue
    return None


def test_a_killed_ray_worker_is_retried_from_its_checkpoint(tmp_path, mark):
    """SIGKILL the worker training ppo/seed_0 after its first checkpoints: Ray starts the task again, it
    continues from the checkpoint, and the comparison finishes as if nothing had happened."""
    out = tmp_path / "cmp"
    budget = 4096
    command = [sys.executable, "-m", "sb3_rirl.experiments.cli", "compare", "--env", ENV, "--algos", "ppo",
               "--seed-list", "0", "1", "--timesteps", str(budget), "--eval-episodes", "2", "-q",
               "--checkpoint-freq", "256", "--backend", "ray", "--jobs", "2", "--out", str(out),
               "-params", *(f"{k}:{v}" for k, v in PARAMS.items())]  # fmt: skip
    run = out / "runs" / "ppo" / "seed_0"
    start = time.time()
    log = tmp_path / "compare.log"  # a file, not a pipe: nobody reads it while the test waits
    with log.open("w") as sink:
        proc = subprocess.Popen(command, stdout=sink, stderr=subprocess.STDOUT)
    try:
        killed, manifest = None, None
        deadline = time.time() + 600  # a guard only: Ray starts slowly on a loaded machine
        while proc.poll() is None and time.time() < deadline:
            zoo_run = checkpoints.resumable_run(run / "zoo", "ppo", ENV)
            manifest = None if zoo_run is None else checkpoints.read_checkpoint(zoo_run)
            if manifest is not None and manifest["num_timesteps"] >= 512:
                killed = _ray_worker_of(run, "rirl compare ppo/seed_0")
                if killed is not None:
                    os.kill(killed, signal.SIGKILL)
                    break
            time.sleep(0.05)
        assert killed is not None and manifest is not None, "no Ray worker to kill mid-run"
        assert manifest["num_timesteps"] < budget
        proc.wait(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    print(
        f"killed pid {killed} at >= {manifest['num_timesteps']} steps; compare took {time.time() - start:.1f} s"
    )
    assert proc.returncode == 0, log.read_text()

    assert [int(r["timesteps"]) for r in report.read_rows(out / "runs.csv")] == [budget, budget]
    for seed in (0, 1):
        assert (out / "runs" / "ppo" / f"seed_{seed}" / "done.json").is_file()
    trained = json.loads((run / "trained.json").read_text())
    assert trained["timesteps"] == budget and "resumed_from" in trained  # continued, not started again
    assert "Resuming" in (run / "train.log").read_text()
    assert not list(run.rglob("checkpoint*")), "a finished run keeps no checkpoint"
    (monitor,) = run.glob("zoo/ppo/*/0.monitor.csv")  # one continuous Monitor CSV
    lines = monitor.read_text().splitlines()
    assert sum(line.startswith("#") for line in lines) == 1
    episodes = list(csv.DictReader(lines[1:]))
    times = [float(e["t"]) for e in episodes]
    assert times == sorted(times) and sum(int(e["l"]) for e in episodes) <= budget
    assert len(report.read_rows(run / "train_episodes.csv")) == len(episodes)
    model, _ = evaluation.load_model(run, ENV, "ppo")
    assert model.num_timesteps == budget
    _assert_none_left(mark)  # the compare's own Ray instance went with it


def test_backend_arguments_are_checked(tmp_path, mark, monkeypatch, capsys):
    """Before anything trains: ray flags without --backend ray, a request no node can meet (the Ray
    instance run_specs started for it is shut down again), and a missing Ray naming the extra."""
    base = ["compare", "--env", ENV, "--algos", "ppo", "--out", str(tmp_path / "c"), "-q"]
    assert cli.main([*base, "--address", "auto"]) == 2
    assert "--address need(s) --backend ray" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main([*base, "--backend", "ray", "--ray-gpus", "-1"])
    assert not (tmp_path / "c").exists()

    specs = compare.make_specs(ENV, ["ppo"], [0], 64, params=PARAMS, eval_episodes=1)
    with pytest.raises(ValueError, match="no node of the local Ray instance has the 1 CPU"):
        compare.run_specs(specs, tmp_path / "c", jobs=1, progress=False, backend="ray", ray_gpus=1000)
    assert not ray.is_initialized()
    with pytest.raises(ValueError, match="unknown backend"):
        compare.run_specs(specs, tmp_path / "c", backend="dask")

    monkeypatch.setitem(sys.modules, "ray", None)  # as if it were not installed
    assert cli.main([*base, "--backend", "ray"]) == 2
    assert "pip install 'sb3-rirl[ray]'" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()

"""`rirl compare` / `rirl plot` on a tiny budget: every artefact, resume without retraining, plot from CSVs."""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from sb3_rirl.experiments import cli, compare, evaluation, report

ENV = "RFIDStoreSmall-v0"
TINY = [
    "n_envs:2",
    "n_steps:64",
    "batch_size:64",
    "n_epochs:1",
    "policy_kwargs:dict(net_arch=[16])",
    "discriminator_kwargs:dict(net_arch=[16],window_length=16)",
]
ARGS = [
    "--env",
    ENV,
    "--algos",
    "ppo",
    "rirl",
    "--seeds",
    "2",
    "--timesteps",
    "1024",
    "--eval-episodes",
    "3",
    "-q",
]


def _mtimes(out):
    return {p: p.stat().st_mtime_ns for p in (out / "runs").rglob("done.json")}


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """TINY plus demonstrations recorded with `rirl demos` (the same for every run)."""
    path = tmp_path_factory.mktemp("demos") / "small.npz"
    assert cli.main(["demos", "--env", ENV, "--episodes", "2", "--seed", "0", "--out", str(path)]) == 0
    return [*TINY, f"demonstrations:{str(path)!r}"]


@pytest.fixture(scope="module")
def finished(tmp_path_factory, tiny):
    out = tmp_path_factory.mktemp("cmp")
    assert cli.main(["compare", *ARGS, "--out", str(out), "--jobs", "2", "-params", *tiny]) == 0
    return out


def test_compare_writes_every_artefact(finished):
    out = finished
    for name in (
        *report.FIGURES,
        report.TABLE,
        "training.csv",
        "evaluation.csv",
        "runs.csv",
        "compare.json",
    ):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    for algo in ("ppo", "rirl"):
        for seed in (0, 1):
            assert (out / "runs" / algo / f"seed_{seed}" / "done.json").is_file()
            # `rirl evaluate OUT/runs/<algo>/seed_<s>` finds the run's model
            assert evaluation.find_model(out / "runs" / algo / f"seed_{seed}", ENV).name == f"{ENV}.zip"
    with open(out / "runs.csv") as f:
        runs = list(csv.DictReader(f))
    assert sorted((r["algo"], r["train_seed"]) for r in runs) == [
        ("ppo", "0"),
        ("ppo", "1"),
        ("rirl", "0"),
        ("rirl", "1"),
    ]
    assert all(int(r["timesteps"]) >= 1024 for r in runs)
    with open(out / "evaluation.csv") as f:
        test = list(csv.DictReader(f))
    # 3 test episodes x 2 modes x 4 runs, plus the expert's 3 on the same seeds
    assert len(test) == 3 * 2 * 4 + 3
    assert {r["seed"] for r in test} == {"10000", "10001", "10002"}
    assert {r["mode"] for r in test if r["algo"] != "expert"} == {"stochastic", "deterministic"}
    with open(out / "training.csv") as f:
        training = list(csv.DictReader(f))
    # 1024 steps on 2 envs: every run finished at least 2 training episodes (step limit 450), logged in order
    limit = gym.spec(ENV).max_episode_steps
    for algo in ("ppo", "rirl"):
        for seed in ("0", "1"):
            rows = [r for r in training if r["algo"] == algo and r["train_seed"] == seed]
            assert len(rows) >= 2 and all(0 < int(r["length"]) <= limit for r in rows)
            assert [int(r["episode"]) for r in rows] == list(range(len(rows)))
    table = (out / report.TABLE).read_text()
    assert "## stochastic actions" in table and "## deterministic actions" in table
    assert "| rirl | 2 |" in table and "| expert | - | 100.0" in table


def test_table_lists_each_seeds_full_scan_rate(finished):
    with open(finished / "evaluation.csv") as f:
        test = list(csv.DictReader(f))
    lines = (finished / report.TABLE).read_text().splitlines()
    header = next(line for line in lines if line.startswith("| algorithm"))
    column = [c.strip() for c in header.strip("|").split("|")].index("full-scan % per seed")
    stochastic = lines.index("## stochastic actions")
    for algo in ("ppo", "rirl"):
        row = next(line for line in lines[stochastic:] if line.startswith(f"| {algo} |"))
        cell = [c.strip() for c in row.strip("|").split("|")][column]
        expected = []
        for seed in ("0", "1"):
            rows = [
                r for r in test if r["algo"] == algo and r["train_seed"] == seed and r["mode"] == "stochastic"
            ]
            expected.append(
                f"{100 * np.mean([evaluation.EpisodeMetrics.from_row(r).finished for r in rows]):.0f}"
            )
        assert cell == " / ".join(expected)


def test_compare_resumes_without_retraining(finished, tiny):
    before = _mtimes(finished)
    specs = compare.make_specs(
        ENV,
        ["ppo", "rirl"],
        2,
        1024,
        params=cli.build_parser().parse_args(["compare", *ARGS, "--out", "x", "-params", *tiny]).hyperparams,
        eval_episodes=3,
    )
    assert all(compare.is_done(finished, s) for s in specs)
    assert compare.run_specs(specs, finished, jobs=1, progress=False) == []
    assert cli.main(["compare", *ARGS, "--out", str(finished), "--jobs", "1", "-params", *tiny]) == 0
    assert _mtimes(finished) == before
    # a changed budget is not the same run: it trains again
    changed = [
        s
        for s in compare.make_specs(
            ENV, ["ppo"], [0], 320, params={"n_envs": 2, "n_steps": 64, "batch_size": 64}, eval_episodes=3
        )
    ]
    assert not compare.is_done(finished, changed[0])


def test_changed_test_settings_re_evaluate_without_retraining(tmp_path):
    """Only the final test's settings changed: the trained model is re-tested, never retrained, and no
    merged table from the earlier settings is left while the runs change."""
    out = tmp_path / "cmp"
    args = ["compare", "--env", "CartPole-v1", "--algos", "ppo", "--seeds", "1", "--timesteps", "128", "-q",
            "--out", str(out), "-params", "n_envs:1", "n_steps:64", "batch_size:64"]  # fmt: skip
    assert cli.main([*args, "--eval-episodes", "2"]) == 0
    folder = out / "runs" / "ppo" / "seed_0"
    model_zip = next(folder.glob("zoo/**/CartPole-v1.zip"))
    trained = (model_zip.stat().st_mtime_ns, (folder / "trained.json").read_text())
    assert len(report.read_rows(out / "evaluation.csv")) == 2 * 2  # episodes x modes
    seen = {}
    real = compare.evaluate_run

    def spy(spec, out_, model=None, normalize=None):
        seen["results_md"] = (out / report.TABLE).exists()
        return real(spec, out_, model, normalize)

    compare.evaluate_run = spy
    try:
        assert cli.main([*args, "--eval-episodes", "3", "--jobs", "1"]) == 0
    finally:
        compare.evaluate_run = real
    assert seen == {"results_md": False}  # the old table was gone before the run changed
    assert (model_zip.stat().st_mtime_ns, (folder / "trained.json").read_text()) == trained
    assert len(report.read_rows(out / "evaluation.csv")) == 3 * 2
    assert json.loads((folder / "done.json").read_text())["spec"]["eval_episodes"] == 3


def _cartpole_spec(timesteps: int) -> compare.RunSpec:
    """PPO seed 0 on CartPole-v1, 1 env x 64 steps per rollout, 1 test episode."""
    params = {"n_envs": 1, "n_steps": 64, "batch_size": 64}
    return compare.make_specs("CartPole-v1", ["ppo"], [0], timesteps, params=params, eval_episodes=1)[0]


def test_unfinished_run_is_redone(tmp_path):
    spec = _cartpole_spec(64)
    folder = compare.run_dir(tmp_path, spec)
    folder.mkdir(parents=True)
    (folder / "stale.txt").write_text("crashed half way")
    assert compare.run_specs([spec], tmp_path, jobs=1, progress=False) == [spec]
    assert compare.is_done(tmp_path, spec) and not (folder / "stale.txt").exists()


def test_a_run_trained_with_other_settings_is_refused_not_deleted(tmp_path, capsys):
    """A rerun on the same --out with another budget names the run and the change and leaves every file
    as it was (also through run_specs); --retrain replaces the run."""
    out = tmp_path / "cmp"
    args = ["compare", "--env", "CartPole-v1", "--algos", "ppo", "--seeds", "1", "--eval-episodes", "1", "-q",
            "--jobs", "1", "--out", str(out), "-params", "n_envs:1", "n_steps:64", "batch_size:64"]  # fmt: skip
    assert cli.main([*args, "--timesteps", "128"]) == 0
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert cli.main([*args, "--timesteps", "192"]) == 2
    err = capsys.readouterr().err
    assert "ppo/seed_0 (finished training): timesteps 128 -> 192" in err and "--retrain" in err
    spec = _cartpole_spec(192)
    with pytest.raises(FileExistsError, match="timesteps 128 -> 192"):
        compare.run_specs([spec], out, jobs=1, progress=False)
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    assert cli.main([*args, "--timesteps", "192", "--retrain"]) == 0
    assert json.loads((out / "runs" / "ppo" / "seed_0" / "trained.json").read_text())["timesteps"] == 192


def test_plot_regenerates_from_csvs_alone(finished, tmp_path):
    copy = tmp_path / "copy"
    copy.mkdir()
    for name in ("training.csv", "evaluation.csv", "runs.csv", "compare.json"):
        shutil.copy(finished / name, copy / name)
    assert cli.main(["plot", str(copy)]) == 0
    for name in (*report.FIGURES, report.TABLE):
        assert (copy / name).stat().st_size > 0
    assert (copy / report.TABLE).read_text() == (finished / report.TABLE).read_text()
    assert json.loads((copy / "compare.json").read_text())["env_id"] == ENV
    with pytest.raises(FileNotFoundError, match="run `rirl compare"):
        report.plot(tmp_path / "empty")


def test_clear_errors(tmp_path, capsys):
    assert cli.main(["compare", "--env", ENV, "--algos", "ppo", "sac9", "--out", str(tmp_path)]) == 2
    assert "unknown algorithm(s) sac9" in capsys.readouterr().err
    assert cli.main(["compare", "--env", "RFIDStoreHuge-v0", "--algos", "ppo", "--out", str(tmp_path)]) == 2
    assert "unknown environment id 'RFIDStoreHuge-v0'" in capsys.readouterr().err
    (tmp_path / "ppo.yml").write_text(f"{ENV}:\n  n_timesteps: [1e5\n")
    assert (
        cli.main(
            ["compare", "--env", ENV, "--algos", "ppo", "--conf-dir", str(tmp_path), "--out", str(tmp_path)]
        )
        == 2
    )
    assert "malformed YAML" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()  # nothing trained


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie waiting for its reaper counts as exited)."""
    stat = Path(f"/proc/{pid}/stat")
    if stat.exists():
        return stat.read_text().rsplit(")", 1)[1].split()[0] != "Z"
    try:
        os.kill(pid, 0)
    except OSError:
        return False
    return True


def test_pool_workers_exit_when_compare_is_killed():
    script = (
        "import os, time\n"
        "from sb3_rirl.experiments import compare\n"
        "pool = compare.worker_pool(1)\n"
        "print(pool.submit(os.getpid).result(), flush=True)\n"
        "pool.submit(time.sleep, 120)\n"
        "time.sleep(0.5)\n"
        "os.kill(os.getpid(), 9)\n"
    )
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert proc.returncode == -9, proc.stderr
    worker = int(proc.stdout.split()[0])
    deadline = time.monotonic() + 60  # liveness wait, not a speed check: the watcher polls every 0.5 s
    while _alive(worker) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _alive(worker), "a pool worker outlived the killed compare process"


def test_a_run_from_another_checkout_counts_as_the_same_run():
    """The packaged YAML file is compared by name: a run trained from one worktree is not retrained from
    another (its absolute path differs), while a user's own file still counts by its path."""
    base = {"algo": "rirl", "seed": 0, "conf": "/work/a/sb3_rirl/hyperparams/rirl.yml", "eval_episodes": 3}
    moved = {**base, "conf": "/tmp/clone/sb3_rirl/hyperparams/rirl.yml"}
    assert compare.comparable(base) == compare.comparable(moved)
    assert compare.training_part(base) == compare.training_part(moved)
    other = {**base, "conf": "/work/a/sb3_rirl/hyperparams/rirl_tuned.yml"}
    mine = {**base, "conf": "/home/me/rirl.yml"}
    assert compare.comparable(base) != compare.comparable(other)
    assert compare.comparable(mine) == mine

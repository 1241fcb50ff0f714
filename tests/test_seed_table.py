"""benchmarks/seed_table.py and the interval helpers in experiments/report.py it is built on."""

from __future__ import annotations

import csv
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from sb3_rirl.experiments import report


def test_mean_interval_and_welch_against_hand_values():
    assert report.mean_interval([3.0]) == (3.0, 0.0)
    mean, half = report.mean_interval([1.0, 2.0, 6.0])
    assert mean == 3.0 and half == pytest.approx(4.303 * np.std([1, 2, 6], ddof=1) / math.sqrt(3))
    a, b = [30.0, 31.5, 10.5, 25.0], [14.5, 15.0, 25.0, 21.5, 9.5]
    va, vb = np.var(a, ddof=1) / 4, np.var(b, ddof=1) / 5
    dof = (va + vb) ** 2 / (va**2 / 3 + vb**2 / 4)
    diff, half, got_dof = report.welch_interval(a, b)
    assert diff == pytest.approx(np.mean(a) - np.mean(b)) and got_dof == pytest.approx(dof)
    assert 4 < dof < 5 and half == pytest.approx(report.t_quantile_975(4) * math.sqrt(va + vb))
    assert report.welch_interval([1.0, 1.0], [0.0, 0.0]) == (1.0, 0.0, math.inf)
    with pytest.raises(ValueError, match="at least 2 values on each side, got 1 and 2"):
        report.welch_interval([1.0], [1.0, 2.0])
    with pytest.raises(ValueError, match="at least one value"):
        report.mean_interval([])


def _compare_folder(root: Path, algo: str, finished: dict[tuple[str, int], list[bool]]) -> Path:
    root.mkdir(parents=True)
    with open(root / "evaluation.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=["algo", "train_seed", "mode", "episode", "finished", "steps"])
        writer.writeheader()
        for (mode, seed), flags in finished.items():
            for k, flag in enumerate(flags):
                writer.writerow({"algo": algo, "train_seed": seed, "mode": mode, "episode": k, "finished": flag,
                                 "steps": 10 * (k + 1)})  # fmt: skip
    return root


def _monitor(root: Path, algo: str, seed: int, lengths: list[int]) -> None:
    run = root / "runs" / algo / f"seed_{seed}" / "zoo" / algo / "Env-v0_1"
    run.mkdir(parents=True)
    with open(run / "0.monitor.csv", "w") as f:
        f.write("#" + json.dumps({"t_start": 0.0, "env_id": "Env-v0"}) + "\n")
        f.write("r,l,t\n" + "".join(f"1.0,{n},{k}.0\n" for k, n in enumerate(lengths)))


@pytest.fixture
def seed_table(monkeypatch, benchmark_module):
    seed_table = benchmark_module("seed_table")

    def run(*argv: str) -> None:
        monkeypatch.setattr(sys, "argv", ["seed_table.py", *argv])
        seed_table.main()

    return run


def test_table_pools_folders_per_label_and_compares_with_the_reference(tmp_path, seed_table, capsys):
    a = _compare_folder(
        tmp_path / "a", "rirl", {("stochastic", 0): [True, False], ("stochastic", 1): [True] * 2}
    )
    b = _compare_folder(tmp_path / "b", "rirl", {("stochastic", 2): [False, False]})
    c = _compare_folder(tmp_path / "c", "iadrl", {("stochastic", s): [s == 0, False] for s in range(3)})
    seed_table("--reference", "IADRL", "--runs", f"R={a}:rirl", f"R={b}:rirl", f"IADRL={c}:iadrl")
    out = capsys.readouterr().out
    mean, half = report.mean_interval([50.0, 100.0, 0.0])
    diff, dhalf, dof = report.welch_interval([50.0, 100.0, 0.0], [50.0, 0.0, 0.0])
    assert (
        f"| R | 0, 1, 2 | {mean:.1f} ± {half:.1f} (50.0 / 100.0 / 0.0); {diff:+.1f} ± {dhalf:.1f} (df {dof:.1f}) |"
        in out
    )
    assert "| IADRL | 0, 1, 2 | 16.7 ± " in out
    seed_table("--metric", "steps", "--runs", f"R={a}:rirl")
    assert "| R | 0, 1 | 15.0 ± 0.0 (15.0 / 15.0) |" in capsys.readouterr().out
    (a / report.BEST_EVALUATION).write_text((c / "evaluation.csv").read_text().replace("iadrl", "rirl"))
    seed_table("--reference", "final", "--runs", f"final={a}:rirl", f"best={a}:rirl@best")
    out = capsys.readouterr().out  # @best reads the best models' test: here c's values
    assert "| best | 0, 1, 2 | 16.7 ± " in out and "| final | 0, 1 | 75.0 ± " in out


def test_training_finish_rate_counts_the_episodes_ending_in_the_window(tmp_path, seed_table, capsys):
    root = tmp_path / "cmp"
    root.mkdir()
    _monitor(root, "rirl", 0, [100, 40, 100, 40, 40])  # ends at 100, 140, 240, 280, 320
    _monitor(root, "rirl", 1, [100, 100, 100, 100])  # ends at 100, 200, 300, 400
    seed_table("--metric", "train_finished", "--limit", "100", "--from", "100", "--to", "300",
               "--runs", f"R={root}:rirl")  # fmt: skip
    # seed 0: 2 of the 3 episodes ending in (100, 300] are shorter than 100 steps; seed 1: 0 of 2
    assert "| R | 0, 1 | 33.3 ± 423.5 (66.7 / 0.0) |" in capsys.readouterr().out


def test_training_csv_stands_in_for_the_monitors_of_copied_artefacts(tmp_path, seed_table, capsys):
    import shutil

    from sb3_rirl.experiments.compare import read_monitor

    root = tmp_path / "cmp"
    root.mkdir()
    _monitor(root, "rirl", 0, [100, 40, 100, 40, 40])
    _monitor(root, "rirl", 1, [100, 100, 100, 100])
    argv = (
        "--metric",
        "train_finished",
        "--limit",
        "100",
        "--from",
        "100",
        "--to",
        "300",
        "--runs",
        f"R={root}:rirl",
    )
    seed_table(*argv)
    from_monitors = capsys.readouterr().out
    with open(root / "training.csv", "w", newline="") as f:  # as rirl compare merges them
        writer = csv.DictWriter(
            f, fieldnames=["algo", "train_seed", "episode", "timesteps", "return", "length", "time"]
        )
        writer.writeheader()
        for seed in (0, 1):
            for e in read_monitor(root / "runs" / "rirl" / f"seed_{seed}" / "zoo" / "rirl" / "Env-v0_1"):
                writer.writerow({"algo": "rirl", "train_seed": seed, **e})
    shutil.rmtree(root / "runs")
    seed_table(*argv)
    assert capsys.readouterr().out == from_monitors and "(66.7 / 0.0)" in from_monitors
    with pytest.raises(SystemExit, match="holds no episodes of 'iadrl'"):
        seed_table(*argv[:-1], f"R={root}:iadrl")


def test_bad_runs_are_named(tmp_path, seed_table):
    a = _compare_folder(tmp_path / "a", "rirl", {("stochastic", 0): [True]})
    with pytest.raises(SystemExit, match="seed 0 of 'R' is already in another folder"):
        seed_table("--runs", f"R={a}:rirl", f"R={a}:rirl")
    with pytest.raises(SystemExit, match="no finished values for"):
        seed_table("--runs", f"R={a}:iadrl")
    with pytest.raises(SystemExit, match="no evaluation.csv"):
        seed_table("--runs", f"R={tmp_path}:rirl")
    with pytest.raises(SystemExit, match="was it run with --best-episodes"):
        seed_table("--runs", f"R={a}:rirl@best")
    with pytest.raises(SystemExit, match="has no column 'nope'"):
        seed_table("--metric", "nope", "--runs", f"R={a}:rirl")


def test_a_single_runs_artefacts_count_as_its_seed(tmp_path, seed_table, capsys):
    run = tmp_path / "run"
    run.mkdir()
    (run / "trained.json").write_text(json.dumps({"spec": {"algo": "iadrl", "seed": 4}}))
    with open(run / "eval_episodes.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=["mode", "episode", "finished", "steps"])
        writer.writeheader()
        for k, (mode, flag) in enumerate(
            [("stochastic", True), ("stochastic", False), ("deterministic", True)]
        ):
            writer.writerow({"mode": mode, "episode": k, "finished": flag, "steps": 100 * (k + 1)})
    other = _compare_folder(tmp_path / "c", "iadrl", {("stochastic", 0): [False, False]})
    seed_table("--runs", f"A={run}:iadrl", f"A={other}:iadrl")
    assert "| A | 0, 4 | 25.0 ± " in capsys.readouterr().out  # seeds 0 (0 %) and 4 (50 %)
    seed_table("--metric", "steps", "--runs", f"A={run}:iadrl")
    assert "| A | 4 | 150.0 (150.0) | 300.0 (300.0) |" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="a run of 'iadrl', not 'rirl'"):
        seed_table("--runs", f"A={run}:rirl")

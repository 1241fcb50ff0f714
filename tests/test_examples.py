"""Every example runs as is on a tiny budget (its own command-line flags) and writes what it promises."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def run_example(name: str, *args: str, cwd: Path) -> str:
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, str(ROOT / "examples" / name), *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    return proc.stdout


def test_quickstart(tmp_path):
    out = run_example(
        "quickstart.py",
        "--timesteps",
        "512",
        "--demo-episodes",
        "2",
        "--eval-episodes",
        "2",
        "--out",
        "qs",
        cwd=tmp_path,
    )
    for name in ("rirl.zip", "summary.json", "episodes.csv", "episode.gif"):
        assert (tmp_path / "qs" / name).is_file(), name
    assert (
        "deterministic: full-scan" in out
        and "stochastic: full-scan" in out
        and "expert: full-scan 100%" in out
    )


def test_compare_baselines(tmp_path):
    demos = tmp_path / "demos.npz"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "sb3_rirl.demos",
            "--env",
            "RFIDStoreSmall-v0",
            "--episodes",
            "2",
            "--out",
            str(demos),
        ],
        check=True,
        capture_output=True,
    )
    args = [
        "--timesteps",
        "128",
        "--seeds",
        "1",
        "--eval-episodes",
        "2",
        "--algos",
        "ppo",
        "iadrl",
        "--tiny",
        "--jobs",
        "1",
    ]
    out = run_example(
        "compare_baselines.py", *args, "--demonstrations", str(demos), "--out", "cmp", cwd=tmp_path
    )
    assert "| iadrl | 1 |" in out
    for name in (
        "fig6_training_reward.png",
        "fig7_training_steps.png",
        "fig8_unscanned_cdf.png",
        "results.md",
    ):
        assert (tmp_path / "cmp" / name).is_file()


@pytest.mark.parametrize("seed", [0])
def test_cartpole_novel_own_demos(tmp_path, seed):
    args = [
        "--expert-timesteps",
        "1000",
        "--timesteps",
        "256",
        "--episodes",
        "2",
        "--eval-episodes",
        "2",
        "--seed",
        str(seed),
    ]
    out = run_example("cartpole_novel_own_demos.py", *args, "--out", "cp", cwd=tmp_path)
    assert "recorded 2 episodes" in out and "rirl deterministic: mean return" in out
    from sb3_rirl.demos import Demonstrations

    demos = Demonstrations.load(tmp_path / "cp" / "demos.npz")
    assert demos.n_episodes == 2
    # stored observations went through the velocity mask (CartPole: indices 1 and 3)
    assert (demos.observations[:, [1, 3]] == 0).all() and (demos.observations[:, 0] != 0).any()

"""benchmarks/bc_alone.py from saved demonstration files (``--demos LABEL=PATH``)."""

from __future__ import annotations

import csv
import math
import subprocess
import sys
from pathlib import Path

from sb3_rirl import demos

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "bc_alone.py"


def _run(*argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(SCRIPT), *argv], capture_output=True, text=True, timeout=600)


def test_bc_alone_clones_each_file_and_labels_its_rows(tmp_path):
    files = {}
    for label, kwargs in {"clean": {}, "intended": {"noise": 0.5, "store_action": "intended"}}.items():
        files[label] = tmp_path / f"{label}.npz"
        demos.record("RFIDStoreSmall-v0", n_episodes=2, seed=0, **kwargs).save(files[label])
    out = tmp_path / "out"
    argv = [
        "--env",
        "RFIDStoreSmall-v0",
        "--seeds",
        "0",
        "--eval-episodes",
        "1",
        "--out",
        str(out),
        "--demos",
    ]
    proc = _run(*argv, *(f"{k}={v}" for k, v in files.items()))
    assert proc.returncode == 0, proc.stderr[-2000:]
    with open(out / "bc_alone.csv") as f:
        rows = list(csv.DictReader(f))
    assert [(r["expert"], r["mode"]) for r in rows] == [
        ("clean", "stochastic"), ("clean", "deterministic"), ("intended", "stochastic"), ("intended", "deterministic"),
    ]  # fmt: skip
    nll = {r["expert"]: float(r["demo_nll"]) for r in rows}
    assert all(math.isfinite(v) for v in nll.values()) and nll["clean"] != nll["intended"]
    assert "| intended | deterministic | 1 |" in proc.stdout


def test_bc_alone_refuses_a_missing_file(tmp_path):
    proc = _run("--demos", f"x={tmp_path / 'none.npz'}", "--out", str(tmp_path / "out"))
    assert proc.returncode == 2 and "--demos takes LABEL=PATH of an existing file" in proc.stderr

"""`rirl compare` / `rirl evaluate` on RacetrackNoVel-v0 (short horizon, tiny budgets): racetrack metrics.

Checks the generic episode-end info metrics (crash rate, distance driven, success) against the per-episode
rows they summarise, the racetrack table and Fig 8 (CDF of distance driven), and the CSV round trip.
"""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from sb3_rirl.envs.racetrack import ENV_ID
from sb3_rirl.experiments import cli, evaluation, report
from sb3_rirl.experiments.evaluation import EpisodeMetrics

HORIZON = 30
TINY = {
    "n_envs": 2,
    "n_steps": 64,
    "batch_size": 64,
    "n_epochs": 1,
    "policy_kwargs": "dict(net_arch=[16], lstm_hidden_size=16)",
    "discriminator_kwargs": "dict(net_arch=[16], lstm_hidden_size=16, window_length=8)",
    "demonstrations": {"expert": "scripted", "episodes": 2},
}


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A tiny comparison through the command line, with the horizon shortened by ``--env-kwargs``."""
    from sb3_rirl.experiments import cli

    out = tmp_path_factory.mktemp("racetrack")
    params = [f"{k}:{v!r}" if not isinstance(v, dict) else f"{k}:dict(**{v!r})" for k, v in TINY.items()]
    argv = ["compare", "--env", ENV_ID, "--algos", "ppo_lstm", "rirl", "--seeds", "1", "--timesteps", "128"]
    argv += [
        "--jobs",
        "1",
        "-q",
        "--eval-episodes",
        "3",
        "--out",
        str(out),
        "--env-kwargs",
        f"horizon:{HORIZON}",
    ]
    assert cli.main([*argv, "-params", *params]) == 0
    return out


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_compare_writes_racetrack_artefacts(finished):
    for name in (*report.FIGURES[:2], "fig8_distance_cdf.png", report.TABLE, "evaluation.csv", "runs.csv"):
        assert (finished / name).stat().st_size > 0, name
    assert not (finished / report.FIGURES[2]).exists()  # no tags on the racetrack: no unscanned CDF
    table = (finished / report.TABLE).read_text()
    assert "| success % | crash % | collision % | distance at end (mean) |" in table
    assert "full-scan" not in table
    # the expert drives the whole (short) horizon on every test seed without a crash
    assert "| expert | - | 100.0 | 0.0 | 0.0 |" in table
    assert "| ppo_lstm | 1 |" in table and "| rirl | 1 |" in table


def test_racetrack_rows_and_summaries_agree(finished):
    rows = _rows(finished / "evaluation.csv")
    assert len(rows) == 3 * 2 * 2 + 3  # 3 test episodes x 2 modes x 2 runs + the expert's 3
    for r in rows:
        steps, terminated, success = int(r["steps"]), r["terminated"] == "True", r["finished"] == "True"
        assert 0 < steps <= HORIZON
        assert success == (steps == HORIZON and not terminated)  # is_success: reached the horizon
        assert float(r["info.distance"]) >= 0.0 and r["info.crashed"] in ("0.0", "1.0")
        assert math.isnan(float(r["unscanned_pct"])) and math.isnan(float(r["efficiency"]))
    expert = [r for r in rows if r["algo"] == "expert"]
    assert all(float(r["info.distance"]) >= 5.0 * 0.2 * HORIZON for r in expert)  # >= 5 m/s, 0.2 s a step
    summary = json.loads((finished / "runs" / "rirl" / "seed_0" / "summary.json").read_text())["summary"]
    for mode, s in summary.items():
        mine = [r for r in rows if r["algo"] == "rirl" and r["mode"] == mode]
        crashed = [
            float(r["info.crashed"]) > 0 or (r["terminated"] == "True" and r["finished"] == "False")
            for r in mine
        ]
        assert s["crash_rate"] == pytest.approx(np.mean(crashed))
        assert s["success_rate"] == pytest.approx(np.mean([r["finished"] == "True" for r in mine]))
        assert s["mean_distance"] == pytest.approx(np.mean([float(r["info.distance"]) for r in mine]))
        assert s["crash_rate"] + s["success_rate"] == pytest.approx(1.0)  # every episode ends one way


def test_plot_redraws_racetrack_table(finished, tmp_path):
    for name in ("training.csv", "evaluation.csv", "runs.csv", "compare.json"):
        (tmp_path / name).write_bytes((finished / name).read_bytes())
    paths = report.plot(tmp_path)
    assert set(paths) == {*report.FIGURES[:2], "fig8_distance_cdf.png", report.TABLE}
    assert (tmp_path / report.TABLE).read_text() == (finished / report.TABLE).read_text()


def test_evaluate_expert_cli_reports_racetrack_metrics(tmp_path):
    args = ["evaluate", "expert", "--env", ENV_ID, "--episodes", "2", "--out", str(tmp_path)]
    assert cli.main([*args, "--env-kwargs", f"horizon:{HORIZON}"]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())["summary"]["expert"]
    assert s["success_rate"] == 1.0 and s["crash_rate"] == 0.0 and s["median_steps"] == HORIZON
    assert s["mean_distance"] > 0 and s["mean_on_road"] == 1.0


def test_episode_info_keeps_numeric_scalars_only():
    info = {
        "speed": np.float32(9.5),
        "crashed": np.True_,
        "distance": 12,
        "action": np.zeros(2),
        "rewards": {"a": 1.0},
        "is_success": True,  # has its own column
        "TimeLimit.truncated": True,
        "name": "x",
    }
    assert evaluation.episode_info(info) == {"speed": 9.5, "crashed": 1.0, "distance": 12.0}


def test_generic_summary_and_csv_round_trip(tmp_path):
    def ep(i, steps, terminated, success, crashed, distance):
        return EpisodeMetrics(
            "stochastic",
            i,
            i,
            float(steps),
            steps,
            success,
            math.nan,
            math.nan,
            math.nan,
            math.nan,
            terminated=terminated,
            info={"crashed": float(crashed), "distance": distance},
        )

    # success / collision / off the road (terminated, not crashed) / truncated without success (not a crash)
    episodes = [
        ep(0, 10, False, True, False, 100.0),
        ep(1, 4, True, False, True, 20.0),
        ep(2, 3, True, False, False, 10.0),
        ep(3, 10, False, False, False, 50.0),
    ]
    s = evaluation.summarize(episodes)
    assert s["success_rate"] == 0.25 and s["crash_rate"] == 0.5 and s["mean_crashed"] == 0.25
    assert s["mean_distance"] == 45.0 and math.isnan(s["worst_unscanned_pct"])
    evaluation.write_episodes_csv(tmp_path / "e.csv", episodes)
    back = [EpisodeMetrics.from_row(r) for r in evaluation.read_episodes_csv(tmp_path / "e.csv")]
    assert [repr(b.row()) for b in back] == [repr(e.row()) for e in episodes]  # NaNs included
    # without a `crashed` key there is no crash rate (e.g. the store)
    plain = [EpisodeMetrics("stochastic", 0, 0, 1.0, 5, True, 3.0, 3.0, 0.0, 0.0)]
    assert "crash_rate" not in evaluation.summarize(plain)

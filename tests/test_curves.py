"""Learning curves: the periodic evaluation callback, `rirl compare --eval-freq`, the seed intervals."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import torch as th
from adversarial_fixtures import TINY_POLICY
from sb3_contrib import RecurrentPPO
from stable_baselines3.common.env_util import make_vec_env

from sb3_rirl.experiments import callbacks, cli, compare, evaluation, report

ENV = "CartPoleNoVel-v1"


def _model():
    env = make_vec_env(ENV, 2, seed=0, env_kwargs={"max_episode_steps": 30})
    return RecurrentPPO(
        "MlpLstmPolicy", env, n_steps=16, batch_size=16, n_epochs=1, policy_kwargs=TINY_POLICY, seed=0
    )


def test_curve_points_on_schedule_and_training_unchanged(tmp_path):
    path = tmp_path / "curve.csv"
    callback = callbacks.EvaluationCurveCallback(ENV, eval_freq=40, n_episodes=3, seed=5, path=path,
                                                  env_kwargs={"max_episode_steps": 30})  # fmt: skip
    with_curve = _model().learn(128, callback=callback)
    plain = _model().learn(128)
    # the evaluations draw from the global streams inside a fork: training is bit-for-bit the same
    a, b = with_curve.policy.state_dict(), plain.policy.state_dict()
    assert all(th.equal(a[k], b[k]) for k in a)
    rows = list(csv.DictReader(open(path)))
    steps = sorted({int(r["timesteps"]) for r in rows})
    assert steps == [40, 80, 120, 128]  # every 40 env steps (2 envs: a step is 2), then the end of training
    assert {r["mode"] for r in rows} == set(evaluation.MODES) and len(rows) == 2 * len(steps)
    assert all(int(r["n_episodes"]) == 3 and 1 <= float(r["mean_return"]) <= 30 for r in rows)
    assert rows == [{k: str(v) for k, v in r.items()} for r in callback.rows]


def test_curve_points_are_the_evaluation_of_the_model_at_that_point():
    model = _model()
    callback = callbacks.EvaluationCurveCallback(ENV, eval_freq=1000, n_episodes=4, seed=9,
                                                  env_kwargs={"max_episode_steps": 30})  # fmt: skip
    model.learn(64, callback=callback)  # only the end-of-training point
    _, summaries = evaluation.evaluate(
        model, ENV, 4, 9, with_expert=False, env_kwargs={"max_episode_steps": 30}
    )
    assert [r["mean_return"] for r in callback.rows] == [
        summaries[m]["mean_return"] for m in evaluation.MODES
    ]


@pytest.mark.parametrize("kwargs", [{"eval_freq": 0}, {"eval_freq": 10, "n_episodes": 0}])
def test_curve_callback_rejects_bad_settings(kwargs):
    with pytest.raises(ValueError, match="must be a positive integer"):
        callbacks.EvaluationCurveCallback(ENV, **kwargs)


def test_curve_summary_mean_and_t_interval_against_hand_values():
    rows = [
        {"algo": "a", "mode": "deterministic", "timesteps": t, "train_seed": s, "mean_return": v}
        for t, vals in ((10, [1.0, 2.0, 6.0]), (20, [4.0, 4.0, 4.0]))
        for s, v in enumerate(vals)
    ] + [{"algo": "a", "mode": "deterministic", "timesteps": 30, "train_seed": 0, "mean_return": 9.0}]
    s = report.curve_summary(rows)[("a", "deterministic")]
    assert list(s["timesteps"]) == [10, 20]  # the point only one seed reached is left out
    assert np.allclose(s["mean"], [3.0, 4.0])
    half = 4.303 * np.std([1.0, 2.0, 6.0], ddof=1) / np.sqrt(3)
    assert np.allclose(s["high"] - s["mean"], [half, 0.0]) and np.allclose(s["mean"] - s["low"], [half, 0.0])
    assert report.t_quantile_975(1) == 12.706 and report.t_quantile_975(100) == 1.960


def test_curve_summary_cuts_a_rates_interval_at_zero_and_one():
    rows = [
        {
            "algo": "a",
            "mode": "stochastic",
            "timesteps": 10,
            "train_seed": s,
            "full_scan_rate": v,
            "mean_return": v,
        }
        for s, v in enumerate([0.0, 0.1, 0.95, 1.0])
    ]
    rate = report.curve_summary(rows, "full_scan_rate")[("a", "stochastic")]
    ret = report.curve_summary(rows, "mean_return")[("a", "stochastic")]
    assert np.allclose(rate["mean"], ret["mean"])
    assert ret["low"][0] < 0.0 and ret["high"][0] > 1.0  # the raw t interval leaves [0, 1] here
    assert rate["low"][0] == 0.0 and rate["high"][0] == 1.0


def test_compare_with_eval_freq_writes_curves_and_figure(tmp_path):
    out = tmp_path / "cmp"
    args = ["compare", "--env", ENV, "--algos", "ppo_lstm", "--seeds", "2", "--timesteps", "512", "--eval-episodes", "2",
            "--eval-freq", "256", "--curve-episodes", "2", "--env-kwargs", "max_episode_steps:20", "-q",
            "--out", str(out), "-params", "n_envs:2", "n_epochs:1"]  # fmt: skip
    assert cli.main(args) == 0
    rows = list(csv.DictReader(open(out / "curves.csv")))
    assert {(r["algo"], int(r["train_seed"])) for r in rows} == {("ppo_lstm", 0), ("ppo_lstm", 1)}
    assert sorted({int(r["timesteps"]) for r in rows}) == [256, 512]
    assert (out / report.CURVE_FIGURE).stat().st_size > 0
    bad = [
        "compare",
        "--env",
        ENV,
        "--algos",
        "ppo_lstm",
        "--eval-freq",
        "-1",
        "-q",
        "--out",
        str(tmp_path / "x"),
    ]
    with pytest.raises(SystemExit):
        cli.main(bad)
    assert not (tmp_path / "x").exists()  # refused before anything is written


def test_runs_without_curves_keep_their_fingerprint():
    spec = compare.RunSpec("ppo", 0, ENV, 100, "ppo.yml")
    assert "eval_freq" not in spec.fingerprint() and "curve_episodes" not in spec.fingerprint()
    assert compare.RunSpec("ppo", 0, ENV, 100, "ppo.yml", eval_freq=10).fingerprint()["eval_freq"] == 10

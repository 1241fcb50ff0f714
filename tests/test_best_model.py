"""Best models on validation episodes: ``BestModelCallback`` and ``rirl compare --best-episodes``."""

from __future__ import annotations

import csv
import json

import pytest
import torch as th
from test_curves import ENV, _model

from sb3_rirl.experiments import callbacks, cli, compare, evaluation, report

SHORT = {"max_episode_steps": 30}


def _callback(folder, eval_freq=40):
    return callbacks.BestModelCallback(ENV, eval_freq, 3, folder, seed=7, env_kwargs=SHORT)


def _saved_dirs(folder):
    return {p.name for p in folder.iterdir() if p.is_dir()}


def test_best_models_are_the_best_points_on_validation_and_leave_training_unchanged(tmp_path):
    callback = _callback(tmp_path / "best")
    trained = _model().learn(160, callback=callback)
    plain = _model().learn(160)
    a, b = trained.policy.state_dict(), plain.policy.state_dict()
    assert all(th.equal(a[k], b[k]) for k in a)  # evaluating and saving draw nothing from training's streams
    rows = list(csv.DictReader(open(tmp_path / "best" / "validation_curve.csv")))
    best = callbacks.read_best(tmp_path / "best")
    assert set(best) == set(evaluation.MODES)
    for mode in evaluation.MODES:
        points = [r for r in rows if r["mode"] == mode]
        scores = [callbacks.selection_score(r) for r in points]
        first_best = points[scores.index(max(scores))]  # a later tie does not replace a best
        assert best[mode]["timesteps"] == int(first_best["timesteps"]) and best[mode]["score"] == max(scores)
        # the saved model is the model of that point: it scores the same on the validation episodes
        model, _ = evaluation.load_model(tmp_path / "best" / best[mode]["dir"], ENV, "ppo_lstm")
        _, summary = evaluation.evaluate(model, ENV, 3, 7, modes=(mode,), with_expert=False, env_kwargs=SHORT)
        assert callbacks.selection_score(summary[mode]) == best[mode]["score"]
    # only the current bests stay on disk
    assert _saved_dirs(tmp_path / "best") == {b["dir"] for b in best.values()}


def test_restoring_a_checkpoint_drops_the_bests_saved_after_it(tmp_path, monkeypatch):
    # every later point scores higher, so bests are saved after the checkpoint whatever the tiny model learns
    monkeypatch.setattr(callbacks, "selection_score", lambda row: [float(row["timesteps"])])
    folder = tmp_path / "best"
    callback = _callback(folder, eval_freq=20)
    model = _model()
    model.learn(64, callback=callback)
    state = callback.checkpoint_state()
    at_checkpoint = {m: dict(b) for m, b in callback.best.items()}
    model.learn(256, callback=callback, reset_num_timesteps=False)
    assert all(b["timesteps"] == 320 for b in callback.best.values())
    later = _saved_dirs(folder)
    assert {b["dir"] for b in at_checkpoint.values()} <= later  # the checkpoint's bests were kept meanwhile
    resumed = _callback(folder, eval_freq=20)
    resumed.restore_checkpoint_state(state)
    assert callbacks.read_best(folder) == at_checkpoint
    assert _saved_dirs(folder) == {b["dir"] for b in at_checkpoint.values()}
    assert max(int(r["timesteps"]) for r in csv.DictReader(open(folder / "validation_curve.csv"))) <= 64


def test_compare_tests_the_best_models_beside_the_final_ones(tmp_path):
    out = tmp_path / "cmp"
    args = ["compare", "--env", ENV, "--algos", "ppo_lstm", "--seeds", "1", "--timesteps", "512", "--eval-episodes", "3",
            "--eval-freq", "128", "--curve-episodes", "2", "--best-episodes", "2", "--env-kwargs",
            "max_episode_steps:20", "-q", "--out", str(out), "-params", "n_envs:2", "n_epochs:1"]  # fmt: skip
    assert cli.main(args) == 0
    run = compare.run_dir(out, compare.make_specs(ENV, ["ppo_lstm"], 1, 512)[0])
    summary = json.loads((run / "summary.json").read_text())
    best = callbacks.read_best(run / compare.BEST_DIR)
    for mode in evaluation.MODES:
        assert summary["best"][mode]["timesteps"] == best[mode]["timesteps"] in (128, 256, 384, 512)
        assert summary["best"][mode]["n_episodes"] == 3
    rows = list(csv.DictReader(open(out / report.BEST_EVALUATION)))
    assert sorted({(r["mode"], r["episode"]) for r in rows}) == sorted(
        (m, str(e)) for m in evaluation.MODES for e in range(3)
    )
    assert [int(r["seed"]) for r in rows if r["mode"] == "stochastic"] == [
        10_000,
        10_001,
        10_002,
    ]  # test seeds
    assert report.best_label("ppo_lstm") in (out / report.TABLE).read_text()
    assert "best_episodes" in summary["spec"]
    assert "best_episodes" not in compare.RunSpec("ppo", 0, ENV, 100, "ppo.yml", eval_freq=10).fingerprint()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"best_episodes": 5}, "best_episodes needs eval_freq > 0"),
        ({"best_episodes": -1, "eval_freq": 10}, "best_episodes must be an integer >= 0"),
        (
            {
                "best_episodes": 5,
                "eval_freq": 10,
                "eval_seed": callbacks.VALIDATION_SEED - 2,
                "eval_episodes": 4,
            },
            "overlap the validation episodes",
        ),
    ],
)
def test_best_episodes_settings_are_checked(kwargs, message):
    with pytest.raises(ValueError, match=message):
        compare.make_specs(ENV, ["ppo_lstm"], 1, 100, **kwargs)

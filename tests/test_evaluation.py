"""Store evaluation metrics (sb3_rirl.experiments.evaluation) and the `rirl evaluate` / `rirl render` commands."""

from __future__ import annotations

import json
import math

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import PPO

import sb3_rirl  # noqa: F401  (registers the store ids)
from sb3_rirl.experiments import cli, evaluation, zoo
from sb3_rirl.experiments.evaluation import EpisodeMetrics

ENV = "RFIDStoreSmall-v0"
LIMIT = gym.spec(ENV).max_episode_steps  # the small preset's step limit


class Still:
    """A 'model' that never moves (zero velocity); counts its calls to check the recurrent protocol.

    Its state is the number of steps since the episode start, per env, reset where episode_start is set,
    exactly what a recurrent policy must see.
    """

    def __init__(self) -> None:
        self.violations = 0

    def predict(self, obs, state=None, episode_start=None, deterministic=False):
        n = len(obs)
        if state is None:
            state = np.zeros(n, dtype=int)
            if not episode_start.all():
                self.violations += 1
        state = np.where(episode_start, 0, state) + 1
        return np.zeros((n, 2), dtype=np.float32), state


@pytest.fixture(scope="module")
def expert_run():
    return evaluation.evaluate_expert(ENV, 3, seed=5)


def test_scripted_expert_scans_everything(expert_run):
    summary = evaluation.summarize(expert_run)
    assert summary["full_scan_rate"] == 1.0
    assert summary["worst_unscanned_pct"] == 0.0
    assert summary["efficiency_vs_expert"] == 1.0
    assert [e.seed for e in expert_run] == [5, 6, 7]
    assert all(e.tags_read == e.tags_total and e.steps < LIMIT for e in expert_run)


def test_still_policy_has_known_outcome(expert_run):
    still = Still()
    run = evaluation.evaluate_model(still, ENV, 3, seed=5, n_envs=2)
    run = evaluation.add_expert_reference(run, expert_run)
    assert still.violations == 0
    for e in run:
        assert e.steps == LIMIT and not e.finished and e.collisions == 0
        assert e.unscanned_pct == pytest.approx(100 * (1 - e.tags_read / e.tags_total))
        assert e.efficiency == 0.0  # did not finish
        assert e.expert_steps == next(x.steps for x in expert_run if x.seed == e.seed)
    summary = evaluation.summarize(run)
    assert summary["full_scan_rate"] == 0.0
    assert summary["median_steps"] == summary["p95_steps"] == LIMIT
    assert summary["collisions_per_1000_steps"] == 0.0
    assert summary["worst_unscanned_pct"] == max(e.unscanned_pct for e in run) > 0


def test_recurrent_state_is_threaded_like_evaluate_policy():
    class Checker(Still):
        def __init__(self):
            super().__init__()
            self.seen = []

        def predict(self, obs, state=None, episode_start=None, deterministic=False):
            self.seen.append(episode_start.copy())
            return super().predict(obs, state, episode_start, deterministic)

    model = Checker()
    evaluation.evaluate_model(model, ENV, 3, seed=0, n_envs=2)
    starts = np.array(model.seen)
    # env slot 0 plays episodes 0 and 2: starts at step 0 and right after its first episode (LIMIT steps)
    assert starts[0].all()
    assert np.flatnonzero(starts[:, 0]).tolist() == [0, LIMIT]
    assert len(starts) == 2 * LIMIT  # slot 1 idles after episode 1 while slot 0 plays episode 2


def test_episode_i_uses_seed_plus_i_whatever_the_batching():
    model = PPO("MlpPolicy", ENV, seed=0, device="cpu")
    one = evaluation.evaluate_model(model, ENV, 3, seed=11, deterministic=True, n_envs=1)
    three = evaluation.evaluate_model(model, ENV, 3, seed=11, deterministic=True, n_envs=3)
    assert one == three
    assert [e.seed for e in one] == [11, 12, 13]
    again = evaluation.evaluate_model(model, ENV, 3, seed=11, deterministic=False, n_envs=2)
    assert again == evaluation.evaluate_model(model, ENV, 3, seed=11, deterministic=False, n_envs=2)


def test_summary_numbers_on_hand_made_episodes():
    def ep(i, steps, finished, unscanned, collisions, expert_steps):
        e = EpisodeMetrics("stochastic", i, i, 1.0, steps, finished, 30.0, 30.0, unscanned, collisions)
        return evaluation._with_efficiency(e, expert_steps)

    episodes = [ep(0, 100, True, 0.0, 2, 50), ep(1, 40, True, 0.0, 0, 50), ep(2, 400, False, 20.0, 6, 80)]
    assert [e.efficiency for e in episodes] == [0.5, 1.0, 0.0]
    s = evaluation.summarize(episodes)
    assert s["full_scan_rate"] == pytest.approx(2 / 3)
    assert s["worst_unscanned_pct"] == 20.0
    assert s["median_steps"] == 100 and s["median_steps_finished"] == 70
    assert s["p95_steps"] == pytest.approx(np.percentile([100, 40, 400], 95))
    assert s["collisions_per_1000_steps"] == pytest.approx(1000 * 8 / 540)
    assert s["efficiency_vs_expert"] == pytest.approx(0.5)
    with pytest.raises(ValueError, match="no episodes"):
        evaluation.summarize([])


def test_non_store_envs_give_nan_tag_metrics():
    model = PPO("MlpPolicy", "CartPole-v1", seed=0, device="cpu")
    run = evaluation.evaluate_model(model, "CartPole-v1", 2, seed=0)
    assert all(math.isnan(e.unscanned_pct) and math.isnan(e.tags_read) for e in run)
    assert math.isnan(evaluation.summarize(run)["worst_unscanned_pct"])
    with pytest.raises(ValueError, match="unknown environment id 'Nope-v9'"):
        evaluation.evaluate_model(model, "Nope-v9", 1)
    with pytest.raises(ValueError, match="unknown evaluation mode"):
        evaluation.evaluate(model, "CartPole-v1", 1, modes=["greedy"])


def test_results_round_trip(tmp_path, expert_run):
    csv_path, json_path = evaluation.write_results(
        tmp_path, expert_run, {"expert": evaluation.summarize(expert_run)}
    )
    rows = evaluation.read_episodes_csv(csv_path)
    assert [r["steps"] for r in rows] == [e.steps for e in expert_run]
    assert all(r["finished"] is True for r in rows)
    assert json.loads(json_path.read_text())["summary"]["expert"]["full_scan_rate"] == 1.0


def test_cli_evaluate_a_zoo_model_labels_both_modes(tmp_path, capsys):
    zoo.register()
    folder = tmp_path / "logs" / "ppo" / f"{ENV}_1"
    folder.mkdir(parents=True)
    PPO("MlpPolicy", ENV, seed=0, device="cpu").save(folder / f"{ENV}.zip")
    out = tmp_path / "eval"
    assert cli.main([*f"evaluate {folder} --env {ENV} --episodes 2 --seed 3 --out {out}".split()]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["summary"]) == {"stochastic", "deterministic", "expert"}  # algo inferred from the path
    rows = evaluation.read_episodes_csv(out / "episodes.csv")
    assert sorted({r["mode"] for r in rows}) == ["deterministic", "expert", "stochastic"]
    assert all(r["seed"] in (3, 4) for r in rows)
    assert "[stochastic]" in capsys.readouterr().out
    # a bare zip outside an rl-zoo3 folder needs --algo
    PPO("MlpPolicy", ENV, seed=0, device="cpu").save(tmp_path / "model.zip")
    assert cli.main(["evaluate", str(tmp_path / "model.zip"), "--env", ENV, "--episodes", "1"]) == 2
    assert "pass --algo" in capsys.readouterr().err
    assert (
        cli.main(
            [
                "evaluate",
                str(tmp_path / "model.zip"),
                "--env",
                ENV,
                "--episodes",
                "1",
                "--algo",
                "ppo",
                "--deterministic",
                "--no-expert",
            ]
        )
        == 0
    )


def test_cli_render_expert_gif(tmp_path):
    from PIL import Image

    out = tmp_path / "episode.gif"
    assert cli.main(["render", "expert", "--env", ENV, "--out", str(out), "--max-steps", "12"]) == 0
    with Image.open(out) as gif:
        assert gif.n_frames == 13  # the reset frame and one per step
    with pytest.raises(ValueError, match="unsupported animation format"):
        evaluation.save_animation([np.zeros((4, 4, 3), np.uint8)], tmp_path / "x.avi")


def test_zoo_run_with_vecnormalize_is_evaluated_on_normalised_observations(tmp_path, monkeypatch):
    from sb3_rirl import train

    monkeypatch.chdir(tmp_path)
    train.main(
        [
            "--algo",
            "ppo",
            "--env",
            "CartPoleNoVel-v1",
            "-n",
            "64",
            "--eval-freq",
            "-1",
            "-f",
            "logs",
            "-params",
            "n_envs:1",
            "n_steps:64",
            "batch_size:64",
        ]
    )
    run = tmp_path / "logs" / "ppo" / "CartPoleNoVel-v1_1"
    assert (run / "CartPoleNoVel-v1" / "vecnormalize.pkl").is_file()  # the YAML entry has normalize: true
    model, normalize = evaluation.load_model(run, "CartPoleNoVel-v1")
    assert normalize is not None
    raw = np.array([[1.0, 0.0, 0.05, 0.0]], dtype=np.float32)
    assert not np.allclose(normalize(raw), raw)
    seen = []

    class Spy:
        def predict(self, obs, state=None, episode_start=None, deterministic=False):
            seen.append(obs)
            return model.predict(obs, state, episode_start, deterministic)

    evaluation.evaluate_model(Spy(), "CartPoleNoVel-v1", 1, seed=0, normalize_obs=normalize)
    env = evaluation.make_env_fn("CartPoleNoVel-v1")()
    first, _ = env.reset(seed=0)
    np.testing.assert_allclose(seen[0][0], normalize(first[None])[0])


def test_stochastic_gsde_evaluation_follows_the_seed_not_the_models_last_noise():
    """A gSDE policy's stochastic test draws its exploration matrix from the test seed (and redraws it every
    sde_sample_freq steps): the matrix the model happened to hold (a loaded model's, or the last rollout's)
    changes nothing, and the evaluation leaves the model's matrix as it found it."""
    model = PPO("MlpPolicy", "Pendulum-v1", use_sde=True, sde_sample_freq=4, n_steps=64, seed=0)
    first = evaluation.evaluate_model(model, "Pendulum-v1", 2, seed=5, n_envs=2)
    model.policy.reset_noise(3)  # another matrix, as after a rollout of 3 envs
    held = model.policy.action_dist.exploration_mat.clone()
    again = evaluation.evaluate_model(model, "Pendulum-v1", 2, seed=5, n_envs=2)
    assert [e.episode_return for e in again] == [e.episode_return for e in first]
    assert model.policy.action_dist.exploration_mat.equal(held)
    other = evaluation.evaluate_model(model, "Pendulum-v1", 2, seed=6, n_envs=2)
    assert [e.episode_return for e in other] != [e.episode_return for e in first]

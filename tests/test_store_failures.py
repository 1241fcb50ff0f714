"""benchmarks/store_failures.py: the stall measure (blocked steps in a row) on scripted "policies", the
kick that ends a stall, and the slow steps (also counted for the expert by benchmarks/expert_quality.py)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import sb3_rirl  # noqa: F401  (registers the store ids)


class _Constant:
    """A stand-in model whose predict() always returns one action (SB3's predict signature)."""

    def __init__(self, action: tuple[float, float]) -> None:
        self.action = np.asarray(action, dtype=np.float32)

    def predict(self, obs, state=None, episode_start=None, deterministic=False):
        return self.action.copy(), state


@pytest.fixture
def store_failures(benchmark_module):
    return benchmark_module("store_failures")


def test_driving_straight_into_a_wall_stalls_and_stop_at_stall_ends_the_episode(store_failures):
    env = gym.make("RFIDStoreSmall-v0")
    full = store_failures.episode_record(_Constant((1.0, 0.0)), env, seed=3, deterministic=True, stall=50)
    limit = env.spec.max_episode_steps or env.unwrapped.config.max_steps
    assert not full["finished"] and full["steps"] == limit
    # once blocked, straight ahead stays blocked: one run from the first collision to the step limit
    assert full["longest_blocked_run"] == full["collisions"] == limit - full["stalled_at_step"] + 1
    stopped = store_failures.episode_record(
        _Constant((1.0, 0.0)), env, seed=3, deterministic=True, stall=50, stop_at_stall=True
    )
    assert stopped["stalled_at_step"] == full["stalled_at_step"]
    assert stopped["steps"] == stopped["stalled_at_step"] + 50 - 1 and stopped["longest_blocked_run"] == 50


def test_a_robot_that_only_turns_never_collides_or_stalls(store_failures):
    env = gym.make("RFIDStoreSmall-v0")
    row = store_failures.episode_record(_Constant((0.0, 1.0)), env, seed=3, deterministic=True, stall=50)
    assert row["collisions"] == row["longest_blocked_run"] == 0 and row["stalled_at_step"] == -1


def test_a_kick_turns_the_robot_off_each_stall_and_the_policy_drives_on(store_failures):
    env = gym.make("RFIDStoreSmall-v0")
    args = dict(env=env, seed=3, deterministic=True, stall=50)
    pushed = store_failures.episode_record(_Constant((1.0, 0.0)), **args)
    kicked = store_failures.episode_record(_Constant((1.0, 0.0)), kick=1.0, kick_steps=10, **args)
    assert kicked["stalled_at_step"] == pushed["stalled_at_step"]  # the same episode up to the first stall
    # every stall ends in a kick, and a kick (v = 0) never collides: no blocked run outlasts the stall
    assert kicked["kicks"] >= 1 and kicked["longest_blocked_run"] == 50
    assert kicked["collisions"] <= pushed["collisions"] - 10 * (kicked["kicks"] - 1)
    # the slow steps count the policy's own command (full speed here), not the kick's
    assert pushed["kicks"] == kicked["slow_steps"] == pushed["slow_steps"] == 0
    turner = store_failures.episode_record(_Constant((0.0, 1.0)), **args)
    assert turner["slow_steps"] == turner["steps"]


def test_stop_at_stall_and_kick_are_refused_together(store_failures):
    env = gym.make("RFIDStoreSmall-v0")
    with pytest.raises(ValueError, match="stop_at_stall ends a stalled episode, kick continues it"):
        store_failures.episode_record(_Constant((1.0, 0.0)), env, 3, True, stop_at_stall=True, kick=0.5)
    with pytest.raises(SystemExit):
        store_failures.main(["model.zip", "--stop-at-stall", "--kick", "0.5"])
    with pytest.raises(SystemExit):
        store_failures.main(["model.zip", "--kick", "2"])


def test_expert_quality_counts_the_experts_turns_in_place(benchmark_module):
    expert_quality = benchmark_module("expert_quality")

    env = gym.make("RFIDStoreSmall-v0")
    episode = expert_quality.run_episode(env, seed=0, noise=0.0)
    assert 0 < episode["slow_steps"] < episode["steps"]  # it drives, and it turns in place
    assert 0 < episode["slow_abs_omega"] <= episode["slow_steps"]  # |omega| <= 1 per step
    row = expert_quality.summarise("RFIDStoreSmall-v0", [episode, episode], max_steps=450)
    assert row["slow_fraction"] == episode["slow_steps"] / episode["steps"]
    assert row["slow_mean_abs_omega"] == episode["slow_abs_omega"] / episode["slow_steps"]


class _TwoFaced:
    """A stand-in whose sampled action drives straight on and whose mean action turns in place."""

    def predict(self, obs, state=None, episode_start=None, deterministic=False):
        return np.array([0.0, 1.0] if deterministic else [1.0, 0.0], dtype=np.float32), state


def test_bumped_steps_record_what_the_mean_action_does_there(store_failures):
    env = gym.make("RFIDStoreSmall-v0")
    pushed = store_failures.episode_record(_Constant((1.0, 0.0)), env, seed=3, deterministic=True, stall=50)
    # every blocked step but the last is followed by an observation with the bump flag, acted on
    assert pushed["bumped_steps"] == pushed["bumped_push"] == pushed["collisions"] - 1
    # sampled actions drive into the wall; on the bumped steps the *mean* action is asked, and it turns
    two = store_failures.episode_record(_TwoFaced(), env, seed=3, deterministic=False, stall=50)
    assert two["collisions"] == pushed["collisions"] and two["bumped_turn"] == two["bumped_steps"] > 0
    assert two["bumped_push"] == two["bumped_back"] == 0


@pytest.mark.parametrize(
    "action, kind",
    [((-0.5, 0.0), "back"), ((-0.5, 1.0), "back"), ((0.0, -0.5), "turn"), ((0.3, 0.05), "push")],
)
def test_recovery_kinds(store_failures, action, kind):
    assert store_failures.recovery(np.array(action)) == kind


def test_max_steps_replays_the_episodes_under_a_longer_or_shorter_limit(store_failures, tmp_path, capsys):
    from stable_baselines3 import PPO

    model = PPO("MlpPolicy", gym.make("RFIDStoreSmall-v0"), n_steps=64, batch_size=64, seed=0, device="cpu")
    model.save(tmp_path / "ppo.zip")
    args = [str(tmp_path / "ppo.zip"), "--algo", "ppo", "--env", "RFIDStoreSmall-v0", "--episodes", "1"]
    store_failures.main([*args, "--max-steps", "20", "--progress"])
    out = capsys.readouterr().out
    assert "'steps': 20.0" in out and "0/1 finished" in out  # an untrained policy, cut at 20 steps
    assert "finished within the preset's 450 steps: 0/1" in out
    with pytest.raises(SystemExit):
        store_failures.main([*args, "--max-steps", "0"])


def test_env_kwargs_rebuild_the_trained_observation_and_a_mismatch_is_named(store_failures, tmp_path, capsys):
    from stable_baselines3 import PPO

    env = gym.make("RFIDStoreSmall-v0", coverage_sectors=4)
    PPO("MlpPolicy", env, n_steps=64, batch_size=64, seed=0, device="cpu").save(tmp_path / "ppo.zip")
    args = [str(tmp_path / "ppo.zip"), "--algo", "ppo", "--env", "RFIDStoreSmall-v0", "--episodes", "1"]
    store_failures.main([*args, "--max-steps", "10", "--env-kwargs", "coverage_sectors:4"])
    assert "0/1 finished" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        store_failures.main([*args, "--max-steps", "10"])
    assert "observes shape (177,)" in capsys.readouterr().err

"""benchmarks/imitation_gail.py: imitation's GAIL set up with our packaged settings and demonstrations."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("imitation")

from sb3_rirl.demos import record  # noqa: E402

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "imitation_gail.py"
ENV_ID = "RFIDStoreSmall-v0"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("imitation_gail", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_generator_takes_the_packaged_gail_settings(bench):
    settings = bench.packaged_settings(ENV_ID)
    generator = bench.make_generator(ENV_ID, bench.make_venv(ENV_ID, 2, 0), settings, seed=0)
    assert (generator.n_steps, generator.batch_size, generator.n_epochs) == (
        settings["n_steps"],
        settings["batch_size"],
        settings["n_epochs"],
    )
    assert generator.learning_rate == pytest.approx(float(settings["learning_rate"]))
    assert generator.gamma == pytest.approx(settings["gamma"])
    assert [
        m.out_features for m in generator.policy.mlp_extractor.policy_net if hasattr(m, "out_features")
    ] == [
        256,
        256,
    ]


def test_cartpole_lin_schedules_are_rl_zoo3s(bench):
    settings = bench.packaged_settings("CartPoleNoVel-v1")
    lr = bench._schedule(settings["learning_rate"])
    assert lr(1.0) == pytest.approx(1e-3) and lr(0.5) == pytest.approx(5e-4)


def test_unknown_env_names_the_file(bench):
    with pytest.raises(ValueError, match="no entry in .*gail.yml"):
        bench.packaged_settings("NoSuchEnv-v0")


def test_trains_on_our_demonstrations_and_is_seeded(bench, tmp_path):
    demos = record(ENV_ID, n_episodes=6, seed=0)
    params = []
    for run in ("a", "b"):
        generator, seconds = bench.train_imitation_gail(
            ENV_ID, demos, seed=3, timesteps=2048, log_dir=tmp_path / run
        )
        assert generator.num_timesteps >= 2048 and seconds > 0
        params.append(np.concatenate([p.detach().numpy().ravel() for p in generator.policy.parameters()]))
    np.testing.assert_array_equal(params[0], params[1])


def test_mismatched_demonstrations_are_refused(bench, tmp_path):
    demos = record(ENV_ID, n_episodes=1, seed=0, env_kwargs={"n_rays": 16})
    with pytest.raises(ValueError, match="observation"):
        bench.train_imitation_gail(ENV_ID, demos, seed=0, timesteps=2048, log_dir=tmp_path)

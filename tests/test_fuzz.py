"""Fuzzing the command line and the constructors (hypothesis): every input either works or fails with a
one-line error naming the problem; never a traceback, never a partial output folder."""

from __future__ import annotations

import contextlib
import io

import pytest
from adversarial_fixtures import TINY_POLICY, cartpole_demos, cartpole_env
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sb3_rirl.experiments import cli
from sb3_rirl.gail import GAIL
from sb3_rirl.iadrl import IADRL
from sb3_rirl.rirl import RIRL

FUZZ = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
COUNTS = st.one_of(st.integers(-3, 3), st.sampled_from(["x", "1.5", "", "1e3", "-0"]))
NUMBERS = st.one_of(st.integers(-2, 3), st.floats(-2, 2), st.sampled_from([float("nan"), float("inf")]), st.none(),
                    st.text(max_size=3), st.booleans())  # fmt: skip


def _run(argv: list[str]) -> tuple[int, str]:
    """Exit code and stderr of ``rirl ARGV``; any exception other than SystemExit fails the test."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = cli.main(argv)
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 2
    return code, err.getvalue()


def _one_line_error(code: int, err: str) -> None:
    if code != 0:
        last = [line for line in err.strip().splitlines() if line.strip()]
        assert last and "error" in last[-1], err
        assert "Traceback" not in err, err


@FUZZ
@given(
    episodes=COUNTS,
    n_envs=COUNTS,
    seed=COUNTS,
    mode=st.sampled_from(["--both", "--deterministic", "--stochastic"]),
)
def test_fuzz_evaluate_expert(tmp_path_factory, episodes, n_envs, seed, mode):
    out = tmp_path_factory.mktemp("ev") / "out"
    code, err = _run(["evaluate", "expert", "--env", "RFIDStoreSmall-v0", "--episodes", str(episodes),
                      "--n-envs", str(n_envs), "--seed", str(seed), mode, "--out", str(out)])  # fmt: skip
    _one_line_error(code, err)
    assert (code == 0) == out.exists()


@FUZZ
@given(timesteps=COUNTS, eval_episodes=COUNTS, n_eval_envs=COUNTS, eval_freq=COUNTS, seeds=COUNTS,
       algos=st.lists(st.sampled_from(["ppo", "ppo", "nope"]), min_size=0, max_size=2))  # fmt: skip
def test_fuzz_compare(tmp_path_factory, timesteps, eval_episodes, n_eval_envs, eval_freq, seeds, algos):
    out = tmp_path_factory.mktemp("cmp") / "out"
    scale = {"timesteps": lambda v: str(int(v) * 32) if str(v).lstrip("-").isdigit() else str(v)}
    argv = ["compare", "--env", "CartPole-v1", "--algos", *algos, "--timesteps", scale["timesteps"](timesteps),
            "--eval-episodes", str(eval_episodes), "--n-eval-envs", str(n_eval_envs), "--eval-freq", str(eval_freq),
            "--seeds", str(seeds), "--jobs", "1", "-q", "--out", str(out),
            "-params", "n_envs:1", "n_steps:32", "batch_size:32", "n_epochs:1"]  # fmt: skip
    code, err = _run(argv)
    _one_line_error(code, err)
    if code != 0:
        assert not (out / "runs").exists() or not any((out / "runs").iterdir())
    else:
        assert (out / "results.md").is_file()


@FUZZ
@given(key=st.sampled_from(["mu", "reward_form", "imitation_reward_clip", "normalize_imitation_reward",
                            "n_demo_episodes", "n_steps", "batch_size"]), value=NUMBERS,
       cls=st.sampled_from([RIRL, IADRL, GAIL]))  # fmt: skip
def test_fuzz_constructor_arguments(key, value, cls):
    if cls is GAIL and key == "mu":
        return  # GAIL has no mu (a TypeError naming IADRL, tested elsewhere)
    policy = "MlpLstmPolicy" if cls is RIRL else "MlpPolicy"
    kwargs = {
        "n_steps": 16,
        "batch_size": 16,
        "policy_kwargs": TINY_POLICY if cls is RIRL else {"net_arch": [8]},
    }
    kwargs[key] = value
    try:
        cls(policy, cartpole_env(), demonstrations=None, **kwargs)
    except (ValueError, TypeError) as exc:
        assert key in str(exc) or key.replace("_", " ") in str(exc), f"{key}={value!r}: {exc}"


@FUZZ
@given(key=st.sampled_from(["net_arch", "lstm_hidden_size", "window_length", "learning_rate", "n_updates",
                            "batch_size", "gradient_penalty", "label_smoothing", "max_accuracy", "context",
                            "context_stride", "input_noise", "n_lstm_layers", "gradient_penalty_interval",
                            "burn_in", "gradient_penalty_steps"]),
       value=st.one_of(NUMBERS, st.lists(st.integers(-1, 4), max_size=2),
                       st.sampled_from(["window", "stored", "lin_1e-3"])))  # fmt: skip
def test_fuzz_discriminator_kwargs(key, value):
    try:
        model = RIRL("MlpLstmPolicy", cartpole_env(), demonstrations=cartpole_demos(1, 20), n_steps=16, batch_size=16,
                     policy_kwargs=TINY_POLICY, discriminator_kwargs={key: value, "window_length": 8}
                     if key != "window_length" else {key: value})  # fmt: skip
    except (ValueError, TypeError) as exc:
        assert key in str(exc), f"{key}={value!r}: {exc}"
        return
    model.learn(32)  # accepted values must also train


@pytest.mark.parametrize("command", ["evaluate", "render", "compare", "plot", "demos"])
def test_missing_required_arguments_are_one_line_errors(command):
    code, err = _run([command])
    assert code == 2 and "Traceback" not in err and "error" in err


@FUZZ
@given(seed=COUNTS, fps=COUNTS, max_steps=COUNTS, env=st.sampled_from(["RFIDStoreSmall-v0", "Nope-v0"]))
def test_fuzz_render_expert(tmp_path_factory, seed, fps, max_steps, env):
    out = tmp_path_factory.mktemp("rd") / "sub" / "e.gif"
    code, err = _run(["render", "expert", "--env", env, "--seed", str(seed), "--fps", str(fps),
                      "--max-steps", str(max_steps), "--out", str(out)])  # fmt: skip
    _one_line_error(code, err)
    assert (code == 0) == out.is_file()


@FUZZ
@given(episodes=COUNTS, seed=COUNTS, noise=st.sampled_from(["0", "0.1", "-1", "nan", "x"]),
       env=st.sampled_from(["RFIDStoreSmall-v0", "CartPole-v1", "Nope-v0"]))  # fmt: skip
def test_fuzz_demos(tmp_path_factory, episodes, seed, noise, env):
    out = tmp_path_factory.mktemp("dm") / "d.npz"
    code, err = _run(["demos", "--env", env, "--episodes", str(episodes), "--seed", str(seed), "--noise", noise,
                      "--out", str(out)])  # fmt: skip
    _one_line_error(code, err)
    assert (code == 0) == out.is_file()


@FUZZ
@given(name=st.sampled_from(["missing", "empty", "garbage"]))
def test_fuzz_plot(tmp_path_factory, name):
    folder = tmp_path_factory.mktemp("pl")
    if name != "missing":
        for csv_name in ("training.csv", "evaluation.csv", "runs.csv"):
            (folder / csv_name).write_text("" if name == "empty" else "a,b\n1,\n")
    code, err = _run(["plot", str(folder)])
    assert code != 0
    _one_line_error(code, err)


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(n=COUNTS, key=st.sampled_from(["n_steps", "batch_size", "learning_rate", "mu", "gamma", "nope"]),
       value=st.sampled_from(["0", "-1", "'x'", "1e3", "None", "0.5"]), algo=st.sampled_from(["ppo", "ppo_lstm", "sac9"]))  # fmt: skip
def test_fuzz_train(tmp_path_factory, n, key, value, algo):
    logs = tmp_path_factory.mktemp("tr") / "logs"
    argv = ["train", "--algo", algo, "--env", "CartPole-v1", "-f", str(logs), "-n", str(n), "--seed", "0",
            "-params", f"{key}:{value}", "n_envs:1"]  # fmt: skip
    if str(n).lstrip("-").isdigit() and int(n) > 0:
        argv[argv.index("-n") + 1] = "64"  # keep a valid budget short
    code, err = _run(argv)
    _one_line_error(code, err)

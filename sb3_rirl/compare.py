"""``rirl compare`` / ``rirl plot``: train every (algorithm, seed) from the YAML files, test, and draw Figs 6-8.

Layout of ``OUT``::

    OUT/compare.json                 the settings of the comparison
    OUT/runs/<algo>/seed_<s>/        one run: rl-zoo3 log folder (model, Monitor CSVs, config),
                                     train_episodes.csv, eval_episodes.csv, summary.json, train.log,
                                     done.json (written last: a run with it and the same settings is skipped)
    OUT/training.csv                 algo, train_seed, episode, timesteps, return, length, time (all runs)
    OUT/evaluation.csv               algo, train_seed, mode, episode, seed (of the test episode), ...
                                     (expert rows: algo "expert", train_seed -1)
    OUT/expert_episodes.csv          the expert on the test seeds (computed once, reused on resume)
    OUT/runs.csv                     algo, train_seed, timesteps, wall_time_s
    OUT/results.md                   the table
    OUT/fig6_training_reward.png, fig7_training_steps.png, fig8_unscanned_cdf.png (store; for an env
                                     without tags but with info["distance"]: fig8_distance_cdf.png)

Every run is built by rl-zoo3's ExperimentManager (ours, see :mod:`sb3_rirl.zoo`) from the algorithm's YAML
entry with ``n_timesteps`` replaced by the comparison budget and the same ``-params`` overrides for all
(adversarial keys such as ``mu`` or ``demonstrations`` only reach the adversarial algorithms), so
a run is exactly ``python -m sb3_rirl.train --algo A --env E --seed S -n N``. The test evaluation uses
episodes ``eval_seed .. eval_seed + eval_episodes - 1`` for every run and the expert (see
:mod:`sb3_rirl.evaluation`). ``rirl plot OUT`` redraws the figures and table from the CSVs alone.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import math
import multiprocessing
import os
import shutil
import threading
import time
from collections import defaultdict
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sb3_rirl import evaluation, zoo

FIGURES = ("fig6_training_reward.png", "fig7_training_steps.png", "fig8_unscanned_cdf.png")
TABLE = "results.md"
CURVE = "curve.csv"  # a run's learning curve; OUT/curves.csv merges them
CURVE_FIGURE = "fig_curves.png"
MERGED = ("training.csv", "evaluation.csv", "runs.csv", "curves.csv")  # merged from the runs by collect()
# Fig 8 candidates, first with data wins: (evaluation.csv column, file, x label, title); the store's first
CDF_METRICS = (
    ("unscanned_pct", FIGURES[2], "unscanned tags (%)", "unscanned-tag percentage"),
    (evaluation.INFO_PREFIX + "distance", "fig8_distance_cdf.png", "distance driven (m)", "distance driven"),
)


@dataclass(frozen=True)
class RunSpec:
    """One training run of a comparison (everything that decides its result)."""

    algo: str
    seed: int
    env_id: str
    timesteps: int
    conf: str
    params: dict[str, Any] = field(default_factory=dict)
    eval_episodes: int = 200
    eval_seed: int = 10_000
    eval_modes: tuple[str, ...] = evaluation.MODES
    n_eval_envs: int = 8
    tensorboard_log: str = ""
    env_kwargs: dict[str, Any] = field(default_factory=dict)  # for training and testing (e.g. horizon)
    eval_freq: int = 0  # > 0: a learning-curve point every eval_freq env steps (curve.csv)
    curve_episodes: int = 20  # test episodes per curve point and mode

    @property
    def name(self) -> str:
        return f"{self.algo}/seed_{self.seed}"

    def fingerprint(self) -> dict[str, Any]:
        d = asdict(self)
        d.pop("tensorboard_log")
        d["params"] = {k: repr(v) for k, v in sorted(self.params.items())}
        d["eval_modes"] = list(self.eval_modes)
        if self.env_kwargs:
            d["env_kwargs"] = {k: repr(v) for k, v in sorted(self.env_kwargs.items())}
        else:  # absent when empty: fingerprints of earlier runs stay valid
            del d["env_kwargs"]
        if not self.eval_freq:  # likewise for runs without a learning curve
            del d["eval_freq"], d["curve_episodes"]
        return d


#: the settings that decide only the final test, not the training (a change re-evaluates, never retrains)
EVAL_SETTINGS = ("eval_episodes", "eval_seed", "eval_modes", "n_eval_envs")


def training_part(fingerprint: dict[str, Any]) -> dict[str, Any]:
    """A fingerprint without the final test's settings; runs with learning curves keep the settings the
    curve points were evaluated with (seed, modes, envs)."""
    dropped = ("eval_episodes",) if fingerprint.get("eval_freq") else EVAL_SETTINGS
    return {k: v for k, v in fingerprint.items() if k not in dropped}


def run_dir(out: Path, spec: RunSpec) -> Path:
    return out / "runs" / spec.algo / f"seed_{spec.seed}"


def _marker(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text()) if path.is_file() else None
    except json.JSONDecodeError:
        return None


def _write_json(path: Path, data: dict[str, Any]) -> None:
    """Atomically: a killed writer leaves the old file or the new one, never half of one."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, path)


def is_done(out: Path, spec: RunSpec) -> bool:
    """Whether ``spec`` finished earlier with the same settings (its ``done.json`` matches)."""
    marker = _marker(run_dir(out, spec) / "done.json")
    return marker is not None and marker.get("spec") == spec.fingerprint()


def is_trained(out: Path, spec: RunSpec) -> bool:
    """Whether ``spec``'s training finished earlier with the same training settings (``trained.json``, or
    the ``done.json`` of a run from before it existed) and its model is still there."""
    folder = run_dir(out, spec)
    marker = _marker(folder / "trained.json") or _marker(folder / "done.json")
    if marker is None or training_part(marker.get("spec", {})) != training_part(spec.fingerprint()):
        return False
    return any((folder / "zoo").glob(f"**/{spec.env_id}.zip"))


# ------------------------------------------------------------------------------------------------ one run
def _zoo_args(spec: RunSpec, log_folder: Path) -> argparse.Namespace:
    """What rl-zoo3 saves as args.yml (the command-line equivalent of the run)."""
    return argparse.Namespace(
        algo=spec.algo,
        env=spec.env_id,
        seed=spec.seed,
        n_timesteps=spec.timesteps,
        conf_file=spec.conf,
        hyperparams=spec.params or None,
        log_folder=str(log_folder),
        env_kwargs=dict(spec.env_kwargs) or None,
        eval_env_kwargs=None,
        tensorboard_log=spec.tensorboard_log,
    )


def read_monitor(folder: Path) -> list[dict[str, float]]:
    """Training episodes from the Monitor CSVs in ``folder``, in the order they ended (wall time)."""
    episodes = []
    for path in sorted(folder.glob("*monitor.csv")):
        with open(path) as f:
            f.readline()  # the JSON header line
            for row in csv.DictReader(f):
                episodes.append({"return": float(row["r"]), "length": int(row["l"]), "time": float(row["t"])})
    episodes.sort(key=lambda e: e["time"])
    total = 0
    for i, e in enumerate(episodes):
        total += e["length"]
        e["episode"], e["timesteps"] = i, total
    return episodes


def train_and_evaluate(spec: RunSpec, out: str | os.PathLike) -> dict[str, Any]:
    """Train ``spec`` (unless its training is already there), test it, write its files; returns its summaries."""
    import torch

    torch.set_num_threads(1)
    zoo.register()
    if is_trained(Path(out), spec):
        return evaluate_run(spec, out)
    folder = run_dir(Path(out), spec)
    if folder.exists():
        shutil.rmtree(folder)  # an unfinished or outdated training: start again
    folder.mkdir(parents=True)
    start = time.time()
    with open(folder / "train.log", "w") as log, contextlib.redirect_stdout(log):
        manager = zoo.experiment_manager_class()(
            _zoo_args(spec, folder / "zoo"),
            spec.algo,
            spec.env_id,
            str(folder / "zoo"),
            tensorboard_log=os.path.join(spec.tensorboard_log, f"{spec.algo}_seed{spec.seed}")
            if spec.tensorboard_log
            else "",
            n_timesteps=spec.timesteps,
            env_kwargs=dict(spec.env_kwargs),
            eval_freq=-1,
            log_interval=-1,
            hyperparams=dict(spec.params),
            seed=spec.seed,
            verbose=0,
            config=spec.conf,
        )
        results = manager.setup_experiment()
        assert results is not None
        model, _ = results
        if spec.eval_freq:
            manager.callbacks.append(
                evaluation.EvaluationCurveCallback(
                    spec.env_id,
                    spec.eval_freq,
                    spec.curve_episodes,
                    spec.eval_seed,
                    spec.eval_modes,
                    spec.n_eval_envs,
                    dict(spec.env_kwargs) or None,
                    folder / CURVE,
                )  # fmt: skip
            )
        manager.learn(model)  # rl-zoo3 swallows KeyboardInterrupt here ...
        manager.save_trained_model(model)
    if model.num_timesteps < spec.timesteps:  # ... so an interrupted run must not be marked done
        raise KeyboardInterrupt(f"{spec.name} stopped at {model.num_timesteps} of {spec.timesteps} steps")
    wall = time.time() - start
    train_rows = read_monitor(Path(manager.save_path))
    _write_rows(folder / "train_episodes.csv", train_rows)
    trained = {"spec": spec.fingerprint(), "wall_time_s": wall, "timesteps": int(model.num_timesteps)}
    _write_json(folder / "trained.json", trained)
    vec_normalize = model.get_vec_normalize_env()
    if vec_normalize is not None:
        vec_normalize.training = False
    return evaluate_run(spec, out, model, None if vec_normalize is None else vec_normalize.normalize_obs)


def evaluate_run(
    spec: RunSpec, out: str | os.PathLike, model: Any = None, normalize: Any = None
) -> dict[str, Any]:
    """The final test of a trained run (the model as trained, or loaded from its folder): writes
    ``eval_episodes.csv``, ``summary.json`` and, last, ``done.json``; returns the summary."""
    folder = run_dir(Path(out), spec)
    trained = _marker(folder / "trained.json") or _marker(folder / "done.json")
    assert trained is not None, f"{spec.name} is not trained"
    if model is None:
        model, normalize = evaluation.load_model(folder / "zoo", spec.env_id, spec.algo)
    episodes, summaries = evaluation.evaluate(
        model,
        spec.env_id,
        spec.eval_episodes,
        spec.eval_seed,
        modes=spec.eval_modes,
        n_envs=spec.n_eval_envs,
        env_kwargs=dict(spec.env_kwargs) or None,
        normalize_obs=normalize,
        with_expert=False,
    )
    evaluation.write_episodes_csv(folder / "eval_episodes.csv", episodes)
    wall = float(trained["wall_time_s"])
    timesteps = int(trained.get("timesteps", model.num_timesteps))
    info = {"spec": spec.fingerprint(), "wall_time_s": wall, "timesteps": timesteps, "summary": summaries}
    _write_json(folder / "summary.json", info)
    if not (folder / "trained.json").is_file():  # a run from before trained.json: keep its training record
        _write_json(folder / "trained.json", {**trained, "timesteps": timesteps})
    _write_json(folder / "done.json", {"spec": spec.fingerprint(), "wall_time_s": wall})
    return info


def _write_rows(path: Path, rows: Sequence[dict[str, Any]], fields: Sequence[str] | None = None) -> None:
    fields = list(fields or (rows[0].keys() if rows else []))
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)


def _read_rows(path: Path) -> list[dict[str, Any]]:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    for row in rows:
        for k, v in row.items():
            if k in ("algo", "mode"):
                continue
            if v in ("True", "False"):
                row[k] = v == "True"
                continue
            for kind in (int, float):
                try:
                    row[k] = kind(v)
                    break
                except (TypeError, ValueError):
                    pass
    return rows


# ---------------------------------------------------------------------------------------------- the harness
def make_specs(
    env_id: str,
    algos: Sequence[str],
    seeds: int | Sequence[int],
    timesteps: int | None,
    conf_dir: str | os.PathLike | None = None,
    params: dict[str, Any] | None = None,
    eval_episodes: int = 200,
    eval_seed: int = 10_000,
    eval_modes: Sequence[str] = evaluation.MODES,
    n_eval_envs: int = 8,
    tensorboard_log: str = "",
    env_kwargs: dict[str, Any] | None = None,
    eval_freq: int = 0,
    curve_episodes: int = 20,
) -> list[RunSpec]:
    """One spec per (algorithm, seed); checks algorithms, env id and YAML before anything trains.

    ``seeds``: a count (seeds 0..n-1) or explicit seeds. ``timesteps=None``: each file's ``n_timesteps``
    (only fair if they agree, as in our packaged files).
    """
    zoo.register_envs()
    import gymnasium as gym

    if env_id not in gym.registry:
        raise ValueError(f"unknown environment id {env_id!r} (not in the gymnasium registry)")
    known = zoo.local_algos()
    unknown = [a for a in algos if a not in known]
    if unknown:
        raise ValueError(f"unknown algorithm(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
    if not algos:
        raise ValueError("no algorithms to compare")
    if isinstance(eval_freq, bool) or not isinstance(eval_freq, int) or eval_freq < 0:
        raise ValueError(f"eval_freq must be an integer >= 0 (0: no learning curve), got {eval_freq!r}")
    if isinstance(curve_episodes, bool) or not isinstance(curve_episodes, int) or curve_episodes < 1:
        raise ValueError(f"curve_episodes must be a positive integer, got {curve_episodes!r}")
    seed_list = list(range(seeds)) if isinstance(seeds, int) else list(seeds)
    if not seed_list:
        raise ValueError("no seeds")
    for name, values in (("algorithm", [str(a) for a in algos]), ("seed", [str(s) for s in seed_list])):
        repeated = sorted({v for v in values if values.count(v) > 1})
        if repeated:
            raise ValueError(f"{name}(s) {', '.join(repeated)} given more than once: each would count twice")
    for name, value in (
        ("timesteps", timesteps),
        ("eval_episodes", eval_episodes),
        ("n_eval_envs", n_eval_envs),
    ):
        if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    specs = []
    for algo in algos:
        conf = Path(conf_dir) / f"{algo}.yml" if conf_dir is not None else zoo.hyperparams_path(algo)
        if not conf.is_file():
            raise ValueError(f"no hyperparameter file for {algo}: {conf}")
        entry = zoo.load_hyperparams(algo, env_id, conf)  # malformed YAML / missing entry fail here
        overrides = {
            k: v
            for k, v in (params or {}).items()
            if algo in zoo.ADVERSARIAL_ALGOS or k not in zoo.ADVERSARIAL_KEYS
        }
        zoo.translate_adversarial(algo, {**entry, **overrides})
        budget = int(timesteps if timesteps is not None else entry["n_timesteps"])
        for seed in seed_list:
            specs.append(
                RunSpec(
                    algo,
                    seed,
                    env_id,
                    budget,
                    str(conf),
                    overrides,
                    eval_episodes,
                    eval_seed,
                    tuple(eval_modes),
                    n_eval_envs,
                    tensorboard_log,
                    dict(env_kwargs or {}),
                    int(eval_freq),
                    int(curve_episodes),
                )
            )
    return specs


def _exit_with_parent(parent_pid: int, poll_s: float = 0.5) -> None:
    """Pool-worker initializer: exit as soon as the parent (``rirl compare``) is gone.

    A killed compare would otherwise leave its workers training, and even taking the next queued spec, so
    that a restarted compare could have two processes writing one run folder.
    """

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(poll_s)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def worker_pool(jobs: int) -> ProcessPoolExecutor:
    """``jobs`` spawned worker processes that exit when this process dies."""
    return ProcessPoolExecutor(
        max_workers=jobs,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_exit_with_parent,
        initargs=(os.getpid(),),
    )


def run_specs(
    specs: Sequence[RunSpec], out: str | os.PathLike, jobs: int | None = None, progress: bool = True
) -> list[RunSpec]:
    """Train and test every spec not already done (``jobs`` parallel processes); returns those it ran."""
    out = Path(out)
    todo = [s for s in specs if not is_done(out, s)]
    skipped = len(specs) - len(todo)
    if progress and skipped:
        print(f"{skipped} finished run(s) skipped (resume)")
    retest = sum(is_trained(out, s) for s in todo)
    if progress and retest:
        print(f"{retest} trained run(s) only re-evaluated (their test settings changed)")
    if not todo:
        return []
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(todo)))
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(todo), desc=f"training ({jobs} process{'es' if jobs > 1 else ''})", unit="run")

    def report(spec: RunSpec, info: dict[str, Any]) -> None:
        if bar is None:
            return
        modes = info["summary"]
        text = ", ".join(
            f"{m} {'success' if math.isnan(s['worst_unscanned_pct']) else 'full-scan'} "
            f"{100 * s['full_scan_rate']:.0f}%"
            for m, s in modes.items()
        )
        bar.write(f"done {spec.name}: {info['wall_time_s']:.0f} s, {text}")
        bar.update(1)

    try:
        if jobs == 1:
            for spec in todo:
                report(spec, train_and_evaluate(spec, out))
        else:
            with worker_pool(jobs) as pool:
                futures = {pool.submit(train_and_evaluate, spec, str(out)): spec for spec in todo}
                for future in as_completed(futures):
                    report(futures[future], future.result())
    finally:
        if bar is not None:
            bar.close()
    return todo


def expert_reference(
    out: Path,
    env_id: str,
    eval_episodes: int,
    eval_seed: int,
    env_kwargs: dict[str, Any] | None = None,
) -> list[evaluation.EpisodeMetrics]:
    """The expert on the test seeds (cached in ``OUT/expert_episodes.csv``); empty if there is no expert."""
    from sb3_rirl.experts import get_expert

    path = out / "expert_episodes.csv"
    if path.is_file():
        rows = evaluation.read_episodes_csv(path)
        episodes = [_metrics_from_row(r) for r in rows]
        if len(episodes) == eval_episodes and (not episodes or episodes[0].seed == eval_seed):
            return episodes
    if get_expert(env_id) is None:
        return []
    episodes = evaluation.evaluate_expert(env_id, eval_episodes, eval_seed, env_kwargs or None)
    evaluation.write_episodes_csv(path, episodes)
    return episodes


def _metrics_from_row(row: dict[str, Any]) -> evaluation.EpisodeMetrics:
    return evaluation.EpisodeMetrics.from_row(row)


def collect(out: str | os.PathLike, specs: Sequence[RunSpec]) -> None:
    """Merge the runs' files into OUT/training.csv, evaluation.csv and runs.csv (expert rows included)."""
    out = Path(out)
    first = specs[0]
    expert = expert_reference(out, first.env_id, first.eval_episodes, first.eval_seed, first.env_kwargs)
    training: list[dict[str, Any]] = []
    test: list[dict[str, Any]] = []
    runs: list[dict[str, Any]] = []
    curves: list[dict[str, Any]] = []
    fields = [k for k in evaluation.EpisodeMetrics.__dataclass_fields__ if k != "info"]
    for spec in specs:
        folder = run_dir(out, spec)
        for row in (
            _read_rows(folder / "train_episodes.csv")
            if (folder / "train_episodes.csv").stat().st_size
            else []
        ):
            training.append({"algo": spec.algo, "train_seed": spec.seed, **row})
        episodes = [_metrics_from_row(r) for r in evaluation.read_episodes_csv(folder / "eval_episodes.csv")]
        if expert:
            episodes = evaluation.add_expert_reference(episodes, expert)
        test.extend({"algo": spec.algo, "train_seed": spec.seed, **e.row()} for e in episodes)
        if (folder / CURVE).is_file():
            curves.extend(
                {"algo": spec.algo, "train_seed": spec.seed, **r} for r in _read_rows(folder / CURVE)
            )
        info = json.loads((folder / "summary.json").read_text())
        runs.append(
            {
                "algo": spec.algo,
                "train_seed": spec.seed,
                "timesteps": info["timesteps"],
                "wall_time_s": info["wall_time_s"],
            }
        )
    test.extend({"algo": "expert", "train_seed": -1, **e.row()} for e in expert)
    fields += sorted({k for r in test for k in r if k.startswith(evaluation.INFO_PREFIX)})
    _write_rows(
        out / "training.csv",
        training,
        ["algo", "train_seed", "episode", "timesteps", "return", "length", "time"],
    )
    _write_rows(out / "evaluation.csv", test, ["algo", "train_seed", *fields])
    _write_rows(out / "runs.csv", runs, ["algo", "train_seed", "timesteps", "wall_time_s"])
    if curves:
        _write_rows(out / "curves.csv", curves, ["algo", "train_seed", *evaluation.CURVE_FIELDS])


def compare(
    env_id: str,
    algos: Sequence[str],
    out: str | os.PathLike,
    seeds: int | Sequence[int] = 3,
    timesteps: int | None = None,
    jobs: int | None = None,
    progress: bool = True,
    **spec_kwargs: Any,
) -> dict[str, Path]:
    """The whole comparison: specs, training (resumable), merged CSVs, figures and table; returns the artefacts."""
    out = Path(out)
    specs = make_specs(env_id, algos, seeds, timesteps, **spec_kwargs)
    out.mkdir(parents=True, exist_ok=True)
    settings = {
        "env_id": env_id,
        "algos": list(algos),
        "seeds": sorted({s.seed for s in specs}),
        "runs": [s.fingerprint() for s in specs],
    }
    if not all(is_done(out, s) for s in specs):
        # the merged tables describe finished runs only: none may stand beside runs about to change
        for name in (*MERGED, *FIGURES, CURVE_FIGURE, TABLE, *(c[1] for c in CDF_METRICS)):
            (out / name).unlink(missing_ok=True)
    _write_json(out / "compare.json", settings)
    run_specs(specs, out, jobs, progress)
    collect(out, specs)
    return plot(out)


# ------------------------------------------------------------------------------------------ figures, table
def _title(out: Path) -> str:
    try:
        return json.loads((out / "compare.json").read_text())["env_id"]
    except (OSError, KeyError, json.JSONDecodeError):
        return out.name


def _smooth(values: np.ndarray, window: int) -> np.ndarray:
    if window <= 1 or values.size < window:
        return values
    kernel = np.ones(window) / window
    return np.convolve(values, kernel, mode="valid")


def _training_figure(ax: Any, training: list[dict[str, Any]], key: str, algos: Sequence[str]) -> None:
    for algo in algos:
        per_seed = defaultdict(list)
        for row in training:
            if row["algo"] == algo:
                per_seed[row["train_seed"]].append(row[key])
        if not per_seed:
            continue
        n = min(len(v) for v in per_seed.values())
        if n == 0:
            continue
        curves = np.array([v[:n] for v in per_seed.values()], dtype=float)
        window = max(1, n // 50)
        curves = np.array([_smooth(c, window) for c in curves])
        x = np.arange(curves.shape[1]) + window
        mean = curves.mean(axis=0)
        (line,) = ax.plot(x, mean, label=f"{algo} ({len(per_seed)} seed{'s' if len(per_seed) > 1 else ''})")
        if len(curves) > 1:
            std = curves.std(axis=0)
            ax.fill_between(x, mean - std, mean + std, color=line.get_color(), alpha=0.2)
    ax.set_xlabel("training episode")
    ax.grid(alpha=0.3)
    ax.legend()


def _algos_in(rows: list[dict[str, Any]]) -> list[str]:
    seen: dict[str, None] = {}
    for row in rows:
        seen.setdefault(row["algo"], None)
    return list(seen)


def plot(out: str | os.PathLike) -> dict[str, Path]:
    """Draw Figs 6-8 and write the table from OUT's CSVs alone; returns ``{name: path}``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    missing = [n for n in ("training.csv", "evaluation.csv", "runs.csv") if not (out / n).is_file()]
    if missing:
        raise FileNotFoundError(
            f"{out} has no {', '.join(missing)}: run `rirl compare ... --out {out}` first"
        )
    training = _read_rows(out / "training.csv")
    test = _read_rows(out / "evaluation.csv")
    runs = _read_rows(out / "runs.csv")
    for name, rows, needed in (
        ("runs.csv", runs, ("algo", "train_seed", "timesteps", "wall_time_s")),
        ("evaluation.csv", test, ("algo", "mode", "episode_return")),
    ):
        if not rows or any(k not in rows[0] for k in needed):
            raise ValueError(
                f"{out / name} has no rows with the columns {', '.join(needed)}: not the output of "
                f"`rirl compare` (rerun it with --out {out})"
            )
    algos = _algos_in(runs)
    title = _title(out)
    paths = {}
    for name, key, ylabel, heading in (
        (
            FIGURES[0],
            "return",
            "episode reward (sum over the episode)",
            "Fig 6: accumulated reward per training episode",
        ),
        (FIGURES[1], "length", "steps per episode", "Fig 7: steps per training episode"),
    ):
        fig, ax = plt.subplots(figsize=(7, 4.5))
        _training_figure(ax, training, key, algos)
        ax.set_ylabel(ylabel)
        ax.set_title(f"{heading}\n{title} (mean ± std over seeds)")
        fig.tight_layout()
        fig.savefig(out / name, dpi=120)
        plt.close(fig)
        paths[name] = out / name

    name, path = _cdf_figure(plt, out, test, algos, title)
    paths[name] = path
    if (out / "curves.csv").is_file():
        curves = _read_rows(out / "curves.csv")
        paths[CURVE_FIGURE] = curve_figure(plt, curves, out / CURVE_FIGURE, title)
    paths[TABLE] = write_table(out, test, runs, title)
    return paths


# Student t 0.975 quantiles for 1..30 degrees of freedom (beyond: the normal's 1.960)
_T975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145,
         2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048,
         2.045, 2.042)  # fmt: skip


def t_quantile_975(dof: int) -> float:
    """The two-sided 95 % Student t quantile for ``dof`` degrees of freedom."""
    if dof < 1:
        raise ValueError(f"need at least 1 degree of freedom, got {dof}")
    return _T975[dof - 1] if dof <= len(_T975) else 1.960


def curve_summary(
    curves: list[dict[str, Any]], key: str = "mean_return"
) -> dict[tuple[str, str], dict[str, Any]]:
    """Per (algo, mode): the evaluation steps and, over seeds, the mean of ``key`` and its 95 % interval
    (Student t over the seeds' values at each point; a point counts only where every seed has it)."""
    by: dict[tuple[str, str], dict[int, dict[int, float]]] = defaultdict(lambda: defaultdict(dict))
    for r in curves:
        by[(r["algo"], r["mode"])][int(r["timesteps"])][int(r["train_seed"])] = float(r[key])
    out: dict[tuple[str, str], dict[str, Any]] = {}
    for group, points in by.items():
        n_seeds = max(len(v) for v in points.values())
        steps = sorted(t for t, v in points.items() if len(v) == n_seeds)
        values = np.array([[points[t][s] for s in sorted(points[t])] for t in steps])  # (points, seeds)
        mean = values.mean(axis=1)
        if n_seeds > 1:
            half = t_quantile_975(n_seeds - 1) * values.std(axis=1, ddof=1) / np.sqrt(n_seeds)
        else:
            half = np.zeros_like(mean)
        out[group] = {"timesteps": np.array(steps), "values": values, "mean": mean, "low": mean - half,
                      "high": mean + half, "n_seeds": n_seeds}  # fmt: skip
    return out


def curve_figure(
    plt: Any, curves: list[dict[str, Any]], path: Path, title: str, key: str = "mean_return"
) -> Path:
    """Learning curves: ``key`` at each evaluation point, mean and 95 % interval over seeds, one panel per mode."""
    summary = curve_summary(curves, key)
    modes = [m for m in evaluation.MODES if any(g[1] == m for g in summary)]
    fig, axes = plt.subplots(1, len(modes), figsize=(6.5 * len(modes), 4.5), squeeze=False)
    for ax, mode in zip(axes[0], modes, strict=True):
        for (algo, m), s in summary.items():
            if m != mode:
                continue
            ax.plot(s["timesteps"], s["mean"], label=f"{algo} ({s['n_seeds']} seeds)")
            ax.fill_between(s["timesteps"], s["low"], s["high"], alpha=0.2)
        ax.set_xlabel("env steps")
        ax.set_ylabel(key.replace("_", " "))
        ax.set_title(f"{title}: {mode} (mean, 95 % interval over seeds)")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _has_values(test: list[dict[str, Any]], key: str) -> bool:
    return any(isinstance(r.get(key), (int, float)) and not math.isnan(r[key]) for r in test)


def _cdf_figure(
    plt: Any, out: Path, test: list[dict[str, Any]], algos: Sequence[str], title: str
) -> tuple[str, Path]:
    """Fig 8: CDF over the test episodes of the first :data:`CDF_METRICS` entry with data, per mode."""
    key, name, xlabel, what = next((c for c in CDF_METRICS if _has_values(test, c[0])), CDF_METRICS[0])
    modes = [m for m in evaluation.MODES if any(r["mode"] == m for r in test)] or ["expert"]
    fig, axes = plt.subplots(1, len(modes), figsize=(6 * len(modes), 4.5), squeeze=False)
    for ax, mode in zip(axes[0], modes, strict=True):
        drawn = False
        for algo in [*algos, "expert"]:
            values = np.array(
                [r.get(key, math.nan) for r in test if r["algo"] == algo and r["mode"] in (mode, "expert")],
                dtype=float,
            )
            values = np.sort(values[~np.isnan(values)])
            if values.size:
                drawn = True
                cdf = np.arange(1, values.size + 1) / values.size
                ax.step(
                    np.concatenate([[min(0.0, values[0])], values]),
                    np.concatenate([[0.0], cdf]),
                    where="post",
                    label=algo,
                    linestyle="--" if algo == "expert" else "-",
                )
        ax.set_xlabel(xlabel)
        ax.set_ylabel("fraction of test episodes")
        if key == "unscanned_pct":
            ax.set_xlim(-2, 102)  # the expert's all-zero CDF stays visible
        ax.set_ylim(0, 1.02)
        ax.set_title(f"{mode} actions")
        ax.grid(alpha=0.3)
        if drawn:
            ax.legend(loc="lower right" if key == "unscanned_pct" else "upper left")
        else:
            ax.text(0.5, 0.5, "no tag data for this environment", ha="center", transform=ax.transAxes)
    fig.suptitle(f"Fig 8: CDF of {what} over test episodes — {title}")
    fig.tight_layout()
    fig.savefig(out / name, dpi=120)
    plt.close(fig)
    return name, out / name


def _fmt(values: Sequence[float], scale: float = 1.0, digits: int = 1) -> str:
    arr = np.array(values, dtype=float) * scale
    arr = arr[~np.isnan(arr)]
    if arr.size == 0:
        return "n/a"
    if arr.size == 1:
        return f"{arr[0]:.{digits}f}"
    return f"{arr.mean():.{digits}f} ± {arr.std():.{digits}f}"


def _store_columns() -> list[tuple[str, str, float, int]]:
    return [
        ("full-scan %", "full_scan_rate", 100.0, 1),
        ("worst unscanned %", "worst_unscanned_pct", 1.0, 1),
        ("median steps", "median_steps", 1.0, 0),
        ("median steps (finished)", "median_steps_finished", 1.0, 0),
        ("p95 steps", "p95_steps", 1.0, 0),
        ("efficiency vs expert", "efficiency_vs_expert", 1.0, 2),
        ("collisions / 1k steps", "collisions_per_1000_steps", 1.0, 2),
        ("test return", "mean_return", 1.0, 1),
    ]


def _generic_columns(test: list[dict[str, Any]]) -> list[tuple[str, str, float, int]]:
    """Columns outside the store: success, crash rate and each episode-end info number (mean)."""
    keys = sorted(
        k[len(evaluation.INFO_PREFIX) :]
        for k in {k for r in test for k in r}
        if k.startswith(evaluation.INFO_PREFIX)
    )
    cols = [("success %", "success_rate", 100.0, 1)]
    if "crashed" in keys:  # crash % counts any unsuccessful termination (off the road too)
        cols += [("crash %", "crash_rate", 100.0, 1), ("collision %", "mean_crashed", 100.0, 1)]
    cols += [(f"{k} at end (mean)", f"mean_{k}", 1.0, 1) for k in keys if k != "crashed"]
    cols += [("median steps", "median_steps", 1.0, 0), ("test return", "mean_return", 1.0, 1)]
    return cols


def write_table(out: Path, test: list[dict[str, Any]], runs: list[dict[str, Any]], title: str) -> Path:
    """Markdown table per evaluation mode: per-seed summaries, mean ± std over seeds (store envs: and
    each seed's full-scan rate, in seed order).

    Store columns for an env with tag data, else success / crash rate / episode-end info numbers.
    """
    lines = [f"# Comparison on {title}", ""]
    n_eval = len({r["episode"] for r in test})
    store = _has_values(test, "tags_total")
    if store:
        lines.append(
            f"{n_eval} test episodes per run; values are mean ± std over seeds of each seed's summary "
            "(steps: episode length, unfinished episodes at the step limit; efficiency = expert_steps / max(steps, expert_steps), 0 if unfinished)."
        )
        columns = _store_columns()
    else:
        lines.append(
            f"{n_eval} test episodes per run; values are mean ± std over seeds of each seed's summary "
            "(success: info['is_success']; crash: crashed, or terminated without success, e.g. off the road; "
            "collision: info['crashed'] on the last step; "
            "'at end': the info value on an episode's last step; steps: episode length)."
        )
        columns = _generic_columns(test)
    per_seed_col = " full-scan % per seed |" if store else ""
    header = (
        "| algorithm | seeds | "
        + " | ".join(c[0] for c in columns)
        + f" |{per_seed_col} training steps | wall time (s) |"
    )
    sep = "|" + "---|" * (len(columns) + 4 + int(store))
    algos = _algos_in(runs)
    budget = {a: [r["timesteps"] for r in runs if r["algo"] == a] for a in algos}
    walls = {a: [r["wall_time_s"] for r in runs if r["algo"] == a] for a in algos}
    modes = [m for m in evaluation.MODES if any(r["mode"] == m for r in test)]
    for mode in modes:
        lines += ["", f"## {mode} actions", "", header, sep]
        for algo in [*algos, "expert"]:
            rows = [
                r for r in test if r["algo"] == algo and r["mode"] == (mode if algo != "expert" else "expert")
            ]
            if not rows:
                continue
            per_seed = defaultdict(list)
            for r in rows:
                per_seed[r["train_seed"]].append(_metrics_from_row(r))
            summaries = [evaluation.summarize(per_seed[k]) for k in sorted(per_seed)]
            cells = [
                _fmt([s.get(key, math.nan) for s in summaries], scale, digits)
                for _, key, scale, digits in columns
            ]
            if store:  # the spread behind the mean ± std, seed by seed
                cells.append(" / ".join(f"{100 * s['full_scan_rate']:.0f}" for s in summaries))
            lines.append(
                f"| {algo} | {len(summaries) if algo != 'expert' else '-'} | "
                + " | ".join(cells)
                + f" | {_fmt(budget.get(algo, [math.nan]), digits=0)} | {_fmt(walls.get(algo, [math.nan]), digits=0)} |"
            )
    path = out / TABLE
    path.write_text("\n".join(lines) + "\n")
    return path

"""``rirl compare`` / ``rirl plot``: train every (algorithm, seed) from the YAML files, test, and draw Figs 6-8.

Layout of ``OUT``::

    OUT/compare.json                 the settings of the comparison
    OUT/runs/<algo>/seed_<s>/        one run: rl-zoo3 log folder (model, Monitor CSVs, config),
                                     train_episodes.csv, eval_episodes.csv, summary.json, train.log,
                                     done.json (written last: a run with it and the same settings is skipped);
                                     while it trains, zoo/.../checkpoint.pkl and its files: a rerun of the
                                     comparison continues the training from there (docs/reliability.md)
    OUT/training.csv                 algo, train_seed, episode, timesteps, return, length, time (all runs)
    OUT/evaluation.csv               algo, train_seed, mode, episode, seed (of the test episode), ...
                                     (expert rows: algo "expert", train_seed -1)
    OUT/expert_episodes.csv          the expert on the test seeds (computed once, reused on resume)
    OUT/runs.csv                     algo, train_seed, timesteps, wall_time_s
    OUT/results.md                   the table
    OUT/fig6_training_reward.png, fig7_training_steps.png, fig8_unscanned_cdf.png (store; for an env
                                     without tags but with info["distance"]: fig8_distance_cdf.png)

Every run is built by rl-zoo3's ExperimentManager (ours, see :mod:`sb3_rirl.experiments.zoo`) from the algorithm's YAML
entry with ``n_timesteps`` replaced by the comparison budget and the same ``-params`` overrides for all
(adversarial keys such as ``mu`` or ``demonstrations`` only reach the adversarial algorithms), so
a run is exactly ``python -m sb3_rirl.train --algo A --env E --seed S -n N``. The test evaluation uses
episodes ``eval_seed .. eval_seed + eval_episodes - 1`` for every run and the expert (see
:mod:`sb3_rirl.experiments.evaluation`). ``rirl plot OUT`` redraws the figures and table from the CSVs alone.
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
import sys
import threading
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from sb3_rirl.algos import ALGOS
from sb3_rirl.experiments import callbacks, checkpoints, evaluation, zoo
from sb3_rirl.experiments.agents import source_commit
from sb3_rirl.experiments.report import (
    BEST_EVALUATION,
    CDF_METRICS,
    CURVE_FIGURE,
    FIGURES,
    TABLE,
    plot,
    read_rows,
)

CURVE = "curve.csv"  # a run's learning curve; OUT/curves.csv merges them
BEST_DIR = "best"  # a run's best models on validation (--best-episodes)
BEST_EPISODES = "eval_episodes_best.csv"  # their final test; OUT/evaluation_best.csv merges them
#: merged from the runs by collect()
MERGED = ("training.csv", "evaluation.csv", "runs.csv", "curves.csv", BEST_EVALUATION)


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
    best_episodes: int = (
        0  # > 0: at each curve point, keep the best model per mode on this many validation episodes
    )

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
        if not self.best_episodes:  # and without best-model selection
            del d["best_episodes"]
        return d


#: the settings that decide only the final test, not the training (a change re-evaluates, never retrains)
EVAL_SETTINGS = ("eval_episodes", "eval_seed", "eval_modes", "n_eval_envs")


def comparable(fingerprint: dict[str, Any]) -> dict[str, Any]:
    """A fingerprint as compared with a run's markers: a packaged hyperparameter file counts by its name
    (``sb3_rirl/hyperparams/<algo>.yml``), not by the checkout it was read from, so a run trained from one
    worktree or clone is finished (or resumable) for another."""
    conf = str(fingerprint.get("conf", ""))
    head, sep, tail = conf.rpartition("/sb3_rirl/hyperparams/")
    if not sep:
        return fingerprint
    return {**fingerprint, "conf": f"<packaged>/{tail}"}


def training_part(fingerprint: dict[str, Any]) -> dict[str, Any]:
    """A fingerprint without the final test's settings; runs with learning curves keep the settings the
    curve points were evaluated with (seed, modes, envs)."""
    dropped = ("eval_episodes",) if fingerprint.get("eval_freq") else EVAL_SETTINGS
    return {k: v for k, v in comparable(fingerprint).items() if k not in dropped}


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
    return marker is not None and comparable(marker.get("spec", {})) == comparable(spec.fingerprint())


def is_trained(out: Path, spec: RunSpec) -> bool:
    """Whether ``spec``'s training finished earlier with the same training settings (``trained.json``, or
    the ``done.json`` of a run from before it existed) and its model is still there."""
    marker = _finished_training(run_dir(out, spec), spec)
    return marker is not None and training_part(marker.get("spec", {})) == training_part(spec.fingerprint())


def _finished_training(folder: Path, spec: RunSpec) -> dict[str, Any] | None:
    """The marker of a finished training in ``folder`` (``trained.json``, or the ``done.json`` of a run from
    before it existed) if its model is still there, whatever its settings."""
    marker = _marker(folder / "trained.json") or _marker(folder / "done.json")
    if marker is None or not any((folder / "zoo").glob(f"**/{spec.env_id}.zip")):
        return None
    return marker


def _checkpointed_training(folder: Path, spec: RunSpec) -> tuple[Path, dict[str, Any]] | None:
    """The rl-zoo3 folder and checkpoint manifest of an unfinished training in ``folder``, whatever its
    settings."""
    run = checkpoints.resumable_run(folder / "zoo", spec.algo, spec.env_id)
    manifest = None if run is None else checkpoints.read_checkpoint(run)
    return None if run is None or manifest is None else (run, manifest)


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
    total: float = 0  # an int at run time (a sum of lengths), typed as the episode dicts' values
    for i, e in enumerate(episodes):
        total += e["length"]
        e["episode"], e["timesteps"] = i, total
    return episodes


def resumable(out: Path, spec: RunSpec) -> Path | None:
    """The rl-zoo3 folder of ``spec``'s unfinished training if it left a checkpoint of the same training
    settings (``rirl compare`` then continues it), else ``None``."""
    found = _checkpointed_training(run_dir(out, spec), spec)
    if found is None:
        return None
    run, manifest = found
    same = training_part(manifest.get("meta", {}).get("spec", {})) == training_part(spec.fingerprint())
    return run if same else None


def _settings_diff(old: dict[str, Any], new: dict[str, Any]) -> str:
    keys = sorted(k for k in old.keys() | new.keys() if old.get(k) != new.get(k))
    return ", ".join(f"{k} {old.get(k, '(unset)')!r} -> {new.get(k, '(unset)')!r}" for k in keys)


def replaced_runs(out: str | os.PathLike, specs: Sequence[RunSpec]) -> list[str]:
    """The work in ``out`` that training ``specs`` would delete: finished trainings (``trained.json`` /
    ``done.json`` with their model) and checkpointed unfinished ones whose training settings differ from
    the spec's; one line each, naming the settings that differ."""
    out = Path(out)
    lines = []
    for spec in specs:
        folder, new = run_dir(out, spec), training_part(spec.fingerprint())
        marker = _finished_training(folder, spec)
        if marker is not None:
            old, what = marker.get("spec", {}), "finished training"
        else:
            found = _checkpointed_training(folder, spec)
            if found is None:
                continue
            manifest = found[1]
            old = manifest.get("meta", {}).get("spec", {})
            what = f"checkpoint at {manifest.get('num_timesteps', '?')} steps"
        if training_part(old) != new:
            lines.append(f"{spec.name} ({what}): {_settings_diff(training_part(old), new)}")
    return lines


def refuse_replacing(out: str | os.PathLike, specs: Sequence[RunSpec]) -> None:
    """Raise ``FileExistsError`` if training ``specs`` in ``out`` would delete earlier work
    (:func:`replaced_runs`), naming each run and what changed."""
    lines = replaced_runs(out, specs)
    if lines:
        raise FileExistsError(
            f"{len(lines)} run(s) in {out} were trained with other settings, and training them again would "
            "delete that work:\n  " + "\n  ".join(lines) + "\nuse another --out, or pass --retrain "
            "(retrain=True) to replace them"
        )


def train_and_evaluate(
    spec: RunSpec, out: str | os.PathLike, checkpoint_freq: int = checkpoints.CHECKPOINT_FREQ
) -> dict[str, Any]:
    """Train ``spec`` (unless its training is already there), test it, write its files; returns its summaries.

    Every ``checkpoint_freq`` env steps the training leaves a checkpoint; an unfinished training with one
    (a killed ``rirl compare``) is continued from it, anything else unfinished is started again.
    """
    import torch

    torch.set_num_threads(1)
    zoo.register()
    folder = run_dir(Path(out), spec)
    if is_trained(Path(out), spec):
        for manifest in folder.glob(
            f"zoo/*/*/{checkpoints.CHECKPOINT_MANIFEST}"
        ):  # killed before it was removed
            checkpoints.discard_checkpoint(manifest.parent)
        return evaluate_run(spec, out)
    resume = resumable(Path(out), spec)
    if resume is None:
        if folder.exists():
            shutil.rmtree(folder)  # an unfinished or outdated training without a checkpoint: start again
        folder.mkdir(parents=True)
    manager_class: Any = zoo.experiment_manager_class()  # ours: with the checkpoint keywords
    with open(folder / "train.log", "a" if resume else "w") as log, contextlib.redirect_stdout(log):
        manager = manager_class(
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
            checkpoint_freq=checkpoint_freq,
            resume=resume,
            checkpoint_meta={"spec": spec.fingerprint()},
            discard_checkpoint_when_done=False,  # only once trained.json says so (below)
        )
        results = manager.setup_experiment()
        assert results is not None
        model, _ = results
        for callback in manager.callbacks:  # train.log gets a line per checkpoint, the run's progress
            if isinstance(callback, checkpoints.ResumableCheckpoint):
                callback.verbose = 1
        if spec.eval_freq:
            manager.callbacks.append(
                callbacks.EvaluationCurveCallback(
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
        if spec.best_episodes:
            manager.callbacks.append(
                callbacks.BestModelCallback(
                    spec.env_id,
                    spec.eval_freq,
                    spec.best_episodes,
                    folder / BEST_DIR,
                    callbacks.VALIDATION_SEED,
                    spec.eval_modes,
                    spec.n_eval_envs,
                    dict(spec.env_kwargs) or None,
                )  # fmt: skip
            )
        manager.learn(model)  # rl-zoo3 swallows KeyboardInterrupt here ...
        manager.save_trained_model(model)
    if model.num_timesteps < spec.timesteps:  # ... so an interrupted run must not be marked done
        raise KeyboardInterrupt(f"{spec.name} stopped at {model.num_timesteps} of {spec.timesteps} steps")
    wall = manager.wall_time_s()  # of every attempt, up to the checkpoint each later one resumed from
    train_rows = read_monitor(Path(manager.save_path))
    _write_rows(folder / "train_episodes.csv", train_rows)
    trained = {
        "spec": spec.fingerprint(),
        "wall_time_s": wall,
        "timesteps": int(model.num_timesteps),
        "commit": source_commit(),  # of the code that trained it (None outside a git checkout)
    }
    if manager.resumed_from is not None:
        trained["resumed_from"] = manager.resumed_from
    _write_json(folder / "trained.json", trained)
    checkpoints.discard_checkpoint(manager.save_path)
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
    if spec.best_episodes:
        info["best"] = evaluate_best(spec, folder)
    _write_json(folder / "summary.json", info)
    if not (folder / "trained.json").is_file():  # a run from before trained.json: keep its training record
        _write_json(folder / "trained.json", {**trained, "timesteps": timesteps})
    _write_json(folder / "done.json", {"spec": spec.fingerprint(), "wall_time_s": wall})
    return info


def evaluate_best(spec: RunSpec, folder: Path) -> dict[str, Any]:
    """The final test of each mode's best model on validation (``BestModelCallback``), in that mode only:
    writes ``eval_episodes_best.csv``; returns ``{mode: summary}`` with the model's ``timesteps`` and
    validation ``score``."""
    best = callbacks.read_best(folder / BEST_DIR)
    missing = [m for m in spec.eval_modes if m not in best]
    if missing:
        raise FileNotFoundError(
            f"{spec.name}: no best model on validation for {', '.join(missing)} in {folder / BEST_DIR}"
        )
    episodes: list[evaluation.EpisodeMetrics] = []
    summaries: dict[str, Any] = {}
    for mode in spec.eval_modes:
        model, normalize = evaluation.load_model(
            folder / BEST_DIR / best[mode]["dir"], spec.env_id, spec.algo
        )
        run, summary = evaluation.evaluate(
            model, spec.env_id, spec.eval_episodes, spec.eval_seed, modes=(mode,), n_envs=spec.n_eval_envs,
            env_kwargs=dict(spec.env_kwargs) or None, normalize_obs=normalize, with_expert=False,
        )  # fmt: skip
        episodes.extend(run)
        summaries[mode] = {
            **summary[mode],
            "timesteps": best[mode]["timesteps"],
            "score": best[mode]["score"],
        }
    evaluation.write_episodes_csv(folder / BEST_EPISODES, episodes)
    return summaries


def _write_rows(path: Path, rows: Sequence[dict[str, Any]], fields: Sequence[str] | None = None) -> None:
    fields = list(fields or (rows[0].keys() if rows else []))
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)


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
    best_episodes: int = 0,
) -> list[RunSpec]:
    """One spec per (algorithm, seed); checks algorithms, env id and YAML before anything trains.

    ``seeds``: a count (seeds 0..n-1) or explicit seeds. ``timesteps=None``: each file's ``n_timesteps``
    (only fair if they agree, as in our packaged files). ``best_episodes > 0`` (with ``eval_freq``): at each
    curve point each mode's best model so far is kept, picked on that many validation episodes (seeds from
    :data:`~sb3_rirl.experiments.callbacks.VALIDATION_SEED`), and gets its own final test.
    """
    zoo.register_envs()
    import gymnasium as gym

    if env_id not in gym.registry:
        raise ValueError(f"unknown environment id {env_id!r} (not in the gymnasium registry)")
    known = ALGOS
    unknown = [a for a in algos if a not in known]
    if unknown:
        raise ValueError(f"unknown algorithm(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
    if not algos:
        raise ValueError("no algorithms to compare")
    if isinstance(eval_freq, bool) or not isinstance(eval_freq, int) or eval_freq < 0:
        raise ValueError(f"eval_freq must be an integer >= 0 (0: no learning curve), got {eval_freq!r}")
    if isinstance(curve_episodes, bool) or not isinstance(curve_episodes, int) or curve_episodes < 1:
        raise ValueError(f"curve_episodes must be a positive integer, got {curve_episodes!r}")
    if isinstance(best_episodes, bool) or not isinstance(best_episodes, int) or best_episodes < 0:
        raise ValueError(
            f"best_episodes must be an integer >= 0 (0: no best-model selection), got {best_episodes!r}"
        )
    if best_episodes and not eval_freq:
        raise ValueError("best_episodes needs eval_freq > 0: the best models are picked at the curve points")
    validation = range(callbacks.VALIDATION_SEED, callbacks.VALIDATION_SEED + best_episodes)
    tested = range(eval_seed, eval_seed + max(eval_episodes, curve_episodes if eval_freq else 0))
    if best_episodes and validation.start < tested.stop and tested.start < validation.stop:
        raise ValueError(
            f"the test episodes (seeds {tested.start}..{tested.stop - 1}) overlap the validation episodes "
            f"(seeds {validation.start}..{validation.stop - 1}): a model picked on them would be tested on them; "
            "choose another eval_seed"
        )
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
        merged = {**entry, **overrides}
        zoo.translate_adversarial(algo, merged)
        if merged.get("frame_stack"):
            raise ValueError(
                f"{algo} on {env_id}: frame_stack is not supported by rirl compare, whose test episodes run "
                "on unstacked envs; train with rirl train (rl-zoo3 stacks the frames there, and enjoy too)"
            )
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
                    int(best_episodes),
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


BACKENDS = ("local", "ray")
#: how often Ray starts a run again whose worker died (killed, out of memory, node lost); each new attempt
#: continues from the run's latest checkpoint. A run that raises is not retried (retry_exceptions=False).
RAY_MAX_RETRIES = 3


def import_ray() -> Any:
    """``ray``, or an ImportError that says how to install it (an optional extra)."""
    try:
        import ray
    except ImportError as err:
        raise ImportError(
            "the Ray backend needs Ray, an optional dependency: pip install 'sb3-rirl[ray]'"
        ) from err
    return ray


def check_backend(backend: str, address: str | None, ray_cpus: float, ray_gpus: float) -> None:
    """Refuse an unknown backend, an address without Ray, bad resource requests and a missing Ray."""
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; known: {', '.join(BACKENDS)}")
    if address is not None and backend != "ray":
        raise ValueError("an address is for the Ray backend only (backend='ray')")
    for name, value in (("ray_cpus", ray_cpus), ("ray_gpus", ray_gpus)):
        if isinstance(value, bool) or not isinstance(value, int | float) or not 0 <= value < math.inf:
            raise ValueError(f"{name} must be a number >= 0, got {value!r}")
    if backend == "ray":
        import_ray()


def _ray_fits(ray: Any, cpus: float, gpus: float) -> bool:
    """Whether some alive node of the Ray cluster has ``cpus`` CPUs and ``gpus`` GPUs (one run's request)."""
    return any(
        node.get("Alive", True)
        and node["Resources"].get("CPU", 0) >= cpus
        and node["Resources"].get("GPU", 0) >= gpus
        for node in ray.nodes()
    )


def _run_on_ray(
    todo: Sequence[RunSpec],
    out: Path,
    checkpoint_freq: int,
    cpus: int,
    address: str | None,
    ray_cpus: float,
    ray_gpus: float,
    report: Any,
    start: Any,
) -> None:
    """Every spec of ``todo`` as a Ray task (``ray_cpus`` CPUs, ``ray_gpus`` GPUs each) running
    :func:`train_and_evaluate`; ``report(spec, info)`` as each finishes. Ray is initialised here unless it
    already is: a new local instance of ``cpus`` CPUs for ``address=None`` and no ``RAY_ADDRESS``, else a
    connection to that cluster; either is shut down (disconnected) at the end, a caller's Ray never."""
    ray = import_ray()
    owned = not ray.is_initialized()
    if owned:
        address = address or os.environ.get("RAY_ADDRESS") or None
        if address is None:  # "local": a new instance even where `ray start` began one
            # Ray starts workers at niceness 15: any other job on the machine would starve the runs (the
            # local process pool runs at the normal priority, and so do these)
            os.environ.setdefault("RAY_worker_niceness", "0")
            ray.init(address="local", num_cpus=cpus, ignore_reinit_error=True)
        else:
            ray.init(address=address, ignore_reinit_error=True)
    pending: list[Any] = []
    try:
        if not _ray_fits(ray, ray_cpus, ray_gpus):
            need = f"{ray_cpus:g} CPU(s) and {ray_gpus:g} GPU(s)"
            if owned and address is None:
                raise ValueError(f"no node of the local Ray instance has the {need} a run asks for")
            print(
                f"warning: no Ray node has the {need} a run asks for yet (waiting for one)", file=sys.stderr
            )
        # Ray hides no GPU from a task that asks for none: hide them here, or "auto" would pick GPU 0
        hide_gpus = {} if ray_gpus else {"runtime_env": {"env_vars": {"CUDA_VISIBLE_DEVICES": ""}}}
        task = ray.remote(
            num_cpus=ray_cpus,
            num_gpus=ray_gpus,
            max_retries=RAY_MAX_RETRIES,
            retry_exceptions=False,
            **hide_gpus,
        )(train_and_evaluate)
        folder = str(out.absolute())  # the same path on every node (a shared filesystem)
        specs = {
            task.options(name=f"rirl compare {spec.name}").remote(spec, folder, checkpoint_freq): spec
            for spec in todo
        }
        pending = list(specs)
        start(f"training (Ray, {ray.cluster_resources().get('CPU', 0):g} CPUs)")
        error: BaseException | None = None
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                try:
                    info = ray.get(ref)
                except ray.exceptions.RayTaskError as err:  # the run raised: the others go on, as locally
                    error = error or (err.cause if isinstance(err.cause, BaseException) else err)
                    continue
                report(specs[ref], info)
        if error is not None:
            raise error
    finally:
        for ref in pending:  # stopped early (Ctrl-C, a Ray error): no run may go on writing its folder
            with contextlib.suppress(Exception):
                ray.cancel(ref, force=True)
        if owned:
            ray.shutdown()


def run_specs(
    specs: Sequence[RunSpec],
    out: str | os.PathLike,
    jobs: int | None = None,
    progress: bool = True,
    checkpoint_freq: int = checkpoints.CHECKPOINT_FREQ,
    backend: str = "local",
    address: str | None = None,
    ray_cpus: float = 1,
    ray_gpus: float = 0,
    retrain: bool = False,
) -> list[RunSpec]:
    """Train and test every spec not already done; returns those it ran.

    ``backend="local"``: ``jobs`` parallel processes (default: the CPU cores). ``backend="ray"``: one Ray
    task per run asking for ``ray_cpus`` CPUs and ``ray_gpus`` GPUs, on the Ray this process already
    initialised, else on the cluster at ``address`` (or ``$RAY_ADDRESS``; ``"auto"``: the one ``ray
    start`` began on this machine), else on a new local instance of ``jobs`` CPUs; ``out`` must be on a
    filesystem every node sees under the same path. A run whose worker dies is started again by Ray
    (up to :data:`RAY_MAX_RETRIES` times) and continues from its latest checkpoint.

    Unfinished trainings that left a checkpoint continue from it (``checkpoint_freq``: env steps between
    two checkpoints, 0 for none). Work trained with other settings is refused (:func:`refuse_replacing`)
    unless ``retrain``; then it is deleted and trained again."""
    check_backend(backend, address, ray_cpus, ray_gpus)
    out = Path(out)
    if not retrain:
        refuse_replacing(out, specs)
    todo = [s for s in specs if not is_done(out, s)]
    skipped = len(specs) - len(todo)
    if progress and skipped:
        print(f"{skipped} finished run(s) skipped (resume)")
    retest = sum(is_trained(out, s) for s in todo)
    if progress and retest:
        print(f"{retest} trained run(s) only re-evaluated (their test settings changed)")
    resumed = sum(not is_trained(out, s) and resumable(out, s) is not None for s in todo)
    if progress and resumed:
        print(f"{resumed} unfinished run(s) resumed from their checkpoints")
    if not todo:
        return []
    cpus = jobs or os.cpu_count() or 1  # of a local Ray instance (idle ones cost nothing)
    jobs = max(1, min(cpus, len(todo)))
    bar = None

    def start(desc: str) -> None:
        nonlocal bar
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=len(todo), desc=desc, unit="run")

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
        if backend == "ray":
            _run_on_ray(todo, out, checkpoint_freq, cpus, address, ray_cpus, ray_gpus, report, start)
        elif jobs == 1:
            start("training (1 process)")
            for spec in todo:
                report(spec, train_and_evaluate(spec, out, checkpoint_freq))
        else:
            start(f"training ({jobs} processes)")
            with worker_pool(jobs) as pool:
                futures = {
                    pool.submit(train_and_evaluate, spec, str(out), checkpoint_freq): spec for spec in todo
                }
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
        episodes = [evaluation.EpisodeMetrics.from_row(r) for r in rows]
        if len(episodes) == eval_episodes and (not episodes or episodes[0].seed == eval_seed):
            return episodes
    if get_expert(env_id) is None:
        return []
    episodes = evaluation.evaluate_expert(env_id, eval_episodes, eval_seed, env_kwargs or None)
    evaluation.write_episodes_csv(path, episodes)
    return episodes


def _tested_rows(
    path: Path, spec: RunSpec, expert: Sequence[evaluation.EpisodeMetrics]
) -> list[dict[str, Any]]:
    """A run's test episodes as merged rows, with the expert's steps on the same seeds (if any)."""
    episodes = [evaluation.EpisodeMetrics.from_row(r) for r in evaluation.read_episodes_csv(path)]
    if expert:
        episodes = evaluation.add_expert_reference(episodes, expert)
    return [{"algo": spec.algo, "train_seed": spec.seed, **e.row()} for e in episodes]


def collect(out: str | os.PathLike, specs: Sequence[RunSpec]) -> None:
    """Merge the runs' files into OUT/training.csv, evaluation.csv and runs.csv (expert rows included)."""
    out = Path(out)
    first = specs[0]
    expert = expert_reference(out, first.env_id, first.eval_episodes, first.eval_seed, first.env_kwargs)
    training: list[dict[str, Any]] = []
    test: list[dict[str, Any]] = []
    runs: list[dict[str, Any]] = []
    curves: list[dict[str, Any]] = []
    best: list[dict[str, Any]] = []
    for spec in specs:
        folder = run_dir(out, spec)
        for row in (
            read_rows(folder / "train_episodes.csv") if (folder / "train_episodes.csv").stat().st_size else []
        ):
            training.append({"algo": spec.algo, "train_seed": spec.seed, **row})
        test.extend(_tested_rows(folder / "eval_episodes.csv", spec, expert))
        if spec.best_episodes:
            best.extend(_tested_rows(folder / BEST_EPISODES, spec, expert))
        if (folder / CURVE).is_file():
            curves.extend(
                {"algo": spec.algo, "train_seed": spec.seed, **r} for r in read_rows(folder / CURVE)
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
    _write_rows(
        out / "training.csv",
        training,
        ["algo", "train_seed", "episode", "timesteps", "return", "length", "time"],
    )
    evaluation.write_episode_rows(out / "evaluation.csv", test, ("algo", "train_seed"))
    _write_rows(out / "runs.csv", runs, ["algo", "train_seed", "timesteps", "wall_time_s"])
    if curves:
        _write_rows(out / "curves.csv", curves, ["algo", "train_seed", *callbacks.CURVE_FIELDS])
    if best:
        evaluation.write_episode_rows(out / BEST_EVALUATION, best, ("algo", "train_seed"))


def compare(
    env_id: str,
    algos: Sequence[str],
    out: str | os.PathLike,
    seeds: int | Sequence[int] = 3,
    timesteps: int | None = None,
    jobs: int | None = None,
    progress: bool = True,
    checkpoint_freq: int = checkpoints.CHECKPOINT_FREQ,
    backend: str = "local",
    address: str | None = None,
    ray_cpus: float = 1,
    ray_gpus: float = 0,
    command: str | None = None,
    retrain: bool = False,
    **spec_kwargs: Any,
) -> dict[str, Path]:
    """The whole comparison: specs, training (resumable: a checkpoint every ``checkpoint_freq`` env steps;
    on local processes or Ray, see :func:`run_specs`), merged CSVs, figures and table; returns the artefacts.

    ``command`` (the command line, if any) is kept in ``compare.json`` for the provenance of its runs.
    Runs of ``out`` trained with other settings are refused before any file changes, unless ``retrain``."""
    out = Path(out)
    if isinstance(checkpoint_freq, bool) or not isinstance(checkpoint_freq, int) or checkpoint_freq < 0:
        raise ValueError(f"checkpoint_freq must be an integer >= 0 (0: none), got {checkpoint_freq!r}")
    check_backend(backend, address, ray_cpus, ray_gpus)  # a missing Ray fails before any file changes
    specs = make_specs(env_id, algos, seeds, timesteps, **spec_kwargs)
    if not retrain:
        refuse_replacing(out, specs)
    out.mkdir(parents=True, exist_ok=True)
    settings = {
        "env_id": env_id,
        "algos": list(algos),
        "seeds": sorted({s.seed for s in specs}),
        "runs": [s.fingerprint() for s in specs],
    }
    if command:
        settings["command"] = command
    if not all(is_done(out, s) for s in specs):
        # the merged tables describe finished runs only: none may stand beside runs about to change
        for name in (*MERGED, *FIGURES, CURVE_FIGURE, TABLE, *(c[1] for c in CDF_METRICS)):
            (out / name).unlink(missing_ok=True)
    _write_json(out / "compare.json", settings)
    run_specs(specs, out, jobs, progress, checkpoint_freq, backend, address, ray_cpus, ray_gpus, retrain)
    collect(out, specs)
    return plot(out)

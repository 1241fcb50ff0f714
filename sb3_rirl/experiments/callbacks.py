"""Evaluations during training, as SB3 callbacks: learning-curve points on the test seeds
(:class:`EvaluationCurveCallback`) and each mode's best model on validation episodes (:class:`BestModelCallback`).

Both evaluate with :func:`sb3_rirl.experiments.evaluation.evaluate` inside a fork of the global random
streams, so training is bit-for-bit the same with and without them, and both are resumable
(``checkpoint_state`` / ``restore_checkpoint_state``, :mod:`sb3_rirl.experiments.checkpoints`).
"""

from __future__ import annotations

import csv
import json
import os
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

from sb3_rirl.experiments.evaluation import MODES, evaluate

#: columns of a learning-curve CSV (``curve.csv`` of a run): one row per evaluation point and mode
CURVE_FIELDS = (
    "timesteps",
    "mode",
    "n_episodes",
    "mean_return",
    "std_return",
    "full_scan_rate",
    "success_rate",
)


class EvaluationCurveCallback(BaseCallback):
    """Evaluates the model every ``eval_freq`` env steps (and at the end) on the same test seeds, for
    learning curves: one row per point and mode in ``rows`` (and appended to ``path`` when given).

    The evaluation leaves the global random streams as they were, so training is unchanged by it.

    :param env_id: test env id; ``env_kwargs`` as for training
    :param eval_freq: env steps between points (counted over all training envs)
    :param n_episodes: episodes per point and mode, seeds ``seed .. seed + n_episodes - 1``
    """

    def __init__(
        self,
        env_id: str,
        eval_freq: int,
        n_episodes: int = 20,
        seed: int = 10_000,
        modes: Sequence[str] = MODES,
        n_envs: int = 8,
        env_kwargs: dict[str, Any] | None = None,
        path: str | os.PathLike | None = None,
    ) -> None:
        super().__init__()
        if isinstance(eval_freq, bool) or not isinstance(eval_freq, int) or eval_freq < 1:
            raise ValueError(f"eval_freq must be a positive integer, got {eval_freq!r}")
        if isinstance(n_episodes, bool) or not isinstance(n_episodes, int) or n_episodes < 1:
            raise ValueError(f"n_episodes must be a positive integer, got {n_episodes!r}")
        self.env_id, self.eval_freq, self.n_episodes, self.seed = env_id, eval_freq, n_episodes, seed
        self.modes, self.n_envs, self.env_kwargs = tuple(modes), n_envs, env_kwargs
        self.path = None if path is None else Path(path)
        self.rows: list[dict[str, Any]] = []
        self._next = eval_freq

    def _evaluate(self) -> list[dict[str, Any]]:
        """One point: evaluate, keep and write its rows (one per mode), and return them."""
        from sb3_rirl.common.seeding import global_rng_preserved

        vec_normalize = self.model.get_vec_normalize_env()
        normalize = None if vec_normalize is None else vec_normalize.normalize_obs
        with global_rng_preserved():
            _, summaries = evaluate(
                self.model, self.env_id, self.n_episodes, self.seed, self.modes, self.n_envs,
                self.env_kwargs, normalize, with_expert=False,
            )  # fmt: skip
        rows = [
            {
                "timesteps": int(self.num_timesteps),
                "mode": mode,
                **{k: summaries[mode][k] for k in CURVE_FIELDS[2:]},
            }
            for mode in self.modes
        ]
        self.rows.extend(rows)
        if self.path is not None:
            new = not self.path.is_file()
            with open(self.path, "a", newline="") as f:
                writer = csv.DictWriter(f, fieldnames=list(CURVE_FIELDS))
                if new:
                    writer.writeheader()
                writer.writerows(rows)
        return rows

    def checkpoint_state(self) -> dict[str, Any]:
        """What a resumed run needs (:class:`~sb3_rirl.experiments.checkpoints.ResumableCheckpoint`): the points so
        far, the next one, and the size of ``path`` (rows written after the checkpoint are cut on resume)."""
        size = self.path.stat().st_size if self.path is not None and self.path.is_file() else None
        return {"rows": [dict(r) for r in self.rows], "next": self._next, "size": size}

    def restore_checkpoint_state(self, state: dict[str, Any]) -> None:
        self.rows = [dict(r) for r in state["rows"]]
        self._next = int(state["next"])
        if self.path is not None and self.path.is_file():
            if state["size"] is None:
                self.path.unlink()
            elif self.path.stat().st_size > state["size"]:
                os.truncate(self.path, state["size"])

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._evaluate()
            while self._next <= self.num_timesteps:
                self._next += self.eval_freq
        return True

    def _on_training_end(self) -> None:
        if not self.rows or self.rows[-1]["timesteps"] < self.num_timesteps:
            self._evaluate()


#: first seed of the validation episodes on which ``rirl compare --best-episodes`` picks its best models,
#: far from the test episodes (``--eval-seed``, 10,000 by default) and from the training envs' seeds
VALIDATION_SEED = 1_000_000
BEST_FILE = "best.json"


def selection_score(row: dict[str, Any]) -> list[float]:
    """How a best model is picked at a curve point: its full-scan (success) rate, ties broken by mean return."""
    return [float(row["full_scan_rate"]), float(row["mean_return"])]


def read_best(folder: str | os.PathLike) -> dict[str, dict[str, Any]]:
    """``{mode: {"timesteps", "score", "dir"}}`` of the best models a :class:`BestModelCallback` kept in
    ``folder`` (``{}`` if none)."""
    path = Path(folder) / BEST_FILE
    return json.loads(path.read_text()) if path.is_file() else {}


class BestModelCallback(EvaluationCurveCallback):
    """Keeps, per mode, the best model seen at the curve points, picked on validation episodes (seeds
    ``seed .. seed + n_episodes - 1``: keep them apart from the test seeds) by :func:`selection_score`.

    SB3's ``EvalCallback(best_model_save_path=...)`` does this for one mode, on episodes that change from one
    evaluation to the next, by mean return; here every point faces the same episodes, each mode keeps its
    own best, and the files survive a resume. The points go to ``folder/validation_curve.csv``; each best
    is ``folder/<mode>_<timesteps>/model.zip`` (with ``vecnormalize.pkl`` when the run normalises) and
    ``folder/best.json`` names the current ones. A later point replaces a best only if it scores higher.
    """

    def __init__(
        self,
        env_id: str,
        eval_freq: int,
        n_episodes: int,
        folder: str | os.PathLike,
        seed: int = VALIDATION_SEED,
        modes: Sequence[str] = MODES,
        n_envs: int = 8,
        env_kwargs: dict[str, Any] | None = None,
    ) -> None:
        self.folder = Path(folder)
        super().__init__(
            env_id, eval_freq, n_episodes, seed, modes, n_envs, env_kwargs, self.folder / "validation_curve.csv"
        )  # fmt: skip
        self.best: dict[str, dict[str, Any]] = {}
        self._checkpointed: dict[str, dict[str, Any]] = {}  # the bests the latest checkpoint names

    def _on_training_start(self) -> None:
        self.folder.mkdir(parents=True, exist_ok=True)

    def _evaluate(self) -> list[dict[str, Any]]:
        rows = super()._evaluate()
        for row in rows:
            mode, score = row["mode"], selection_score(row)
            if mode in self.best and score <= self.best[mode]["score"]:
                continue
            name = f"{mode}_{row['timesteps']}"
            (self.folder / name).mkdir(parents=True, exist_ok=True)
            self.model.save(self.folder / name / "model.zip")
            vec_normalize = self.model.get_vec_normalize_env()
            if vec_normalize is not None:
                vec_normalize.save(str(self.folder / name / "vecnormalize.pkl"))
            self.best[mode] = {"timesteps": int(row["timesteps"]), "score": score, "dir": name}
            self._write()
        self._prune()
        return rows

    def _write(self) -> None:
        tmp = self.folder / (BEST_FILE + ".tmp")
        tmp.write_text(json.dumps(self.best, indent=2) + "\n")
        os.replace(tmp, self.folder / BEST_FILE)

    def _prune(self) -> None:
        """Remove the saved models that neither the current bests nor the latest checkpoint's name."""
        keep = {b["dir"] for b in (*self.best.values(), *self._checkpointed.values())}
        for path in self.folder.iterdir():
            mode, _, steps = path.name.rpartition("_")
            if path.is_dir() and mode in MODES and steps.isdigit() and path.name not in keep:
                shutil.rmtree(path)

    def checkpoint_state(self) -> dict[str, Any]:
        self._checkpointed = {m: dict(b) for m, b in self.best.items()}
        return {**super().checkpoint_state(), "best": {m: dict(b) for m, b in self.best.items()}}

    def restore_checkpoint_state(self, state: dict[str, Any]) -> None:
        super().restore_checkpoint_state(state)
        self.best = {m: dict(b) for m, b in state["best"].items()}
        self._checkpointed = {m: dict(b) for m, b in self.best.items()}
        self.folder.mkdir(parents=True, exist_ok=True)
        self._write()
        self._prune()  # the bests saved after the checkpoint: that training is redone

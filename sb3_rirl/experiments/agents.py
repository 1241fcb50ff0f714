"""Trained agents in rl-zoo3's ``rl-trained-agents`` layout, each with the record of how it was made.

Layout of the agents folder (``trained-agents/`` at the repository root)::

    trained-agents/<algo>/<env_id>_1/<env_id>.zip        the model, as saved by Stable-Baselines3
    trained-agents/<algo>/<env_id>_1/<env_id>/config.yml the hyperparameters (rl-zoo3), args.yml,
                                                         vecnormalize.pkl if the run normalised
    trained-agents/<algo>/<env_id>_1/provenance.json     commit, command, seed, steps, wall time, the
                                                         run's test summary and its first test episodes

so ``rirl enjoy --algo rirl --env RFIDStoreSmall-v0`` (``-f trained-agents`` by default when that folder is
here) and ``python -m sb3_rirl.enjoy -f trained-agents ...`` load them as rl-zoo3 loads its own. An agent is
packed from a finished ``rirl compare`` run (``rirl agents pack RUN``): its first ``n_envs`` test episodes
of each mode are stored with it, and :func:`check` replays exactly those episodes (same seeds, same batch
of envs, same random streams) and compares them: same seed, same numbers.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sb3_rirl.experiments import evaluation

#: the default agents folder (rl-zoo3 calls its own ``rl-trained-agents``)
AGENTS_DIR = "trained-agents"
PROVENANCE = "provenance.json"
#: keys every provenance record has
PROVENANCE_KEYS = (
    "algo",
    "env_id",
    "seed",
    "timesteps",
    "wall_time_s",
    "commit",
    "command",
    "evaluation",
    "check",
)
#: episode fields compared by :func:`check`
CHECKED_FIELDS = ("seed", "steps", "episode_return", "finished", "unscanned_pct")


@dataclass(frozen=True)
class Agent:
    """One shipped agent: ``folder`` is ``<root>/<algo>/<env_id>_1``."""

    algo: str
    env_id: str
    folder: Path

    @property
    def model(self) -> Path:
        return self.folder / f"{self.env_id}.zip"

    @property
    def provenance(self) -> dict[str, Any]:
        path = self.folder / PROVENANCE
        if not path.is_file():
            raise FileNotFoundError(f"{self.folder} has no {PROVENANCE}: every shipped agent needs one")
        return json.loads(path.read_text())


def source_commit(path: str | os.PathLike | None = None) -> str | None:
    """The git commit of the checkout holding ``path`` (default: this package), ``+dirty`` if it has
    uncommitted changes to tracked files; ``None`` outside a git checkout."""
    where = Path(path) if path is not None else Path(__file__).resolve().parent

    def git(*args: str) -> str:
        return subprocess.run(
            ["git", "-C", str(where), *args], capture_output=True, text=True, check=True, timeout=30
        ).stdout.strip()

    try:
        commit = git("rev-parse", "HEAD")
        dirty = bool(git("status", "--porcelain", "--untracked-files=no"))
    except (OSError, subprocess.SubprocessError):
        return None
    return commit + ("+dirty" if dirty else "")


def find_agents(root: str | os.PathLike = AGENTS_DIR, env_id: str | None = None) -> list[Agent]:
    """The agents under ``root`` (optionally only those of ``env_id``), in the order of ``ALGOS``."""
    from sb3_rirl.algos import ALGOS

    root = Path(root)
    found = []
    for algo in ALGOS:
        for folder in sorted((root / algo).glob("*_1")):
            name = folder.name[: -len("_1")]
            if (env_id is None or name == env_id) and (folder / f"{name}.zip").is_file():
                found.append(Agent(algo, name, folder))
    return found


def _episode_rows(path: Path) -> list[dict[str, Any]]:
    return [evaluation.EpisodeMetrics.from_row(r).row() for r in evaluation.read_episodes_csv(path)]


def _check_rows(rows: Sequence[dict[str, Any]], mode: str, n: int) -> list[dict[str, Any]]:
    mine = sorted((r for r in rows if r["mode"] == mode), key=lambda r: int(r["episode"]))[:n]
    return [{k: r[k] for k in CHECKED_FIELDS} for r in mine]


def _write_model(source: Path, target: Path) -> None:
    """Copy an SB3 zip, deflated (SB3 stores its members uncompressed; it loads either)."""
    with (
        zipfile.ZipFile(source) as src,
        zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED, compresslevel=9) as dst,
    ):
        for item in src.infolist():
            dst.writestr(item.filename, src.read(item.filename))


def pack(
    run: str | os.PathLike,
    root: str | os.PathLike = AGENTS_DIR,
    command: str | None = None,
    commit: str | None = None,
    note: str | None = None,
    overwrite: bool = False,
) -> Agent:
    """Copy a finished ``rirl compare`` run (``OUT/runs/<algo>/seed_<s>``) into ``root`` as an agent.

    ``command`` and ``commit`` default to those the run recorded (``OUT/compare.json``, ``trained.json``);
    a run that recorded neither must be given both. ``note`` is kept in the provenance (e.g. how an older model was converted).
    """
    run = Path(run)
    trained_path, summary_path = run / "trained.json", run / "summary.json"
    if not summary_path.is_file() or not (run / "done.json").is_file():
        raise FileNotFoundError(f"{run} is not a finished `rirl compare` run (no done.json / summary.json)")
    trained = json.loads(trained_path.read_text()) if trained_path.is_file() else {}
    summary = json.loads(summary_path.read_text())
    spec = summary["spec"]
    algo, env_id, seed = spec["algo"], spec["env_id"], int(spec["seed"])
    settings = run.parent.parent.parent / "compare.json"  # OUT/compare.json: the comparison's command
    command = command or (json.loads(settings.read_text()).get("command") if settings.is_file() else None)
    commit = commit or trained.get("commit")
    if not command or not commit:
        raise ValueError(f"{run} does not record its command and commit: pass command= and commit=")
    model = evaluation.find_model(run / "zoo", env_id)
    episodes = _episode_rows(run / "eval_episodes.csv")
    n_check = min(int(spec["n_eval_envs"]), int(spec["eval_episodes"]))
    folder = Path(root) / algo / f"{env_id}_1"
    if folder.exists():
        if not overwrite:
            raise FileExistsError(f"{folder} exists: pass overwrite=True (--overwrite) to replace it")
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    _write_model(model, folder / f"{env_id}.zip")
    stats = model.parent / env_id
    if stats.is_dir():
        shutil.copytree(stats, folder / env_id, ignore=shutil.ignore_patterns("*.zip", "checkpoint*"))
    provenance = {
        "algo": algo,
        "env_id": env_id,
        "seed": seed,
        "timesteps": int(summary["timesteps"]),
        "wall_time_s": float(summary["wall_time_s"]),
        "commit": commit,
        "command": command,
        "hyperparams": spec.get("params", {}),
        "evaluation": {
            "episodes": int(spec["eval_episodes"]),
            "eval_seed": int(spec["eval_seed"]),
            "n_envs": int(spec["n_eval_envs"]),
            "env_kwargs": spec.get("env_kwargs", {}),
            "summary": summary["summary"],
        },
        "check": {mode: _check_rows(episodes, mode, n_check) for mode in summary["summary"]},
        "packed_at": source_commit(),
    }
    if note:
        provenance["note"] = note
    (folder / PROVENANCE).write_text(json.dumps(provenance, indent=2, default=_plain) + "\n")
    return Agent(algo, env_id, folder)


def _plain(value: Any) -> Any:
    if hasattr(value, "item"):
        return value.item()
    raise TypeError(f"not JSON serialisable: {value!r}")


def _same(a: Any, b: Any, rtol: float) -> bool:
    if isinstance(a, bool) or isinstance(b, bool) or isinstance(a, str) or isinstance(b, str):
        return str(a) == str(b)
    a, b = float(a), float(b)
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return math.isclose(a, b, rel_tol=rtol, abs_tol=rtol)


def check(agent: Agent, rtol: float = 1e-4) -> list[str]:
    """Replay the agent's stored test episodes and return the differences (empty: it reproduces)."""
    record = agent.provenance
    missing = [k for k in PROVENANCE_KEYS if k not in record]
    if missing:
        return [f"{agent.folder / PROVENANCE} lacks {', '.join(missing)}"]
    model, normalize = evaluation.load_model(agent.folder, agent.env_id, agent.algo)
    ev = record["evaluation"]
    problems = []
    for mode, expected in record["check"].items():
        got = evaluation.evaluate_model(
            model,
            agent.env_id,
            len(expected),
            ev["eval_seed"],
            mode == "deterministic",
            ev["n_envs"],
            ev.get("env_kwargs") or None,
            normalize,
        )
        for want, have in zip(expected, (e.row() for e in got), strict=True):
            for key in CHECKED_FIELDS:
                if not _same(want[key], have[key], rtol):
                    problems.append(
                        f"{agent.algo}/{agent.env_id} {mode} episode seed {want['seed']}: {key} "
                        f"{have[key]!r}, provenance says {want[key]!r}"
                    )
    return problems


def total_size(root: str | os.PathLike = AGENTS_DIR) -> int:
    """Bytes of every file under ``root``."""
    return sum(p.stat().st_size for p in Path(root).rglob("*") if p.is_file())


def _score(summary: dict[str, float]) -> str:
    """Full-scan % on the store; the mean test return elsewhere."""
    if not math.isnan(summary.get("worst_unscanned_pct", math.nan)):
        return f"full-scan {100 * summary['full_scan_rate']:.0f}%"
    return f"return {summary['mean_return']:.1f}"


def build_parser(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """``rirl agents {list,pack,check}``."""
    sub = parser.add_subparsers(dest="agents_command", required=True)
    ls = sub.add_parser("list", help="the shipped agents and their recorded test summary")
    ls.add_argument("--root", default=AGENTS_DIR)
    pk = sub.add_parser(
        "pack", help="add a finished `rirl compare` run (OUT/runs/<algo>/seed_<s>) as an agent"
    )
    pk.add_argument("run")
    pk.add_argument("--root", default=AGENTS_DIR)
    pk.add_argument(
        "--command",
        dest="train_command",
        default=None,
        help="the command that trained it (default: the run's record)",
    )
    pk.add_argument("--commit", default=None, help="the commit it was trained at (default: the run's record)")
    pk.add_argument("--note", default=None)
    pk.add_argument("--overwrite", action="store_true", help="replace an agent already there")
    ck = sub.add_parser("check", help="replay every agent's recorded test episodes (same seed, same numbers)")
    ck.add_argument("--root", default=AGENTS_DIR)
    ck.add_argument("--env", default=None)
    return parser


def run(args: argparse.Namespace) -> int:
    """``rirl agents`` on parsed arguments."""
    from sb3_rirl.experiments import zoo

    zoo.register()
    if args.agents_command == "pack":
        agent = pack(args.run, args.root, args.train_command, args.commit, args.note, args.overwrite)
        print(f"packed {agent.folder} ({total_size(args.root) / 2**20:.1f} MiB under {args.root})")
        return 0
    found = find_agents(args.root, getattr(args, "env", None))
    if not found:
        raise FileNotFoundError(f"no trained agents under {args.root}")
    failed = 0
    for agent in found:
        record = agent.provenance
        if args.agents_command == "list":
            scores = ", ".join(f"{mode} {_score(s)}" for mode, s in record["evaluation"]["summary"].items())
            print(
                f"{agent.algo:11s} {agent.env_id:20s} seed {record['seed']} {record['timesteps']:>9,} steps  {scores}"
            )
            continue
        problems = check(agent)
        failed += bool(problems)
        print(f"{'ok  ' if not problems else 'FAIL'} {agent.algo}/{agent.env_id}")
        for problem in problems:
            print(f"     {problem}")
    return 1 if failed else 0

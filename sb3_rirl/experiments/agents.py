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
of each mode are stored with it, and :func:`check_episodes` replays exactly those episodes (same seeds, same
batch of envs, same random streams) and compares them: same seed, same numbers.

That replay is exact only on the CPU type that recorded it (``check_platform``): torch's float results differ
between CPU kernels, and over hundreds of steps those differences flip actions. The *probe* holds on any
machine: the observations and actions of the first :data:`PROBE_STEPS` steps of one test episode, with the
network's values, log-probabilities and entropies on them; :func:`check_probe` feeds the stored inputs
through the loaded model (and its observation normaliser) and compares the outputs within a tolerance far
above CPU rounding. :func:`check` does both where the platform matches, the probe alone elsewhere.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import subprocess
import zipfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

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
    "check_platform",
    "probe",
)
#: episode fields compared by :func:`check_episodes`
CHECKED_FIELDS = ("seed", "steps", "episode_return", "finished", "unscanned_pct")
#: steps of one test episode kept as the network probe
PROBE_STEPS = 16
#: the network outputs the probe compares
PROBE_OUTPUTS = ("values", "log_prob", "entropy")
#: relative and absolute tolerance of the probe (CPU kernels differ by ~1e-6)
PROBE_TOL = 1e-3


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
        "check_platform": current_platform(),
        "packed_at": source_commit(),
    }
    if note:
        provenance["note"] = note
    agent = Agent(algo, env_id, folder)
    provenance["probe"] = record_probe(agent, provenance)
    _write_provenance(agent, provenance)
    return agent


def _write_provenance(agent: Agent, record: dict[str, Any]) -> None:
    (agent.folder / PROVENANCE).write_text(json.dumps(record, indent=2, default=_plain) + "\n")


def current_platform() -> dict[str, str]:
    """What decides torch's float results on this machine: its version, CPU kernel set and architecture."""
    import torch

    return {
        "torch": torch.__version__,
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "machine": platform.machine(),
    }


def replays_here(record: dict[str, Any]) -> str | None:
    """None if the check episodes of ``record`` (a provenance) were recorded on this platform, else why not."""
    here, there = current_platform(), record.get("check_platform")
    if there == here:
        return None
    return (
        f"the check episodes were recorded on {there}, this machine is {here}: the exact replay holds only "
        "on the platform that recorded it (the network probe is checked everywhere)"
    )


def _network_outputs(
    model: Any, observations: np.ndarray, actions: np.ndarray, normalize: Callable[[Any], Any] | None
) -> dict[str, list[float]]:
    """The policy's values, log-probabilities of ``actions`` and entropies along one episode's first steps
    (a recurrent policy from zero LSTM states, an episode start at step 0)."""
    import torch
    from gymnasium import spaces
    from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
    from sb3_contrib.common.recurrent.type_aliases import RNNStates

    policy = model.policy
    obs = normalize(observations) if normalize is not None else observations
    obs_t, _ = policy.obs_to_tensor(np.asarray(obs, dtype=np.float32))
    act_t = torch.as_tensor(actions, device=policy.device)
    if isinstance(model.action_space, spaces.Discrete):
        act_t = act_t.long().flatten()
    with torch.no_grad():
        if isinstance(policy, RecurrentActorCriticPolicy):
            layers, _, size = policy.lstm_hidden_state_shape
            zero = torch.zeros(layers, 1, size, device=policy.device)
            states = RNNStates((zero, zero), (zero, zero))
            starts = torch.zeros(len(observations), device=policy.device)
            starts[0] = 1.0
            values, log_prob, entropy = policy.evaluate_actions(obs_t, act_t, states, starts)
        else:
            values, log_prob, entropy = policy.evaluate_actions(obs_t, act_t)
    outputs = {"values": values, "log_prob": log_prob, "entropy": entropy}
    return {k: v.flatten().tolist() for k, v in outputs.items() if v is not None}


def record_probe(agent: Agent, record: dict[str, Any], steps: int = PROBE_STEPS) -> dict[str, Any]:
    """The probe of ``agent``: the first ``steps`` steps of its first deterministic test episode (seed
    ``record["evaluation"]["eval_seed"]``, one env), and the network's outputs on them."""
    import gymnasium as gym

    model, normalize = evaluation.load_model(agent.folder, agent.env_id, agent.algo)
    ev = record["evaluation"]
    env = gym.make(agent.env_id, **(ev.get("env_kwargs") or {}))
    obs, _ = env.reset(seed=int(ev["eval_seed"]))
    observations, actions, state, start = [], [], None, np.ones(1, dtype=bool)
    for _ in range(steps):
        batch = np.asarray(obs, dtype=np.float32)[None]
        action, state = model.predict(
            normalize(batch) if normalize is not None else batch, state, start, deterministic=True
        )
        observations.append(batch[0])
        actions.append(action[0])
        obs, _, terminated, truncated, _ = env.step(action[0])
        start[:] = False
        if terminated or truncated:
            break
    env.close()
    obs_arr, act_arr = np.stack(observations), np.stack(actions)
    return {
        "seed": int(ev["eval_seed"]),
        "observations": obs_arr.tolist(),
        "actions": act_arr.tolist(),
        **_network_outputs(model, obs_arr, act_arr, normalize),
    }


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


def _missing(agent: Agent, record: dict[str, Any], keys: Sequence[str] = PROVENANCE_KEYS) -> list[str]:
    missing = [k for k in keys if k not in record]
    return [f"{agent.folder / PROVENANCE} lacks {', '.join(missing)}"] if missing else []


Loaded = tuple[Any, Any]  # (model, observation normaliser or None): evaluation.load_model's result


def _load(agent: Agent, loaded: Loaded | None) -> Loaded:
    return evaluation.load_model(agent.folder, agent.env_id, agent.algo) if loaded is None else loaded


def check_probe(agent: Agent, tol: float = PROBE_TOL, loaded: Loaded | None = None) -> list[str]:
    """Feed the probe's stored inputs through the agent's network; the outputs that differ (any platform).
    ``loaded``: the agent's model already loaded (:func:`evaluation.load_model`)."""
    record = agent.provenance
    missing = _missing(agent, record, ("probe",))
    if missing:
        return missing
    probe = record["probe"]
    model, normalize = _load(agent, loaded)
    got = _network_outputs(
        model, np.asarray(probe["observations"], dtype=np.float32), np.asarray(probe["actions"]), normalize
    )
    problems = []
    for key in (k for k in PROBE_OUTPUTS if k in probe):
        want, have = np.asarray(probe[key]), np.asarray(got.get(key, []))
        if want.shape != have.shape:
            problems.append(
                f"{agent.algo}/{agent.env_id} probe {key}: shape {have.shape}, provenance says {want.shape}"
            )
        elif not np.allclose(have, want, rtol=tol, atol=tol):
            worst = int(np.argmax(np.abs(have - want)))
            problems.append(
                f"{agent.algo}/{agent.env_id} probe {key}: step {worst} gives {have[worst]}, provenance says {want[worst]}"
            )
    return problems


def check_episodes(agent: Agent, rtol: float = 1e-4, loaded: Loaded | None = None) -> list[str]:
    """Replay the agent's stored test episodes and return the differences (empty: it reproduces; exact only on
    the platform that recorded them, :func:`replays_here`)."""
    record = agent.provenance
    missing = _missing(agent, record, ("evaluation", "check"))
    if missing:
        return missing
    model, normalize = _load(agent, loaded)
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


def check(agent: Agent) -> list[str]:
    """:func:`check_probe`, and :func:`check_episodes` where the platform recorded them; the differences."""
    record = agent.provenance
    missing = _missing(agent, record)
    if missing:
        return missing
    loaded = _load(agent, None)  # once for both checks
    problems = check_probe(agent, loaded=loaded)
    if replays_here(record) is None:
        problems += check_episodes(agent, loaded=loaded)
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
    ck = sub.add_parser(
        "check",
        help="check every agent's network probe, and replay its recorded test episodes where the platform "
        "recorded them (same seed, same numbers)",
    )
    pr = sub.add_parser(
        "probe",
        help="record every agent's network probe on this machine, and its check platform if it has none and "
        "its episodes replay exactly here",
    )
    for p in (ck, pr):
        p.add_argument("--root", default=AGENTS_DIR)
        p.add_argument("--env", default=None)
    return parser


def _probe(agent: Agent) -> str:
    """``rirl agents probe`` on one agent: what it recorded."""
    record = agent.provenance
    record["probe"] = record_probe(agent, record)
    said = f"probe of {len(record['probe']['actions'])} steps"
    if "check_platform" not in record:
        if check_episodes(agent):
            said += "; its episodes do not replay exactly here, so no check_platform was set"
        else:
            record["check_platform"] = current_platform()
            said += f"; its episodes replay exactly here: check_platform {record['check_platform']}"
    _write_provenance(agent, record)
    return said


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
        if args.agents_command == "probe":
            print(f"{agent.algo}/{agent.env_id}: {_probe(agent)}")
            continue
        record = agent.provenance
        if args.agents_command == "list":
            scores = ", ".join(f"{mode} {_score(s)}" for mode, s in record["evaluation"]["summary"].items())
            print(
                f"{agent.algo:11s} {agent.env_id:20s} seed {record['seed']} {record['timesteps']:>9,} steps  {scores}"
            )
            continue
        problems = check(agent)
        failed += bool(problems)
        scope = "" if replays_here(record) is None else " (probe only: episodes recorded on another platform)"
        print(f"{'ok  ' if not problems else 'FAIL'} {agent.algo}/{agent.env_id}{scope}")
        for problem in problems:
            print(f"     {problem}")
    return 1 if failed else 0

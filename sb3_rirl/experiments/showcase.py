"""``rirl demo`` (``make demo``): the shipped agents side by side on one environment, in a few minutes.

Evaluates every agent of ``env_id`` under ``trained-agents/`` (:mod:`sb3_rirl.experiments.agents`) on the
same test episodes as the comparisons (seeds ``eval_seed ..``), both modes, beside the expert, and writes
into ``OUT``: ``evaluation.csv`` (the rows of ``rirl compare``), ``demo.md`` (one compact table: method,
full-scan % stochastic / deterministic, median steps, efficiency vs the expert, and the training budget
each agent had), Fig 8 (``fig8_unscanned_cdf.png``) and one GIF each of RIRL and of the expert on the same
store layout. Training anything is ``make demo-train``'s job.
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sb3_rirl.experiments import agents, evaluation, report

DEMO_TABLE = "demo.md"


def _summary(rows: Sequence[dict[str, Any]], algo: str, mode: str) -> dict[str, float]:
    episodes = [
        evaluation.EpisodeMetrics.from_row(r) for r in rows if r["algo"] == algo and r["mode"] == mode
    ]
    return evaluation.summarize(episodes) if episodes else {}


def _pct(summary: dict[str, float], key: str) -> str:
    value = summary.get(key, math.nan)
    return "n/a" if math.isnan(value) else f"{100 * value:.0f}"


def _num(summary: dict[str, float], key: str, digits: int = 0) -> str:
    value = summary.get(key, math.nan)
    return "n/a" if math.isnan(value) else f"{value:.{digits}f}"


def compact_table(rows: Sequence[dict[str, Any]], shipped: Sequence[agents.Agent], env_id: str) -> str:
    """Markdown: one line per agent (and the expert), stochastic / deterministic side by side."""
    n = len({r["episode"] for r in rows if r["algo"] != "expert"})
    store = report.has_values(list(rows), "tags_total")
    rate, label = ("full_scan_rate", "full-scan %") if store else ("success_rate", "success %")
    lines = [
        f"# Shipped agents on {env_id}",
        "",
        f"{n} test episodes each (seeds as `rirl compare`), stochastic / deterministic actions; "
        "efficiency = expert steps / max(steps, expert steps), 0 if unfinished. "
        "The last column is the agent's own test at the end of its training (provenance.json), on more episodes.",
        "",
        f"| method | {label} S / D | median steps S / D | efficiency vs expert S / D | test return S / D | "
        f"trained steps (seed) | {label} S / D at training's end |",
        "|---|---|---|---|---|---|---|",
    ]
    for agent in shipped:
        s, d = (_summary(rows, agent.algo, m) for m in evaluation.MODES)
        record = agent.provenance
        ev = record["evaluation"]
        recorded = " / ".join(_pct(ev["summary"].get(m, {}), rate) for m in evaluation.MODES)
        lines.append(
            f"| {agent.algo} | {_pct(s, rate)} / {_pct(d, rate)} | {_num(s, 'median_steps')} / "
            f"{_num(d, 'median_steps')} | {_num(s, 'efficiency_vs_expert', 2)} / "
            f"{_num(d, 'efficiency_vs_expert', 2)} | {_num(s, 'mean_return', 1)} / {_num(d, 'mean_return', 1)} | "
            f"{record['timesteps']:,} ({record['seed']}) | {recorded} ({ev['episodes']} episodes) |"
        )
    e = _summary(rows, "expert", "expert")
    if e:
        lines.append(
            f"| expert | {_pct(e, rate)} | {_num(e, 'median_steps')} | 1.00 | "
            f"{_num(e, 'mean_return', 1)} | - | - |"
        )
    return "\n".join(lines) + "\n"


def demo(
    root: str | os.PathLike = agents.AGENTS_DIR,
    env_id: str = "RFIDStoreSmall-v0",
    out: str | os.PathLike = "runs/demo",
    episodes: int = 30,
    eval_seed: int = 10_000,
    n_envs: int = 8,
    gifs: bool = True,
    progress: bool = True,
) -> dict[str, Path]:
    """Evaluate the shipped agents of ``env_id`` and write the table, Fig 8 and GIFs; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sb3_rirl.experiments import zoo
    from sb3_rirl.experts import get_expert

    zoo.register()
    shipped = agents.find_agents(root, env_id)
    if not shipped:
        raise FileNotFoundError(
            f"no trained agents for {env_id} under {root} (rirl agents pack RUN adds one)"
        )
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    has_expert = get_expert(env_id) is not None
    expert = evaluation.evaluate_expert(env_id, episodes, eval_seed) if has_expert else []
    rows: list[dict[str, Any]] = []
    models = {}
    for agent in shipped:
        if progress:
            print(f"evaluating {agent.algo} ({agent.folder})", flush=True)
        model, normalize = evaluation.load_model(agent.folder, env_id, agent.algo)
        models[agent.algo] = (model, normalize)
        found, _ = evaluation.evaluate(
            model, env_id, episodes, eval_seed, n_envs=n_envs, normalize_obs=normalize, with_expert=False
        )
        if expert:
            found = evaluation.add_expert_reference(found, expert)
        rows.extend({"algo": agent.algo, "train_seed": agent.provenance["seed"], **e.row()} for e in found)
    rows.extend({"algo": "expert", "train_seed": -1, **e.row()} for e in expert)
    paths: dict[str, Path] = {"evaluation.csv": out / "evaluation.csv"}
    evaluation.write_episode_rows(paths["evaluation.csv"], rows, ("algo", "train_seed"))
    paths[DEMO_TABLE] = out / DEMO_TABLE
    paths[DEMO_TABLE].write_text(compact_table(rows, shipped, env_id))
    name, fig = report.cdf_figure(plt, out, rows, [a.algo for a in shipped], f"shipped agents, {env_id}")
    paths[name] = fig
    if gifs:
        shown = "rirl" if "rirl" in models else shipped[0].algo
        model, normalize = models[shown]
        frames, _ = evaluation.record_frames(model, env_id, eval_seed, normalize_obs=normalize)
        paths[f"{shown}.gif"] = evaluation.save_animation(frames, out / f"{shown}.gif", fps=15)
        if has_expert:
            frames, _ = evaluation.record_frames(None, env_id, eval_seed)
            paths["expert.gif"] = evaluation.save_animation(frames, out / "expert.gif", fps=15)
    return paths


def build_parser(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """``rirl demo`` arguments."""
    parser.add_argument("--root", default=agents.AGENTS_DIR, help="the agents folder (rl-zoo3 layout)")
    parser.add_argument("--env", default="RFIDStoreSmall-v0")
    parser.add_argument("--out", default="runs/demo")
    parser.add_argument("--episodes", type=int, default=30, help="test episodes per agent and mode")
    parser.add_argument("--eval-seed", type=int, default=10_000)
    parser.add_argument("--no-gif", action="store_true")
    return parser


def run(args: argparse.Namespace) -> int:
    """``rirl demo`` on parsed arguments: prints the table and the files written."""
    paths = demo(args.root, args.env, args.out, args.episodes, args.eval_seed, gifs=not args.no_gif)
    print(paths[DEMO_TABLE].read_text())
    for name, path in paths.items():
        print(f"{name}: {path}")
    return 0

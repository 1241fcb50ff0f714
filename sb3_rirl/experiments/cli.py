"""The ``rirl`` command line: demos, train, enjoy, evaluate, render, compare, plot, export, agents, demo.

``rirl demos|train|enjoy ...`` hand their arguments to ``python -m sb3_rirl.demos`` and rl-zoo3's
train/enjoy (``rirl train --help`` shows rl-zoo3's flags); the others are defined here.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path

from sb3_rirl.experiments.args import POSITIVE, SEED, add_env_kwargs, check_out_folder, int_at_least

DELEGATED = {
    "demos": "record demonstrations (python -m sb3_rirl.demos)",
    "train": "rl-zoo3 train with our algorithms, envs and YAML files (python -m sb3_rirl.train), "
    "plus --checkpoint-freq N and --resume [RUN]",
    "enjoy": "rl-zoo3 enjoy with our algorithms and envs (python -m sb3_rirl.enjoy)",
}


def one_line(err: BaseException) -> str:
    """An exception's message on one line: its first line, ``[...]`` marking what was cut. For the errors of
    the delegated rl-zoo3 commands, which come from SB3 and torch (a distribution error prints whole
    tensors)."""
    lines = [line.strip() for line in str(err).strip().splitlines() if line.strip()]
    return (lines[0] + (" [...]" if len(lines) > 1 else "")) if lines else type(err).__name__


def _delegate(command: str, argv: list[str]) -> int:
    if command == "demos":
        from sb3_rirl.experiments import demos_cli

        saved = sys.argv
        sys.argv = ["rirl demos", *argv]
        try:
            result = demos_cli.main(argv)
        finally:
            sys.argv = saved
        return int(result or 0)
    from sb3_rirl.experiments.zoo import run_zoo

    try:
        run_zoo(command, argv, prog=f"rirl {command}")
    except (ValueError, TypeError, KeyError, AssertionError, FileNotFoundError) as err:
        if os.environ.get("RIRL_TRACEBACK"):  # the full traceback, for debugging
            raise
        print(
            f"rirl {command}: error: {type(err).__name__}: {one_line(err)} (RIRL_TRACEBACK=1 shows where)",
            file=sys.stderr,
        )
        return 2
    return 0


def _modes(args: argparse.Namespace) -> tuple[str, ...]:
    return {
        "both": ("stochastic", "deterministic"),
        "stochastic": ("stochastic",),
        "deterministic": ("deterministic",),
    }[args.mode]


def _add_mode(parser: argparse.ArgumentParser, default: str) -> None:
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "--deterministic", dest="mode", action="store_const", const="deterministic", help="mean actions only"
    )
    group.add_argument(
        "--stochastic", dest="mode", action="store_const", const="stochastic", help="sampled actions only"
    )
    group.add_argument("--both", dest="mode", action="store_const", const="both", help="both, labelled")
    parser.set_defaults(mode=default)


def build_parser() -> argparse.ArgumentParser:
    from rl_zoo3.utils import StoreDict

    from sb3_rirl.experiments.zoo import CHECKPOINT_FREQ

    parser = argparse.ArgumentParser(
        prog="rirl",
        description="sb3-rirl experiments. Delegated: "
        + "; ".join(f"`rirl {k}`: {v}" for k, v in DELEGATED.items()),
    )
    sub = parser.add_subparsers(
        dest="command",
        required=True,
        metavar="{demos,train,enjoy,evaluate,render,compare,plot,export,agents,demo}",
    )
    for name, text in DELEGATED.items():
        sub.add_parser(name, help=text, add_help=False)

    ev = sub.add_parser("evaluate", help="store metrics of a model over test episodes (JSON + CSV)")
    ev.add_argument("model", help="a saved model .zip, an rl-zoo3 run folder, or 'expert'")
    ev.add_argument("--env", required=True, help="environment id")
    ev.add_argument("--algo", default=None, help="algorithm of the model (default: from an rl-zoo3 path)")
    ev.add_argument("--episodes", type=POSITIVE, default=200)
    ev.add_argument("--seed", type=SEED, default=0, help="episode i uses seed+i (model and expert alike)")
    ev.add_argument("--n-envs", type=POSITIVE, default=8, help="environments stepped side by side")
    ev.add_argument("--no-expert", action="store_true", help="skip the expert reference (no efficiency)")
    ev.add_argument("--out", default=None, help="folder for episodes.csv and summary.json")
    ev.add_argument("-P", "--progress", action="store_true")
    _add_mode(ev, "both")
    add_env_kwargs(ev)

    rd = sub.add_parser("render", help="one episode as a GIF (or MP4)")
    rd.add_argument(
        "model",
        help="a saved model .zip, an rl-zoo3 run folder, 'expert' (the env's privileged expert) or 'explorer' "
        "(the expert that acts on the robot's observations only)",
    )
    rd.add_argument("--env", required=True)
    rd.add_argument("--algo", default=None)
    rd.add_argument("--out", default="episode.gif", help=".gif (Pillow) or .mp4 (imageio-ffmpeg)")
    rd.add_argument("--seed", type=SEED, default=0)
    rd.add_argument("--fps", type=POSITIVE, default=30)
    rd.add_argument("--max-steps", type=POSITIVE, default=None)
    group = rd.add_mutually_exclusive_group()
    group.add_argument("--deterministic", dest="mode", action="store_const", const="deterministic")
    group.add_argument("--stochastic", dest="mode", action="store_const", const="stochastic")
    rd.set_defaults(mode="stochastic")
    add_env_kwargs(rd)

    cp = sub.add_parser("compare", help="train every (algo, seed) from the YAML files, test, draw Figs 6-8")
    cp.add_argument("--env", required=True)
    cp.add_argument("--algos", nargs="+", default=["ppo", "gail", "iadrl", "rirl"])
    cp.add_argument("--seeds", type=POSITIVE, default=3, help="number of seeds (0..n-1)")
    cp.add_argument(
        "--seed-list", type=SEED, nargs="+", default=None, help="explicit seeds (instead of --seeds)"
    )
    cp.add_argument(
        "--timesteps", type=POSITIVE, default=None, help="training budget of every run (default: the YAML's)"
    )
    cp.add_argument("--out", required=True)
    cp.add_argument(
        "--jobs",
        type=POSITIVE,
        default=None,
        help="parallel training processes (default: CPU cores); with --backend ray and no --address: "
        "the CPUs of the local Ray instance",
    )
    cp.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="where the runs train: local processes, or one Ray task per run (pip install 'sb3-rirl[ray]')",
    )
    cp.add_argument(
        "--address",
        default=None,
        help="Ray cluster to run on ('auto': the one `ray start` began here; default: a new local instance); "
        "OUT must be on storage every node sees",
    )
    cp.add_argument(
        "--ray-cpus", type=_ray_amount, default=None, help="CPUs each run asks Ray for (default 1)"
    )
    cp.add_argument(
        "--ray-gpus", type=_ray_amount, default=None, help="GPUs each run asks Ray for (default 0)"
    )
    cp.add_argument("--eval-episodes", type=POSITIVE, default=200)
    cp.add_argument("--eval-seed", type=SEED, default=10_000)
    cp.add_argument("--n-eval-envs", type=POSITIVE, default=8)
    cp.add_argument(
        "--eval-freq",
        type=int_at_least(0),
        default=0,
        help="learning curves: evaluate every N env steps during training (0: off); curves.csv, fig_curves.png",
    )
    cp.add_argument(
        "--curve-episodes", type=POSITIVE, default=20, help="test episodes per curve point and mode"
    )
    cp.add_argument(
        "--best-episodes",
        type=int_at_least(0),
        default=0,
        help="with --eval-freq: at each curve point keep each mode's best model so far, picked on N "
        "validation episodes (not the test ones), and test it too: evaluation_best.csv (0: off)",
    )
    cp.add_argument(
        "--checkpoint-freq",
        type=int_at_least(0),
        default=CHECKPOINT_FREQ,
        help="a resumable checkpoint of each training every N env steps (0: none); rerunning a killed "
        f"comparison continues its unfinished runs from them (default {CHECKPOINT_FREQ})",
    )
    cp.add_argument(
        "--retrain",
        action="store_true",
        help="delete and train again the runs of --out trained with other settings (without it they are "
        "refused, naming what changed)",
    )
    cp.add_argument(
        "--conf-dir", default=None, help="folder with <algo>.yml files (default: the packaged ones)"
    )
    cp.add_argument(
        "-params",
        "--hyperparams",
        nargs="+",
        action=StoreDict,
        default=None,
        help="overrides for every run, k:v",
    )
    cp.add_argument("-tb", "--tensorboard-log", default="", help="TensorBoard log folder")
    cp.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    add_env_kwargs(cp)
    _add_mode(cp, "both")

    pl = sub.add_parser("plot", help="redraw Figs 6-8 and the table from a comparison's CSVs")
    pl.add_argument("folder")

    from sb3_rirl.experiments import export

    export.build_parser(
        sub.add_parser("export", help="the deterministic recurrent actor as ONNX (onnxruntime)")
    )
    from sb3_rirl.experiments import agents, showcase

    agents.build_parser(sub.add_parser("agents", help="the trained agents: list, pack a run, check, probe"))
    showcase.build_parser(
        sub.add_parser("demo", help="the shipped agents side by side: table, Fig 8, GIFs (make demo)")
    )
    return parser


def _load(model: str, env_id: str, algo: str | None):
    from sb3_rirl.experiments import evaluation

    if model == "expert":
        return None, None
    return evaluation.load_model(model, env_id, algo)


def _evaluate(args: argparse.Namespace) -> int:
    from sb3_rirl.experiments import evaluation

    check_out_folder(None if args.out is None else os.path.join(args.out, "summary.json"))
    model, normalize = _load(args.model, args.env, args.algo)
    episodes, summaries = evaluation.evaluate(
        model,
        args.env,
        args.episodes,
        args.seed,
        modes=_modes(args),
        n_envs=args.n_envs,
        env_kwargs=args.env_kwargs,
        normalize_obs=normalize,
        with_expert=not args.no_expert,
        progress=args.progress,
    )
    meta = {
        "model": args.model,
        "env_id": args.env,
        "algo": args.algo,
        "seed": args.seed,
        "episodes": args.episodes,
    }
    for mode, summary in summaries.items():
        print(f"[{mode}] " + ", ".join(f"{k}={v:.4g}" for k, v in summary.items()))
    if args.out:
        csv_path, json_path = evaluation.write_results(args.out, episodes, summaries, meta)
        print(f"wrote {csv_path} and {json_path}")
    else:
        print(json.dumps(summaries, indent=2))
    return 0


def _render(args: argparse.Namespace) -> int:
    from sb3_rirl.experiments import evaluation

    if os.environ.get("SDL_VIDEODRIVER") == "dummy":  # highway-env's viewer draws nothing under it
        os.environ["SDL_VIDEODRIVER"] = "offscreen"
    check_out_folder(args.out)

    expert_name = {"expert": "scripted", "explorer": "explorer"}.get(args.model)
    model, normalize = (None, None) if expert_name else _load(args.model, args.env, args.algo)
    frames, metrics = evaluation.record_frames(
        model,
        args.env,
        args.seed,
        args.mode == "deterministic",
        args.max_steps,
        args.env_kwargs,
        normalize,
        expert_name=expert_name or "scripted",
    )
    path = evaluation.save_animation(frames, args.out, args.fps)
    print(
        f"wrote {path}: {len(frames)} frames, {metrics.steps} steps, return {metrics.episode_return:.2f}, unscanned {metrics.unscanned_pct:.1f}%"
    )
    return 0


def _ray_amount(text: str) -> float:
    """A Ray resource request: a number >= 0 (fractions allowed, e.g. 0.5 GPUs)."""
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not 0 <= value < float("inf"):
        raise argparse.ArgumentTypeError(f"must be a number >= 0, got {text!r}")
    return value


def _compare(args: argparse.Namespace) -> int:
    from sb3_rirl.experiments import compare, report

    if args.backend != "ray":
        ray_flags = {"--address": args.address, "--ray-cpus": args.ray_cpus, "--ray-gpus": args.ray_gpus}
        given = [flag for flag, value in ray_flags.items() if value is not None]
        if given:
            raise ValueError(f"{', '.join(given)} need(s) --backend ray")
    paths = compare.compare(
        args.env,
        args.algos,
        args.out,
        seeds=args.seed_list if args.seed_list else args.seeds,
        timesteps=args.timesteps,
        jobs=args.jobs,
        progress=not args.quiet,
        conf_dir=args.conf_dir,
        params=args.hyperparams,
        eval_episodes=args.eval_episodes,
        eval_seed=args.eval_seed,
        eval_modes=_modes(args),
        n_eval_envs=args.n_eval_envs,
        tensorboard_log=args.tensorboard_log,
        env_kwargs=args.env_kwargs,
        eval_freq=args.eval_freq,
        curve_episodes=args.curve_episodes,
        best_episodes=args.best_episodes,
        checkpoint_freq=args.checkpoint_freq,
        backend=args.backend,
        address=args.address,
        ray_cpus=1 if args.ray_cpus is None else args.ray_cpus,
        ray_gpus=0 if args.ray_gpus is None else args.ray_gpus,
        command=getattr(args, "invocation", None),
        retrain=args.retrain,
    )
    print(Path(paths[report.TABLE]).read_text())
    for name, path in paths.items():
        print(f"{name}: {path}")
    return 0


def _plot(args: argparse.Namespace) -> int:
    from sb3_rirl.experiments import report

    for name, path in report.plot(args.folder).items():
        print(f"{name}: {path}")
    return 0


def _export(args: argparse.Namespace) -> int:
    from sb3_rirl.experiments import export

    return export.run(args)


def _agents(args: argparse.Namespace) -> int:
    from sb3_rirl.experiments import agents

    return agents.run(args)


def _demo(args: argparse.Namespace) -> int:
    from sb3_rirl.experiments import showcase

    return showcase.run(args)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``rirl`` console script."""
    os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")  # highway-env draws nothing under "dummy"
    import torch

    torch.set_num_threads(int(os.environ.get("RIRL_NUM_THREADS", "1")))
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in DELEGATED:
        return _delegate(argv[0], argv[1:])
    args = build_parser().parse_args(argv)
    args.invocation = shlex.join(["rirl", *argv])
    try:
        commands = {
            "evaluate": _evaluate,
            "render": _render,
            "compare": _compare,
            "plot": _plot,
            "export": _export,
            "agents": _agents,
            "demo": _demo,
        }
        return commands[args.command](args)
    except (ValueError, FileNotFoundError, FileExistsError, ImportError) as err:
        print(f"rirl {args.command}: error: {err}", file=sys.stderr)  # ours: may list what it names
        return 2


if __name__ == "__main__":
    raise SystemExit(main())

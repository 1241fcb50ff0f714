"""Training speed of recurrent settings (``sequence_length``, smaller policies) against the packaged ones, paired.

Builds each algorithm from its packaged YAML entry (as ``train_speed.py --packaged`` does), once per
``--policies`` variant for the recurrent ones (``NAME=JSON``: the JSON merged into the entry's
``policy_kwargs``; ``packaged`` is always there), runs ``--warmup`` untimed rollouts, then ``--rounds``
rounds. In each round every (algorithm, policy, setting) trains one rollout+update in turn: the recurrent
ones once with sb3-contrib's sequences and once per ``--lengths`` value (``use_sequence_length`` between
rollouts). All in one process on one torch thread, so the load of other jobs falls on every setting alike;
the figures are medians over the rounds of env steps per CPU second (x base: over the same algorithm's
packaged policy with sb3-contrib's sequences; /IADRL: over iadrl), and of the CPU seconds in ``train()``.

    python benchmarks/paired_speed.py --env RFIDStoreMedium-v0 --n-envs-list 8 32 --lengths 64 32 16
    python benchmarks/paired_speed.py --n-envs-list 8 32 --lengths 32 \\
        --policies 'shared={"shared_lstm": true, "enable_critic_lstm": false}'
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import torch as th

sys.path.insert(0, str(Path(__file__).resolve().parent))
from train_speed import build_packaged_model, make_env  # noqa: E402

from sb3_rirl.networks.recurrent import use_sequence_length  # noqa: E402
from sb3_rirl.recurrent_ppo import RecurrentPPO  # noqa: E402

PACKAGED = "packaged"


def policy_variant(text: str) -> tuple[str, str]:
    """``NAME=JSON`` -> (name, json text), the JSON checked to be an object."""
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"a policy variant is NAME=JSON, got {text!r}")
    if name == PACKAGED:
        raise argparse.ArgumentTypeError(f"{PACKAGED!r} is the packaged policy; name the variant otherwise")
    try:
        parsed = json.loads(value)
    except json.JSONDecodeError as err:
        raise argparse.ArgumentTypeError(f"policy variant {name!r}: not JSON ({err})") from err
    if not isinstance(parsed, dict):
        raise argparse.ArgumentTypeError(f"policy variant {name!r}: JSON object expected, got {value!r}")
    return name, value


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="RFIDStoreMedium-v0")
    parser.add_argument("--n-envs-list", type=int, nargs="+", default=[8])
    parser.add_argument("--algos", nargs="+", default=["ppo_lstm", "rirl", "rirl_tuned", "iadrl"])
    parser.add_argument(
        "--lengths", type=int, nargs="*", default=[32], help="sequence_length values besides None"
    )
    parser.add_argument(
        "--policies",
        type=policy_variant,
        nargs="*",
        default=[],
        help="NAME=JSON policy variants of the recurrent algorithms (merged into their policy_kwargs)",
    )
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--warmup", type=int, default=1)
    parser.add_argument("--max-steps", type=int, default=None, help="episode limit override (more resets)")
    parser.add_argument("--demo-episodes", type=int, default=None, help="smoke tests only")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    names = [name for name, _ in args.policies]
    if len(set(names)) < len(names):
        parser.error(f"--policies: a variant name appears twice in {names}")
    # the fields train_speed.packaged_hyperparams reads
    args.n_steps = args.batch_size = args.n_epochs = args.discriminator_kwargs = None
    args.device = "cpu"
    return args


def timed_rollout(model: Any) -> tuple[float, float]:
    """CPU seconds of one rollout+update of ``model``, and of its ``train()`` within it."""
    train, spent = model.train, [0.0]

    def timed_train() -> None:
        start = time.process_time()
        train()
        spent[0] += time.process_time() - start

    model.train = timed_train
    start = time.process_time()
    model.learn(model.n_steps * model.n_envs, reset_num_timesteps=False)
    total = time.process_time() - start
    del model.train
    return total, spent[0]


def build_models(
    args: argparse.Namespace, n_envs: int
) -> dict[tuple[str, str], tuple[Any, list[int | None]]]:
    """(algorithm, policy) -> (model after its warm-up, its sequence_length settings)."""
    models: dict[tuple[str, str], tuple[Any, list[int | None]]] = {}
    for name in args.algos:
        for policy, policy_kwargs in [(PACKAGED, None), *args.policies]:  # the packaged policy first
            options = argparse.Namespace(**{**vars(args), "policy_kwargs": policy_kwargs})
            model = build_packaged_model(name, make_env(args.env, n_envs, args.seed, args.max_steps), options)
            recurrent = isinstance(model, RecurrentPPO)
            if recurrent:
                use_sequence_length(model, None)  # the option's buffer, before any data is in it
            model.learn(args.warmup * model.n_steps * n_envs)
            models[(name, policy)] = (model, [None, *args.lengths] if recurrent else [None])
            if not recurrent:
                break  # a memoryless model has no recurrent policy to vary
    return models


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    th.set_num_threads(1)
    print(f"{args.env}, n_envs {args.n_envs_list}, max_steps {args.max_steps}, {args.rounds} paired rounds")
    for name, value in args.policies:
        print(f"policy {name}: policy_kwargs | {value}")
    print(
        f"{'algorithm':12s} {'policy':10s} {'n_envs':>6s} {'seq len':>7s} {'CPU fps':>8s} {'x base':>6s} "
        f"{'/IADRL':>6s} {'train s':>7s}"
    )
    for n_envs in args.n_envs_list:
        models = build_models(args, n_envs)
        samples: dict[tuple[str, str, int | None], list[tuple[float, float]]] = {}
        for _ in range(args.rounds):
            for (name, policy), (model, settings) in models.items():
                for length in settings:
                    if isinstance(model, RecurrentPPO):
                        use_sequence_length(model, length)
                    samples.setdefault((name, policy, length), []).append(timed_rollout(model))

        steps = {key: model.n_steps * n_envs for key, (model, _) in models.items()}
        fps = {
            key: statistics.median(steps[key[:2]] / total for total, _ in runs)
            for key, runs in samples.items()
        }
        iadrl = fps.get(("iadrl", PACKAGED, None))
        for (name, policy, length), runs in samples.items():
            value = fps[(name, policy, length)]
            to_iadrl = f"{value / iadrl:6.2f}" if iadrl else f"{'-':>6s}"
            train = statistics.median(t for _, t in runs)
            print(
                f"{name:12s} {policy:10s} {n_envs:6d} {str(length):>7s} {value:8.1f} "
                f"{value / fps[(name, PACKAGED, None)]:6.2f} {to_iadrl} {train:7.2f}"
            )
        for model, _ in models.values():
            model.get_env().close()


if __name__ == "__main__":
    main()

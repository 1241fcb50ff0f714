"""Training speed with ``sequence_length`` (truncated BPTT) against sb3-contrib's sequences, paired.

Builds each algorithm once from its packaged YAML entry (as ``train_speed.py --packaged`` does), runs
``--warmup`` untimed rollouts, then ``--rounds`` rounds; in each round every (algorithm, setting) trains one
rollout+update in turn, the recurrent ones once with sb3-contrib's sequences and once per
``--lengths`` value (``use_sequence_length`` between rollouts). All in one process on one torch thread, so
the load of other jobs falls on every setting alike; the figures are medians over the rounds of env steps
per CPU second (x None: over the same algorithm with sb3-contrib's sequences; /IADRL: over iadrl), and of
the CPU seconds in ``train()``.

    python benchmarks/sequence_length.py --env RFIDStoreMedium-v0 --n-envs-list 8 32 --lengths 64 32 16
"""

from __future__ import annotations

import argparse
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


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="RFIDStoreMedium-v0")
    parser.add_argument("--n-envs-list", type=int, nargs="+", default=[8])
    parser.add_argument("--algos", nargs="+", default=["ppo_lstm", "rirl", "rirl_tuned", "iadrl"])
    parser.add_argument("--lengths", type=int, nargs="+", default=[32])
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--warmup", type=int, default=1)
    parser.add_argument("--max-steps", type=int, default=None, help="episode limit override (more resets)")
    parser.add_argument("--demo-episodes", type=int, default=None, help="smoke tests only")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    # the fields train_speed.packaged_hyperparams reads
    args.n_steps = args.batch_size = args.n_epochs = args.discriminator_kwargs = args.sequence_length = None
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


def main() -> None:
    args = parse_args()
    th.set_num_threads(1)
    print(f"{args.env}, n_envs {args.n_envs_list}, max_steps {args.max_steps}, {args.rounds} paired rounds")
    print(
        f"{'algorithm':12s} {'n_envs':>6s} {'seq len':>7s} {'CPU fps':>8s} {'x None':>6s} {'/IADRL':>6s} {'train s':>7s}"
    )
    for n_envs in args.n_envs_list:
        models = {}
        for name in args.algos:
            model = build_packaged_model(name, make_env(args.env, n_envs, args.seed, args.max_steps), args)
            settings = [None, *args.lengths] if isinstance(model, RecurrentPPO) else [None]
            if isinstance(model, RecurrentPPO):
                use_sequence_length(model, None)  # the option's buffer, before any data is in it
            model.learn(args.warmup * model.n_steps * n_envs)
            models[name] = (model, settings)
        samples: dict[tuple[str, int | None], list[tuple[float, float]]] = {}
        for _ in range(args.rounds):
            for name, (model, settings) in models.items():
                for length in settings:
                    if isinstance(model, RecurrentPPO):
                        use_sequence_length(model, length)
                    samples.setdefault((name, length), []).append(timed_rollout(model))

        steps = {name: model.n_steps * n_envs for name, (model, _) in models.items()}
        fps = {
            key: statistics.median(steps[key[0]] / total for total, _ in runs)
            for key, runs in samples.items()
        }
        iadrl = fps.get(("iadrl", None))
        for (name, length), runs in samples.items():
            value = fps[(name, length)]
            to_iadrl = f"{value / iadrl:6.2f}" if iadrl else f"{'-':>6s}"
            train = statistics.median(t for _, t in runs)
            print(
                f"{name:12s} {n_envs:6d} {str(length):>7s} {value:8.1f} {value / fps[(name, None)]:6.2f} "
                f"{to_iadrl} {train:7.2f}"
            )
        for model, _ in models.values():
            model.get_env().close()


if __name__ == "__main__":
    main()

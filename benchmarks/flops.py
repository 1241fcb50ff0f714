"""Arithmetic per env step of the packaged configurations: where a rollout+update spends its FLOPs.

Builds each algorithm from its packaged YAML entry (as ``train_speed.py --packaged`` does; the recurrent
ones once per ``--policies`` variant, as ``paired_speed.py`` does), runs ``--warmup`` untimed rollouts,
then counts the floating-point operations of one more rollout+update with ``torch.utils.flop_counter``,
split into its parts: the rollout (the policy's forward at every step), the discriminator (its updates
and the scoring of the buffer; ``collect_rollouts`` runs both after the rollout) and ``train()`` (PPO's
epochs, with rirl_tuned's BC updates). oneDNN is switched off while counting, so that the LSTMs run as
the matrix products the counter knows (the same arithmetic as the fused kernels that train with).

On one CPU core these parts are mostly matrix products, so the ratio of two configurations' FLOPs per
env step bounds the ratio of their speeds; compare with ``paired_speed.py``'s fps.

    python benchmarks/flops.py --env RFIDStoreMedium-v0 --algos rirl rirl_tuned ppo_lstm iadrl \\
        --policies 'shared64={"shared_lstm": true, "enable_critic_lstm": false, "lstm_hidden_size": 64}'
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import torch as th
from torch.utils.flop_counter import FlopCounterMode

sys.path.insert(0, str(Path(__file__).resolve().parent))
from paired_speed import PACKAGED, policy_variant  # noqa: E402
from train_speed import build_packaged_model, make_env  # noqa: E402

from sb3_rirl.networks.recurrent import use_padding_mask, use_sequence_length  # noqa: E402
from sb3_rirl.recurrent_ppo import RecurrentPPO  # noqa: E402

#: the parts of one rollout+update, and the methods whose FLOPs each part counts (the rollout is the rest)
PARTS = {"discriminator": ("train_discriminator", "score_rollout"), "train": ("train",)}


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="RFIDStoreMedium-v0")
    parser.add_argument("--n-envs", type=int, default=8)
    parser.add_argument("--algos", nargs="+", default=["ppo_lstm", "rirl", "rirl_tuned", "iadrl"])
    parser.add_argument("--policies", type=policy_variant, nargs="*", default=[], metavar="NAME=JSON")
    parser.add_argument("--sequence-length", type=int, default=None, help="of the recurrent models")
    parser.add_argument(
        "--padding-mask",
        action="store_true",
        help="use_padding_mask on the recurrent models (heads on real steps)",
    )
    parser.add_argument("--warmup", type=int, default=1, help="untimed rollouts before counting")
    parser.add_argument("--max-steps", type=int, default=None, help="episode limit override")
    parser.add_argument("--demo-episodes", type=int, default=None, help="demonstrations to record")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    # the options build_packaged_model reads and this script does not set
    args.n_steps = args.batch_size = args.n_epochs = args.discriminator_kwargs = None
    args.device = "cpu"
    return args


@contextmanager
def counted_parts(model: Any, totals: dict[str, int]) -> Iterator[None]:
    """Count the FLOPs of ``model``'s :data:`PARTS` methods into ``totals`` while the block runs."""
    originals: dict[str, Callable[..., Any]] = {}

    def counting(part: str, method: Callable[..., Any]) -> Callable[..., Any]:
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            with FlopCounterMode(display=False) as counter:
                result = method(*args, **kwargs)
            totals[part] = totals.get(part, 0) + counter.get_total_flops()
            return result

        return wrapper

    for part, names in PARTS.items():
        for name in names:
            if hasattr(model, name):
                originals[name] = getattr(model, name)
                setattr(model, name, counting(part, originals[name]))
    try:
        yield
    finally:
        for name in originals:
            delattr(model, name)  # the instance attribute goes; the class's method is back


def count_rollout(model: Any) -> dict[str, float]:
    """FLOPs per env step of one rollout+update of ``model``: total and per part."""
    totals: dict[str, int] = {}
    steps = model.n_steps * model.n_envs
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="TF32 acceleration on top of oneDNN")  # flags() sets it
        with th.backends.mkldnn.flags(enabled=False), counted_parts(model, totals):
            with FlopCounterMode(display=False) as counter:
                model.learn(steps, reset_num_timesteps=False)
    total = counter.get_total_flops()
    parts = {part: totals.get(part, 0) for part in PARTS}
    out = {"total": total / steps, "rollout": (total - sum(parts.values())) / steps}
    out.update({part: value / steps for part, value in parts.items()})
    return out


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    th.set_num_threads(1)
    print(
        f"{args.env}, n_envs {args.n_envs}, sequence_length {args.sequence_length}, "
        f"padding mask {args.padding_mask}; MFLOP per env step"
    )
    for name, value in args.policies:
        print(f"policy {name}: policy_kwargs | {value}")
    print(
        f"{'algorithm':12s} {'policy':10s} {'total':>8s} {'rollout':>8s} {'D':>8s} {'train':>8s} "
        f"{'x IADRL':>8s}"
    )
    rows: list[tuple[str, str, dict[str, float]]] = []
    for name in args.algos:
        for policy, policy_kwargs in [(PACKAGED, None), *args.policies]:
            options = argparse.Namespace(**{**vars(args), "policy_kwargs": policy_kwargs})
            env = make_env(args.env, args.n_envs, args.seed, args.max_steps)
            model = build_packaged_model(name, env, options)
            recurrent = isinstance(model, RecurrentPPO)
            if recurrent:
                use_sequence_length(model, args.sequence_length)
                if args.padding_mask:
                    use_padding_mask(model)
            model.learn(args.warmup * model.n_steps * model.n_envs)
            rows.append((name, policy, count_rollout(model)))
            env.close()
            if not recurrent:
                break  # a memoryless model has no recurrent policy to vary
    iadrl = next((flops["total"] for name, _, flops in rows if name == "iadrl"), None)
    for name, policy, flops in rows:
        ratio = f"{flops['total'] / iadrl:8.2f}" if iadrl else f"{'-':>8s}"
        print(
            f"{name:12s} {policy:10s} {flops['total'] / 1e6:8.2f} {flops['rollout'] / 1e6:8.2f} "
            f"{flops['discriminator'] / 1e6:8.2f} {flops['train'] / 1e6:8.2f} {ratio}"
        )


if __name__ == "__main__":
    main()

"""Where the recurrent discriminator's time goes, per rollout of a packaged adversarial config.

Builds the packaged entry (as ``benchmarks/train_speed.py --packaged``), trains ``--rollouts`` rollouts, keeps
a copy of the last rollout buffer as ``relabel_rollout`` saw it, and then times on that buffer (``--repeats``
calls each, after one untimed call): ``train_discriminator`` with the configured gradient penalty and with
none, and ``score_rollout``. Then a micro-benchmark of the penalty itself on random windows of D's size:
``nn.LSTM`` against a hand-written LSTM loop of the same weights (both double-backward through every step).

    python benchmarks/disc_cost.py --env RFIDStoreMedium-v0 --algo rirl --max-steps 540

Timings on a shared machine are noisy; the ratios are the figures to read.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import os
import sys
import time
import types
from collections.abc import Callable
from typing import Any

import torch as th
from torch import nn

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import train_speed  # noqa: E402  (a sibling script: its packaged-config builder)


def mean_ms(fn: Callable[[], Any], repeats: int) -> float:
    """Mean wall milliseconds of ``fn()`` over ``repeats`` calls, after one untimed call."""
    fn()
    start = time.perf_counter()
    for _ in range(repeats):
        fn()
    return 1000.0 * (time.perf_counter() - start) / repeats


def last_buffer(model: Any, rollouts: int) -> Any:
    """Train ``rollouts`` rollouts and return a copy of the last buffer as D saw it (before PPO reshaped it)."""
    saved: dict[str, Any] = {}
    relabel = model.relabel_rollout

    def keep(buffer: Any) -> None:
        saved["buffer"] = copy.deepcopy(buffer)
        relabel(buffer)

    model.relabel_rollout = keep
    model.learn(rollouts * model.n_steps * model.n_envs)
    model.relabel_rollout = relabel
    return saved["buffer"]


def manual_lstm(lstm: nn.LSTM, x: th.Tensor) -> th.Tensor:
    """One-layer LSTM over ``x`` ``(T, B, F)`` from a zero state, step by step (the same maths as ``nn.LSTM``)."""
    n_steps, batch, _ = x.shape
    hidden_size = lstm.hidden_size
    projected = (x @ lstm.weight_ih_l0.T + lstm.bias_ih_l0 + lstm.bias_hh_l0).view(n_steps, batch, -1)
    h, c = x.new_zeros(batch, hidden_size), x.new_zeros(batch, hidden_size)
    outputs = []
    for t in range(n_steps):
        i, f, g, o = (projected[t] + h @ lstm.weight_hh_l0.T).chunk(4, dim=1)
        c = th.sigmoid(f) * c + th.sigmoid(i) * th.tanh(g)
        h = th.sigmoid(o) * th.tanh(c)
        outputs.append(h)
    return th.stack(outputs)


def penalty_ms(n_windows: int, length: int, n_features: int, hidden: int, repeats: int) -> dict[str, float]:
    """The gradient penalty's forward + double backward on random windows, ``nn.LSTM`` vs the manual loop."""
    th.manual_seed(0)
    lstm = nn.LSTM(n_features, hidden)
    head = nn.Sequential(nn.Linear(hidden, 128), nn.ReLU(), nn.Linear(128, 128), nn.ReLU(), nn.Linear(128, 1))
    windows = th.randn(length, n_windows, n_features)

    def penalty(run: Callable[[th.Tensor], th.Tensor]) -> None:
        x = windows.clone().requires_grad_(True)
        (grad,) = th.autograd.grad(head(run(x)).sum(), x, create_graph=True)
        ((grad.norm(dim=-1) - 1.0) ** 2).mean().backward()

    return {
        "nn.LSTM": mean_ms(lambda: penalty(lambda x: lstm(x)[0]), repeats),
        "manual loop": mean_ms(lambda: penalty(lambda x: manual_lstm(lstm, x)), repeats),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="RFIDStoreMedium-v0")
    parser.add_argument("--algo", default="rirl", help="a packaged adversarial entry with the recurrent D")
    parser.add_argument("--n-envs", type=int, default=8)
    parser.add_argument("--max-steps", type=int, default=None, help="episode step limit (as train_speed)")
    parser.add_argument("--rollouts", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    th.set_num_threads(1)

    options = types.SimpleNamespace(
        env=args.env, seed=args.seed, device="cpu", n_steps=None, batch_size=None, n_epochs=None,
        demo_episodes=None, discriminator_kwargs=None,
    )  # fmt: skip
    env = train_speed.make_env(args.env, args.n_envs, args.seed, args.max_steps)
    model = train_speed.build_packaged_model(args.algo, env, options)
    buffer = last_buffer(model, args.rollouts)
    config = model._disc_config
    with_penalty = mean_ms(lambda: model.train_discriminator(buffer), args.repeats)
    model._disc_config = dataclasses.replace(config, gradient_penalty=0.0)
    without = mean_ms(lambda: model.train_discriminator(buffer), args.repeats)
    model._disc_config = config
    scoring = mean_ms(lambda: model.score_rollout(buffer), args.repeats)
    env.close()
    print(
        f"{args.algo} on {args.env}, {args.n_envs} envs, n_steps {model.n_steps}, D updates {config.n_updates}"
    )
    print(f"  train_discriminator, penalty {config.gradient_penalty}: {with_penalty:7.1f} ms per rollout")
    print(f"  train_discriminator, no penalty:   {without:7.1f} ms per rollout")
    print(f"  score_rollout:                     {scoring:7.1f} ms per rollout")
    disc = model.discriminator
    lstm = getattr(disc, "lstm", None)
    if isinstance(lstm, nn.LSTM):
        times = penalty_ms(int(config.batch_size), int(config.window_length), lstm.input_size, lstm.hidden_size,
                           args.repeats)  # fmt: skip
        shape = f"{config.batch_size} windows x {config.window_length} steps, LSTM {lstm.hidden_size}"
        print(f"  the penalty alone ({shape}): " + ", ".join(f"{k} {v:.1f} ms" for k, v in times.items()))


if __name__ == "__main__":
    main()

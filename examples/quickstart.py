"""Quickstart: RIRL on the small RFID store, then evaluate it against the scripted expert and render a GIF.

    python examples/quickstart.py                      # 300k steps (tens of minutes on 2 cores)
    python examples/quickstart.py --timesteps 512 --demo-episodes 2 --eval-episodes 2 --tiny   # smoke run

Hyperparameters are the packaged rl-zoo3 entry (sb3_rirl/hyperparams/rirl.yml); the same run from the
command line is ``rirl train --algo rirl --env RFIDStoreSmall-v0 -n 300000``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from sb3_rirl.envs import make_store_vec_env
from sb3_rirl.experiments import evaluation
from sb3_rirl.experiments.zoo import load_hyperparams, translate_adversarial
from sb3_rirl.rirl import RIRL

ENV_ID = "RFIDStoreSmall-v0"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--timesteps", type=int, default=300_000)
    parser.add_argument("--demo-episodes", type=int, default=50, help="scripted-expert demonstrations")
    parser.add_argument("--eval-episodes", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="runs/quickstart")
    parser.add_argument("--gif-steps", type=int, default=None, help="cap on the rendered episode's steps")
    parser.add_argument("--tiny", action="store_true", help="tiny networks and rollouts (smoke test)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    # The packaged YAML entry, minus what rl-zoo3 itself consumes (budget, env count, normalisation).
    hp = translate_adversarial("rirl", load_hyperparams("rirl", ENV_ID))
    n_envs, _, _ = hp.pop("n_envs"), hp.pop("n_timesteps"), hp.pop("normalize")
    hp["policy_kwargs"] = eval(hp["policy_kwargs"])  # an rl-zoo3 style string
    hp["n_demo_episodes"] = args.demo_episodes  # demonstrations=None: recorded from the scripted expert
    if args.tiny:
        n_envs = 2
        hp.update(
            n_steps=64, batch_size=64, n_epochs=1, policy_kwargs=dict(net_arch=[16], lstm_hidden_size=16)
        )
        hp["discriminator_kwargs"] = dict(net_arch=[16], lstm_hidden_size=16, window_length=16)

    env = make_store_vec_env(ENV_ID, n_envs=n_envs, seed=args.seed)
    model = RIRL(env=env, seed=args.seed, verbose=0, **hp)
    model.learn(args.timesteps, progress_bar=False)
    model.save(out / "rirl.zip")

    # Test episodes seed+i for the model and the expert alike, both action modes, labelled.
    episodes, summaries = evaluation.evaluate(model, ENV_ID, args.eval_episodes, seed=10_000)
    evaluation.write_results(out, episodes, summaries, {"env_id": ENV_ID, "timesteps": args.timesteps})
    for mode, s in summaries.items():
        print(
            f"{mode:>13}: full-scan {100 * s['full_scan_rate']:.0f}%, worst unscanned {s['worst_unscanned_pct']:.1f}%, "
            f"median steps {s['median_steps']:.0f}, efficiency vs expert {s['efficiency_vs_expert']:.2f}"
        )

    frames, metrics = evaluation.record_frames(model, ENV_ID, seed=10_000, max_steps=args.gif_steps)
    gif = evaluation.save_animation(frames, out / "episode.gif", fps=20)
    print(f"GIF: {gif} ({metrics.steps} steps, {metrics.unscanned_pct:.0f}% unscanned)")
    print(json.dumps({"model": str(out / "rirl.zip"), "summary": str(out / "summary.json")}))


if __name__ == "__main__":
    main()

"""Which observation blocks a trained store model's memoryless D keys on.

Loads an adversarial model with an MLP discriminator (IADRL, GAIL, or RIRL with ``discriminator_class="mlp"``),
records ``--episodes`` expert episodes (the registered scripted expert, seeds apart from the demonstrations'
and the test's) and as many episodes of the model itself (sampled actions), and prints:

- D's mean logit on each set and its accuracy (expert: logit > 0, policy: logit < 0, the mean of the two);
- per observation block (``env.unwrapped.obs_layout``) and for the action, the mean over all samples of
  ``sum_i |d logit / d x_i| * std(x_i)``: how far one standard deviation of that block moves D's logit;
- with ``--swap BLOCK``: D's verdict on the policy's samples with that block replaced by a random expert
  sample's: how much of D's separation that block carries alone (and the block's mean on each set).

    python benchmarks/disc_features.py MODEL.zip --algo iadrl --env RFIDStoreMedium-v0 \\
        --env-kwargs coverage_sectors:8 --episodes 3 --swap coverage
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np
import torch as th
from store_failures import replay_env

import sb3_rirl.experiments.zoo as zoo
from sb3_rirl.demos import record
from sb3_rirl.experiments.args import add_env_kwargs, int_at_least

#: expert episodes are recorded from these seeds on, policy episodes from POLICY_SEED on
EXPERT_SEED, POLICY_SEED = 123, 20_000


def observation_blocks(layout: Any) -> dict[str, slice]:
    """The store observation's blocks, by name (coverage only where the env has the sensor)."""
    blocks = {
        "lidar_distance": layout.lidar_distance,
        "lidar_class": layout.lidar_class,
        "rfid": slice(layout.rfid_new, layout.rfid_repeat + 1),
        "bump": slice(layout.bump, layout.bump + 1),
    }
    if layout.odometry_block is not None:
        blocks["odometry"] = layout.odometry_block
    if layout.coverage is not None:
        blocks["coverage"] = layout.coverage
    return blocks


def policy_samples(model: Any, env: Any, n_episodes: int) -> tuple[np.ndarray, np.ndarray]:
    """Observations and sampled actions of ``n_episodes`` episodes of ``model``."""
    obs_list, act_list = [], []
    for i in range(n_episodes):
        obs, _ = env.reset(seed=POLICY_SEED + i)
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=False)
            obs_list.append(obs)
            act_list.append(action)
            obs, _, terminated, truncated, _ = env.step(action)
            done = terminated or truncated
    return np.asarray(obs_list, np.float32), np.asarray(act_list, np.float32)


def logits(disc: Any, obs: np.ndarray, actions: np.ndarray, grad: bool = False) -> tuple[th.Tensor, ...]:
    """D's logits ``(n,)`` of single steps, with the input tensors (for their gradients)."""
    o, a = th.tensor(obs, requires_grad=grad), th.tensor(actions, requires_grad=grad)
    features = disc.features(o, a, (len(o),))
    return disc.window_logits(features[:, None, :])[:, 0], o, a


def saliency(disc: Any, obs: np.ndarray, actions: np.ndarray, blocks: dict[str, slice]) -> dict[str, float]:
    """Per block (and ``action``): the mean of ``sum_i |d logit / d x_i| * std(x_i)`` over the samples."""
    out, o, a = logits(disc, obs, actions, grad=True)
    out.sum().backward()
    assert o.grad is not None and a.grad is not None
    g_obs, g_act = np.abs(o.grad.numpy()) * obs.std(0), np.abs(a.grad.numpy()) * actions.std(0)
    result = {name: float(g_obs[:, s].sum(1).mean()) for name, s in blocks.items()}
    result["action"] = float(g_act.sum(1).mean())
    return result


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("model")
    parser.add_argument("--algo", default="iadrl")
    parser.add_argument("--env", default="RFIDStoreSmall-v0")
    parser.add_argument("--episodes", type=int_at_least(1), default=3, help="expert and policy episodes each")
    parser.add_argument("--swap", default=None, metavar="BLOCK", help="an observation block to swap in")
    add_env_kwargs(parser)
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    zoo.register_envs()
    model = zoo.get_algo(args.algo).load(args.model, device="cpu")
    disc = getattr(model, "discriminator", None)
    if disc is None or disc.is_recurrent:
        parser.error(f"{args.model}: needs a model with a memoryless (MLP) discriminator")
    kwargs = dict(args.env_kwargs or {})
    env = replay_env(parser, model, args.env, kwargs)
    blocks = observation_blocks(env.unwrapped.obs_layout)
    if args.swap is not None and args.swap not in blocks:
        parser.error(f"--swap: unknown block {args.swap!r}; this observation has {sorted(blocks)}")
    demos = record(args.env, expert="scripted", n_episodes=args.episodes, seed=EXPERT_SEED, env_kwargs=kwargs)
    e_obs, e_act = np.asarray(demos.observations, np.float32), np.asarray(demos.actions, np.float32)
    p_obs, p_act = policy_samples(model, env, args.episodes)
    with th.no_grad():
        le, lp = logits(disc, e_obs, e_act)[0].numpy(), logits(disc, p_obs, p_act)[0].numpy()
    accuracy = 0.5 * (float((le > 0).mean()) + float((lp < 0).mean()))
    print(f"{args.model}: {len(e_obs)} expert and {len(p_obs)} policy steps")
    print(f"  mean logit: expert {le.mean():.2f}, policy {lp.mean():.2f}; D's accuracy {accuracy:.3f}")
    sal = saliency(disc, np.concatenate([e_obs, p_obs]), np.concatenate([e_act, p_act]), blocks)
    print(
        "  |d logit / d x| * std(x), summed per block: " + ", ".join(f"{k} {v:.2f}" for k, v in sal.items())
    )
    if args.swap is not None:
        s = blocks[args.swap]
        swapped = p_obs.copy()
        swapped[:, s] = e_obs[np.random.default_rng(0).integers(0, len(e_obs), len(p_obs)), s]
        with th.no_grad():
            ls = logits(disc, swapped, p_act)[0].numpy()
        print(
            f"  policy steps with an expert step's {args.swap} block: mean logit {ls.mean():.2f} (was "
            f"{lp.mean():.2f}), called expert {(ls > 0).mean():.1%} (was {(lp > 0).mean():.1%})"
        )
        for who, block in (("expert", e_obs[:, s]), ("policy", p_obs[:, s])):
            print(f"  mean {args.swap} block, {who}: " + " ".join(f"{v:.2f}" for v in block.mean(0)))


if __name__ == "__main__":
    main()

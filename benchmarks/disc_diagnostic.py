"""Where does the discriminator's reward go wrong? A diagnostic on trained adversarial models.

For every trained run given (the ``runs/<algo>/seed_<s>`` folders of ``rirl compare``), it loads the model
with its D and VecNormalize statistics and scores two sets of held-out episodes with D:

- expert episodes recorded with the env's registered expert (seeds never used for the demonstrations);
- policy episodes of the trained model itself (sampled actions, so their returns vary).

It reports, binned by step-in-episode, D's accuracy (expert: D > 0.5, policy: D < 0.5), its mean logit
and the mean imitation reward ``r_im``; for a recurrent D under both contexts (``carried``: the state carried
from the episode's first step, as the policy's; ``window``: each step from its bounded window, as D is
trained). It also reports, over the policy episodes, the correlation of the episode's mean ``r_im`` with its
env return (does D still reward progress?), and the share of the compound reward that is the env's,
``E|mu r_env| / (E|mu r_env| + E|(1 - mu) r_im|)``, for the scale-consistent mix (raw env reward; what the
algorithms do now) and for the earlier mix of VecNormalize's normalised env reward with the raw ``r_im``.
For a recurrent D it also measures how far back D looks: each step's logit from a window of only the last
``k`` steps of its episode against its logit with the state carried from the episode's start (``memory``
rows: mean absolute difference and correlation, over the expert and policy episodes; a D that ignores
everything older than ``k`` steps gives 0 and 1).

    python benchmarks/disc_diagnostic.py --env CartPoleNoVel-v1 \\
        --runs rirl=runs/cp/runs/rirl iadrl=runs/cp/runs/iadrl --episodes 20 --out docs/results/diagnostic_cartpole

Writes ``diagnostic_bins.csv``, ``diagnostic_runs.csv``, ``diagnostic_memory.csv`` (recurrent D only),
``diagnostic.md`` and ``diagnostic.png`` in OUT.
"""

from __future__ import annotations

import argparse
import csv
import pickle
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import torch as th

from sb3_rirl.demos import Demonstrations, record
from sb3_rirl.experiments import evaluation, zoo
from sb3_rirl.gail_recurrent import CONTEXTS, imitation_reward
from sb3_rirl.networks.discriminator import RecurrentDiscriminator

MEMORY_WINDOWS = (1, 2, 4, 8, 16, 32)
EXPERT_SEED = 70_000  # held-out: demonstrations are recorded from seeds derived from the model's seed
POLICY_SEED = 80_000


class _NormalizedPolicy:
    """``predict`` of a trained model on raw observations, normalised as in training."""

    def __init__(self, model: Any, normalize: Any) -> None:
        self.model, self.normalize = model, normalize

    def predict(
        self, obs: Any, state: Any = None, episode_start: Any = None, deterministic: bool = False
    ) -> Any:
        obs = obs if self.normalize is None else self.normalize(obs)
        return self.model.predict(obs, state=state, episode_start=episode_start, deterministic=deterministic)


def _episodes(demos: Demonstrations, normalize: Any) -> list[dict[str, Any]]:
    out = []
    for e in range(demos.n_episodes):
        ep = demos.episode(e)
        obs = ep["observations"] if normalize is None else normalize(ep["observations"])
        out.append({"obs": obs, "actions": ep["actions"], "return": float(np.sum(ep["rewards"]))})
    return out


def _return_scale(run: Path, env_id: str) -> float:
    """``sqrt(var + eps)`` of VecNormalize's return statistics (1 without reward normalisation)."""
    for path in run.glob(f"zoo/**/{env_id}/vecnormalize.pkl"):
        with open(path, "rb") as f:
            vec = pickle.load(f)
        if vec.norm_reward:
            return float(np.sqrt(vec.ret_rms.var + vec.epsilon))
    return 1.0


def last_k_logits(model: Any, obs: Any, actions: np.ndarray, k: int) -> np.ndarray:
    """The recurrent D's logit of every step of one episode from a window of its last ``k`` steps only
    (from a zero state; fewer at the episode's start)."""
    disc = model.discriminator
    assert isinstance(disc, RecurrentDiscriminator), "only a recurrent D has a memory to measure"
    n = int(np.asarray(actions).shape[0])
    with th.no_grad():
        features = model._features(obs, np.asarray(actions), (n,))
        padded = th.cat([features.new_zeros(k - 1, features.shape[1]), features])[None]
        starts = th.zeros(1, n + k - 1, device=features.device)
        starts[0, k - 1] = 1.0  # the episode starts after the padding: the padding is never context
        return disc.bounded_logits(padded, starts, k - 1, k, 1)[0].cpu().numpy()


def memory_rows(
    label: str,
    seed: int,
    model: Any,
    episodes: list[dict[str, Any]],
    windows: tuple[int, ...] = MEMORY_WINDOWS,
) -> list[dict[str, Any]]:
    """Per window length ``k``: how the logits from the last ``k`` steps differ from the carried ones."""
    carried = [model.discriminator_logits(ep["obs"], ep["actions"], context="carried") for ep in episodes]
    rows = []
    for k in windows:
        short = [last_k_logits(model, ep["obs"], ep["actions"], k) for ep in episodes]
        a, b = np.concatenate(short), np.concatenate(carried)
        rows.append({
            "label": label, "seed": seed, "window": k, "mean_abs_diff": float(np.mean(np.abs(a - b))),
            "corr": float(np.corrcoef(a, b)[0, 1]) if a.std() > 0 and b.std() > 0 else float("nan"),
            "carried_logit_std": float(b.std()),
        })  # fmt: skip
    return rows


def diagnose_run(
    label: str, run: Path, env_id: str, n_episodes: int, bin_size: int
) -> tuple[list[dict[str, Any]], list[dict[str, Any]], list[dict[str, Any]]]:
    """Bin rows, per-run rows and (recurrent D) memory rows for one trained run."""
    model, normalize = evaluation.load_model(run / "zoo", env_id)
    contexts = CONTEXTS if model.discriminator.is_recurrent else ("none",)
    expert = _episodes(record(env_id, n_episodes=n_episodes, seed=EXPERT_SEED), normalize)
    policy_demos = record(
        env_id, expert=_NormalizedPolicy(model, normalize), n_episodes=n_episodes, seed=POLICY_SEED,
        deterministic=False,
    )  # fmt: skip
    policy = _episodes(policy_demos, normalize)
    seed = int(run.name.split("_")[-1]) if run.name.startswith("seed_") else -1
    bins: list[dict[str, Any]] = []
    runs: list[dict[str, Any]] = []
    scale = _return_scale(run, env_id)
    for context in contexts:
        ctx = None if context == "none" else context
        per_episode_r_im: list[float] = []
        r_env_abs, r_im_abs = [], []
        for source, episodes in (("expert", expert), ("policy", policy)):
            acc: dict[int, list[float]] = defaultdict(list)
            logit: dict[int, list[float]] = defaultdict(list)
            reward: dict[int, list[float]] = defaultdict(list)
            for ep in episodes:
                logits = model.discriminator_logits(ep["obs"], ep["actions"], context=ctx)
                r_im = imitation_reward(logits, model.reward_form, model.imitation_reward_clip)
                correct = logits > 0 if source == "expert" else logits < 0
                for b in np.unique(np.arange(len(logits)) // bin_size):
                    sl = slice(b * bin_size, (b + 1) * bin_size)
                    acc[int(b)].extend(correct[sl].astype(float))
                    logit[int(b)].extend(logits[sl])
                    reward[int(b)].extend(r_im[sl])
                if source == "policy":
                    per_episode_r_im.append(float(np.mean(r_im)))
                    r_env_abs.append(np.abs(ep["return"]) / len(logits))
                    r_im_abs.extend(np.abs(r_im))
            for b in sorted(acc):
                bins.append({
                    "label": label, "seed": seed, "context": context, "source": source, "bin_start": b * bin_size,
                    "n_steps": len(acc[b]), "accuracy": float(np.mean(acc[b])), "mean_logit": float(np.mean(logit[b])),
                    "mean_r_im": float(np.mean(reward[b])),
                })  # fmt: skip
        returns = np.array([ep["return"] for ep in policy])
        corr = (
            float(np.corrcoef(per_episode_r_im, returns)[0, 1])
            if np.std(returns) > 0 and np.std(per_episode_r_im) > 0
            else float("nan")
        )
        mu = float(model.mu)
        env_size, im_size = mu * float(np.mean(r_env_abs)), (1 - mu) * float(np.mean(r_im_abs))
        runs.append({
            "label": label, "seed": seed, "context": context, "mu": mu,
            "policy_mean_return": float(returns.mean()), "policy_return_std": float(returns.std()),
            "corr_r_im_return": corr,
            "env_share_raw_mix": env_size / (env_size + im_size) if env_size + im_size else float("nan"),
            "env_share_normalised_env_mix": (env_size / scale) / (env_size / scale + im_size)
            if env_size + im_size else float("nan"),
            "return_scale": scale,
        })  # fmt: skip
    memory = memory_rows(label, seed, model, expert + policy) if model.discriminator.is_recurrent else []
    return bins, runs, memory


def _write(path: Path, rows: list[dict[str, Any]]) -> None:
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def _mean_ci(values: list[float]) -> str:
    arr = np.array([v for v in values if not np.isnan(v)])
    if arr.size == 0:
        return "n/a"
    if arr.size == 1:
        return f"{arr[0]:.2f}"
    from sb3_rirl.experiments.report import mean_interval

    mean, half = mean_interval(arr)
    return f"{mean:.2f} ± {half:.2f}"


def report(
    out: Path,
    bins: list[dict[str, Any]],
    runs: list[dict[str, Any]],
    env_id: str,
    memory: list[dict[str, Any]] | None = None,
) -> None:
    """``diagnostic.md`` (tables, mean ± 95 % interval over seeds) and ``diagnostic.png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = sorted({(r["label"], r["context"]) for r in runs})
    lines = [
        f"# Discriminator diagnostic: {env_id}",
        "",
        "Per trained run (mean ± 95 % interval over seeds):",
        "",
    ]
    lines += [
        "| D (run, context) | seeds | policy return | corr(mean r_im, return) | env share, raw mix "
        "| env share, normalised-env mix |",
        "|---|---|---|---|---|---|",
    ]
    for label, context in groups:
        rs = [r for r in runs if r["label"] == label and r["context"] == context]
        lines.append(
            f"| {label}, {context} | {len(rs)} | {_mean_ci([r['policy_mean_return'] for r in rs])} | "
            f"{_mean_ci([r['corr_r_im_return'] for r in rs])} | {_mean_ci([r['env_share_raw_mix'] for r in rs])} | "
            f"{_mean_ci([r['env_share_normalised_env_mix'] for r in rs])} |"
        )
    lines += ["", "D's accuracy by step-in-episode (expert / policy episodes, mean over seeds):", ""]
    starts = sorted({b["bin_start"] for b in bins})
    lines += ["| D (run, context) | " + " | ".join(f"steps {s}+" for s in starts) + " |"]
    lines += ["|---|" + "---|" * len(starts)]
    for label, context in groups:
        cells = []
        for s in starts:
            parts = []
            for source in ("expert", "policy"):
                vals = [b["accuracy"] for b in bins if (b["label"], b["context"], b["source"], b["bin_start"]) ==
                        (label, context, source, s)]  # fmt: skip
                parts.append(f"{np.mean(vals):.2f}" if vals else "-")
            cells.append(" / ".join(parts))
        lines.append(f"| {label}, {context} | " + " | ".join(cells) + " |")
    if memory:
        windows = sorted({m["window"] for m in memory})
        lines += [
            "",
            "The recurrent D's memory: each step scored from its episode's last k steps only, against the "
            "state carried from the episode's start (mean |logit difference| / correlation, expert and "
            "policy episodes, mean over seeds; the carried logits' std in brackets):",
            "",
            "| D (run) | " + " | ".join(f"k = {k}" for k in windows) + " |",
            "|---|" + "---|" * len(windows),
        ]
        for label in sorted({m["label"] for m in memory}):
            ms = [m for m in memory if m["label"] == label]
            std = np.mean([m["carried_logit_std"] for m in ms])
            cells = [
                f"{np.mean([m['mean_abs_diff'] for m in ms if m['window'] == k]):.3f} / "
                f"{np.mean([m['corr'] for m in ms if m['window'] == k]):.3f}"
                for k in windows
            ]
            lines.append(f"| {label} ({std:.3f}) | " + " | ".join(cells) + " |")
    (out / "diagnostic.md").write_text("\n".join(lines) + "\n")

    fig, axes = plt.subplots(1, 2, figsize=(13, 4.5))
    for ax, key in zip(axes, ("accuracy", "mean_logit"), strict=True):
        for g, (label, context) in enumerate(groups):
            color = plt.cm.tab10(g % 10)
            for source, style in (("expert", "-"), ("policy", "--")):
                pts = defaultdict(list)
                for b in bins:
                    if (b["label"], b["context"], b["source"]) == (label, context, source):
                        pts[b["bin_start"]].append(b[key])
                xs = sorted(pts)
                ax.plot(
                    xs,
                    [np.mean(pts[x]) for x in xs],
                    style,
                    color=color,
                    label=f"{label}, {context}: {source}",
                )
        ax.set_xlabel("step in episode (bin start)")
        ax.set_ylabel(key.replace("_", " "))
        ax.set_title(f"{env_id}: D's {key.replace('_', ' ')} on held-out episodes")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "diagnostic.png", dpi=120)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--env", required=True)
    parser.add_argument(
        "--runs", nargs="+", required=True, help="LABEL=FOLDER of runs/<algo> (all its seed_*)"
    )
    parser.add_argument("--episodes", type=int, default=20, help="held-out expert and policy episodes each")
    parser.add_argument("--bin-size", type=int, default=50)
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    th.set_num_threads(1)
    zoo.register()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    bins, runs, memory = [], [], []
    for item in args.runs:
        label, _, folder = item.partition("=")
        for run in sorted(Path(folder).glob("seed_*")):
            if not (run / "done.json").is_file():
                continue
            b, r, m = diagnose_run(label, run, args.env, args.episodes, args.bin_size)
            bins += b
            runs += r
            memory += m
            print(f"{label} {run.name}: " + "; ".join(
                f"{x['context']} corr {x['corr_r_im_return']:.2f} share {x['env_share_raw_mix']:.2f}" for x in r
            ))  # fmt: skip
    if not runs:
        raise SystemExit("no finished runs (done.json) under the given folders")
    _write(out / "diagnostic_bins.csv", bins)
    _write(out / "diagnostic_runs.csv", runs)
    if memory:
        _write(out / "diagnostic_memory.csv", memory)
    report(out, bins, runs, args.env, memory)
    print((out / "diagnostic.md").read_text())


if __name__ == "__main__":
    main()

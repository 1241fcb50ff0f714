"""Every Python snippet of the README and docs runs as written (training budgets capped), and every inline
``gym.make(...)`` call in their prose builds the env it names."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import gymnasium as gym
import pytest
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

import sb3_rirl  # noqa: F401  (registers the store ids)

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^```python\n(.*?)^```", re.S | re.M)
INLINE_MAKE = re.compile(r'`(gym\.make\("[A-Za-z][^"`]*"[^`]*\))`')  # literal ids only (not `gym.make(spec)`)
#: command-line arguments for the snippets that are scripts (they read sys.argv): variant, seed, steps
SCRIPT_ARGV = ["snippet", "default", "0", "256"]


def _blocks() -> list[tuple[str, str]]:
    out = []
    for path in DOCS:
        for i, match in enumerate(FENCE.finditer(path.read_text())):
            out.append((f"{path.relative_to(ROOT)}#{i}", match.group(1)))
    return out


def _inline() -> list[tuple[str, str]]:
    return [(f"{p.relative_to(ROOT)}", m.group(1)) for p in DOCS for m in INLINE_MAKE.finditer(p.read_text())]


BLOCKS, INLINE = _blocks(), _inline()


def test_the_docs_have_snippets():
    assert len(BLOCKS) >= 5 and INLINE, "the snippet extraction found nothing: the fence pattern is wrong"


@pytest.mark.parametrize(("where", "code"), BLOCKS, ids=[w for w, _ in BLOCKS])
def test_snippet_runs(where, code, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", list(SCRIPT_ARGV))
    real_learn = OnPolicyAlgorithm.learn

    def capped(self, total_timesteps, *args, **kwargs):  # two rollouts at most
        rollout = getattr(self, "n_steps", 1) * getattr(self, "n_envs", 1)
        kwargs.pop("progress_bar", None)
        return real_learn(self, min(int(total_timesteps), 2 * rollout), *args, **kwargs)

    monkeypatch.setattr(OnPolicyAlgorithm, "learn", capped)
    exec(compile(code, where, "exec"), {"__name__": "__snippet__"})  # noqa: S102


@pytest.mark.parametrize(("where", "call"), INLINE, ids=[c for _, c in INLINE])
def test_inline_gym_make_calls_build_their_env(where, call):
    env = eval(call, {"gym": gym})  # noqa: S307
    env.reset(seed=0)
    env.close()

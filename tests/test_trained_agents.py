"""The shipped agents (trained-agents/): each has its provenance and replays its recorded test episodes;
packing a `rirl compare` run, `rirl enjoy`'s default folder, and `rirl demo` on them."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from sb3_rirl.experiments import agents, cli, showcase, zoo

ROOT = Path(__file__).resolve().parents[1] / agents.AGENTS_DIR
SHIPPED = agents.find_agents(ROOT)
#: the issue's budget for everything under trained-agents/ (30 MB)
MAX_BYTES = 30_000_000


def test_agents_are_shipped_for_the_store_and_the_memory_benchmarks():
    for env_id in ("RFIDStoreSmall-v0", "CartPoleNoVel-v1", "PendulumNoVel-v1"):
        # RIRL, its memoryless twin and RecurrentPPO at least, wherever agents are shipped
        assert {a.algo for a in SHIPPED if a.env_id == env_id} >= {"rirl", "iadrl", "ppo_lstm"}, env_id
    assert {a.algo for a in SHIPPED if a.env_id == "RacetrackNoVel-v0"} >= {"rirl"}


def test_every_agent_folder_has_a_model_and_provenance():
    folders = [p for p in ROOT.glob("*/*_1") if p.is_dir()]
    assert len(folders) == len(SHIPPED), "a folder without its <env>.zip"
    for agent in SHIPPED:
        record = agent.provenance  # raises if missing
        missing = [k for k in agents.PROVENANCE_KEYS if k not in record]
        assert not missing, f"{agent.folder}: provenance lacks {missing}"
        assert record["algo"] == agent.algo and record["env_id"] == agent.env_id
        assert len(record["commit"]) >= 40 and record["command"].startswith("rirl ")
        assert record["timesteps"] > 0 and record["wall_time_s"] > 0
        assert set(record["check"]) == set(record["evaluation"]["summary"]) - {"expert"}
        assert (agent.folder / agent.env_id / "config.yml").is_file(), "rl-zoo3 reads config.yml"


def test_the_agents_fit_the_size_budget():
    assert agents.total_size(ROOT) <= MAX_BYTES


@pytest.mark.parametrize("agent", SHIPPED, ids=[f"{a.algo}-{a.env_id}" for a in SHIPPED])
def test_shipped_agent_replays_its_recorded_test_episodes(agent):
    reason = agents.replays_here(agent.provenance)
    if reason is not None:
        pytest.skip(reason)
    zoo.register()
    assert agents.check_episodes(agent) == []


@pytest.mark.parametrize("agent", SHIPPED, ids=[f"{a.algo}-{a.env_id}" for a in SHIPPED])
def test_shipped_agent_network_reproduces_its_probe(agent):
    """On any machine: the stored inputs give the stored values, log-probabilities and entropies."""
    zoo.register()
    probe = agent.provenance["probe"]
    assert len(probe["observations"]) == len(probe["actions"]) == len(probe["values"]) == agents.PROBE_STEPS
    assert agents.check_probe(agent) == []


def _copy(agent: agents.Agent, tmp_path: Path) -> tuple[agents.Agent, dict]:
    copy = tmp_path / agent.algo / f"{agent.env_id}_1"
    shutil.copytree(agent.folder, copy)
    (found,) = agents.find_agents(tmp_path)
    return found, json.loads((copy / agents.PROVENANCE).read_text())


def _quickest() -> agents.Agent:
    return min(SHIPPED, key=lambda a: a.model.stat().st_size)


def test_a_changed_probe_is_caught(tmp_path):
    agent, record = _copy(_quickest(), tmp_path)
    record["probe"]["values"][3] += 0.01 * (1 + abs(record["probe"]["values"][3]))
    (agent.folder / agents.PROVENANCE).write_text(json.dumps(record))
    zoo.register()
    problems = agents.check(agent)
    assert len(problems) == 1 and "probe values: step 3" in problems[0]


def test_another_platform_checks_the_probe_and_skips_the_exact_replay(tmp_path, capsys):
    agent, record = _copy(_quickest(), tmp_path)
    here = agents.current_platform()["cpu_capability"]
    other = "AVX2" if here == "AVX512" else "AVX512"  # a kernel set that is not this machine's
    record["check_platform"] = {**agents.current_platform(), "cpu_capability": other}
    mode = next(iter(record["check"]))
    record["check"][mode][0]["steps"] += 1  # would fail the exact replay
    (agent.folder / agents.PROVENANCE).write_text(json.dumps(record))
    reason = agents.replays_here(record)
    assert reason is not None and other in reason and here in reason
    zoo.register()
    assert agents.check(agent) == []
    assert len(agents.check_episodes(agent)) == 1
    assert cli.main(["agents", "check", "--root", str(tmp_path)]) == 0
    assert "probe only" in capsys.readouterr().out
    # the probe is still checked there
    record["probe"]["log_prob"][0] -= 1.0
    (agent.folder / agents.PROVENANCE).write_text(json.dumps(record))
    assert cli.main(["agents", "check", "--root", str(tmp_path)]) == 1
    assert "probe log_prob: step 0" in capsys.readouterr().out


def test_probe_command_records_the_probe_and_a_platform_that_replays(tmp_path, capsys):
    agent, record = _copy(_quickest(), tmp_path)
    expected = record.pop("probe"), record.pop("check_platform")
    (agent.folder / agents.PROVENANCE).write_text(json.dumps(record))
    assert agents.check(agent) == [f"{agent.folder / agents.PROVENANCE} lacks check_platform, probe"]
    assert cli.main(["agents", "probe", "--root", str(tmp_path)]) == 0
    assert "replay exactly here" in capsys.readouterr().out
    again = agent.provenance
    assert again["check_platform"] == agents.current_platform()
    for key in ("observations", "actions", *agents.PROBE_OUTPUTS):
        assert again["probe"][key] == expected[0][key], key
    assert agents.check(agent) == []


def test_an_agent_without_provenance_fails_the_check(tmp_path):
    agent = SHIPPED[0]
    copy = tmp_path / agent.algo / f"{agent.env_id}_1"
    shutil.copytree(agent.folder, copy)
    (copy / agents.PROVENANCE).unlink()
    (found,) = agents.find_agents(tmp_path)
    with pytest.raises(FileNotFoundError, match="provenance.json"):
        agents.check(found)


def test_a_changed_record_is_caught(tmp_path):
    agent, record = _copy(_quickest(), tmp_path)
    if agents.replays_here(record) is not None:
        pytest.skip(agents.replays_here(record))
    mode = next(iter(record["check"]))
    record["check"][mode][0]["steps"] += 1
    (agent.folder / agents.PROVENANCE).write_text(json.dumps(record))
    zoo.register()
    problems = agents.check(agent)
    assert len(problems) == 1 and "steps" in problems[0]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """A finished `rirl compare` run of PPO on CartPoleNoVel-v1 (a few thousand steps)."""
    out = tmp_path_factory.mktemp("cmp")
    args = ["compare", "--env", "CartPoleNoVel-v1", "--algos", "ppo", "--seeds", "1", "--timesteps", "2048"]
    args += ["--eval-episodes", "4", "--n-eval-envs", "2", "--jobs", "1", "-q", "--out", str(out)]
    assert cli.main(args) == 0
    return out / "runs" / "ppo" / "seed_0"


def test_pack_check_and_demo_round_trip(tiny_run, tmp_path, capsys):
    root = tmp_path / "agents"
    argv = [
        "agents",
        "pack",
        str(tiny_run),
        "--root",
        str(root),
        "--commit",
        "0" * 40,
        "--command",
        "rirl compare x",
    ]
    assert cli.main(argv) == 0
    agent = root / "ppo" / "CartPoleNoVel-v1_1"
    assert (agent / "CartPoleNoVel-v1.zip").is_file() and (
        agent / "CartPoleNoVel-v1" / "config.yml"
    ).is_file()
    record = json.loads((agent / agents.PROVENANCE).read_text())
    assert record["seed"] == 0 and record["timesteps"] >= 2048 and record["evaluation"]["episodes"] == 4
    assert [len(v) for v in record["check"].values()] == [2, 2]  # the first n_eval_envs episodes per mode
    assert record["check_platform"] == agents.current_platform()
    assert len(record["probe"]["actions"]) == agents.PROBE_STEPS and record["probe"]["seed"] == 10000
    assert cli.main(["agents", "check", "--root", str(root)]) == 0
    assert "ok" in capsys.readouterr().out
    # packing again needs --overwrite; a run that is not finished is refused
    assert cli.main(argv) == 2
    assert "exists" in capsys.readouterr().err
    with pytest.raises(FileNotFoundError, match="not a finished"):
        agents.pack(tmp_path, root)
    # by default the command and commit come from the comparison's own records (the commit only where the
    # code ran from a git checkout, as in CI)
    commit = json.loads((tiny_run / "trained.json").read_text())["commit"]
    assert commit == agents.source_commit()
    if commit is not None:
        recorded = agents.pack(tiny_run, tmp_path / "recorded").provenance
        assert recorded["command"].startswith("rirl compare --env CartPoleNoVel-v1 --algos ppo")
        assert recorded["commit"] == commit
    bare = tmp_path / "bare" / "runs" / "ppo" / "seed_0"
    shutil.copytree(tiny_run, bare)
    trained = json.loads((bare / "trained.json").read_text())
    (bare / "trained.json").write_text(json.dumps({**trained, "commit": None}))
    with pytest.raises(ValueError, match="command and commit"):
        agents.pack(bare, tmp_path / "other")
    paths = showcase.demo(root, "CartPoleNoVel-v1", tmp_path / "demo", episodes=2, progress=False)
    table = paths[showcase.DEMO_TABLE].read_text()
    assert "| ppo |" in table and "success %" in table
    assert paths["ppo.gif"].stat().st_size > 0
    assert set(paths) == {
        "evaluation.csv",
        showcase.DEMO_TABLE,
        "fig8_unscanned_cdf.png",
        "ppo.gif",
        "expert.gif",
    }
    assert all(p.stat().st_size > 0 for p in paths.values())


def test_enjoy_defaults_to_the_shipped_agents(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert zoo.with_default_agents(["--algo", "rirl", "-f", "logs"]) == ["--algo", "rirl", "-f", "logs"]
    (tmp_path / "trained-agents").mkdir()
    assert zoo.with_default_agents(["--algo", "rirl"]) == ["--algo", "rirl", "-f", "trained-agents"]


def test_rl_zoo3_enjoy_plays_a_shipped_agent(monkeypatch, capsys):
    """`rirl enjoy` (rl-zoo3's enjoy) finds a shipped agent with its VecNormalize statistics, no -f given."""
    monkeypatch.chdir(ROOT.parent)
    argv = ["enjoy", "--algo", "ppo_lstm", "--env", "CartPoleNoVel-v1", "--no-render", "-n", "600"]
    assert cli.main(argv) == 0
    out = capsys.readouterr().out
    assert "trained-agents/ppo_lstm/CartPoleNoVel-v1_1/CartPoleNoVel-v1.zip" in out
    assert "Mean reward" in out  # at least one episode played to its end

"""Demonstrations container: construction, validation, windows, save/load and its error paths."""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_rirl.demos import Demonstrations
from sb3_rirl.demos.spaces import describe_space

OBS_SPACE = gym.spaces.Box(-10.0, 10.0, shape=(3,), dtype=np.float32)
ACT_SPACE = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)


def make_demos(lengths=(3, 5, 1), seed: int = 0, with_spaces: bool = True) -> Demonstrations:
    """A dataset whose observation [k, 0] is the global step index k (easy to check windows against)."""
    rng = np.random.default_rng(seed)
    lengths = np.asarray(lengths, dtype=np.int64)
    n, e = int(lengths.sum()), len(lengths)
    obs = rng.uniform(-1, 1, size=(n, 3)).astype(np.float32)
    obs[:, 0] = np.arange(n) / 10.0
    meta = {"env_id": "Test-v0", "seed": seed}
    if with_spaces:
        meta.update(observation_space=describe_space(OBS_SPACE), action_space=describe_space(ACT_SPACE))
    return Demonstrations(
        observations=obs,
        actions=rng.uniform(-1, 1, size=(n, 2)).astype(np.float32),
        rewards=rng.normal(size=n).astype(np.float32),
        episode_lengths=lengths,
        final_observations=rng.uniform(-1, 1, size=(e, 3)).astype(np.float32),
        infos={"success": np.arange(e) % 2 == 0, "tags_read": np.arange(e) * 2},
        metadata=meta,
    )


def test_properties_and_derived_arrays():
    d = make_demos((3, 5, 1))
    assert len(d) == 9 and d.n_episodes == 3
    assert d.episode_starts.tolist() == [1, 0, 0, 1, 0, 0, 0, 0, 1]
    assert d.dones.tolist() == [0, 0, 1, 0, 0, 0, 0, 1, 1]
    assert d.episode_slices == [slice(0, 3), slice(3, 8), slice(8, 9)]
    assert d.episode_index.tolist() == [0, 0, 0, 1, 1, 1, 1, 1, 2]
    np.testing.assert_allclose(d.infos["return"], [d.rewards[s].sum() for s in d.episode_slices], rtol=1e-6)
    assert d.infos["length"].tolist() == [3, 5, 1]
    obs, act = d.transitions()
    assert obs.shape == (9, 3) and act.shape == (9, 2)
    with pytest.raises(ValueError):
        obs[0, 0] = 1.0  # read-only


def test_transitions_with_next_uses_final_observations():
    d = make_demos((3, 2))
    obs, _, nxt, dones = d.transitions_with_next()
    np.testing.assert_array_equal(nxt[[0, 1, 3]], obs[[1, 2, 4]])
    np.testing.assert_array_equal(nxt[dones], d.final_observations)


def test_summary():
    s = make_demos((3, 5, 1)).summary()
    assert (s["episodes"], s["steps"], s["median_steps"], s["max_steps"]) == (3, 9, 3.0, 5)
    assert s["success_rate"] == pytest.approx(2 / 3)
    assert s["mean_tags_read"] == pytest.approx(2.0)
    json.dumps(s)  # plain Python values
    no_success = Demonstrations(
        np.zeros((2, 1)), np.zeros(2, dtype=np.int64), np.ones(2), [2], np.zeros((1, 1))
    )
    assert no_success.summary()["success_rate"] is None and no_success.summary()["mean_return"] == 2.0


@pytest.mark.parametrize(
    "change, message",
    [
        (dict(episode_lengths=[3, 5, 2]), "observations must have 10 rows"),
        (dict(episode_lengths=[3, 6, 0]), "must be positive"),
        (dict(episode_lengths=[]), "at least one episode"),
        (dict(episode_lengths=[3.0, 5.0, 1.0]), "integer"),
        (dict(actions=np.zeros((8, 2), np.float32)), "actions must have 9 rows"),
        (dict(rewards=np.zeros(8)), r"rewards must have shape \(9,\)"),
        (dict(rewards=np.array(["a"] * 9)), "rewards must be a numeric"),
        (dict(final_observations=np.zeros((2, 3), np.float32)), "final_observations must have 3 rows"),
        (dict(final_observations=np.zeros((3, 3), np.float64)), "must match the step observations"),
        (dict(observations=np.full((9, 3), np.nan, np.float32)), "observations has a non-finite value"),
        (dict(actions=np.full((9, 2), 5.0, np.float32)), "actions above the space's high bound"),
        (
            dict(observations=np.zeros((9, 3)), final_observations=np.zeros((3, 3))),
            "observations dtype: dataset has float64, space has float32",
        ),
        (dict(infos={"x": np.zeros(2)}), r"infos\['x'\] must have shape \(3,\)"),
        (dict(infos={"length": np.array([1, 1, 1])}), "disagrees with episode_lengths"),
        (dict(metadata={"f": object()}), "JSON-serialisable"),
    ],
)
def test_constructor_rejects_bad_input(change, message):
    d = make_demos((3, 5, 1))
    kwargs = dict(
        observations=d.observations,
        actions=d.actions,
        rewards=d.rewards,
        episode_lengths=d.episode_lengths,
        final_observations=d.final_observations,
        infos=None,
        metadata=d.metadata,
    )
    kwargs.update(change)
    with pytest.raises(ValueError, match=message):
        Demonstrations(**kwargs)


@settings(max_examples=40, deadline=None)
@given(
    lengths=st.lists(st.integers(1, 12), min_size=1, max_size=6),
    n=st.integers(0, 30),
    length=st.integers(1, 15),
    seed=st.integers(0, 2**32 - 1),
)
def test_windows_stay_inside_one_episode(lengths, n, length, seed):
    d = make_demos(lengths, with_spaces=False)
    obs, act, mask = d.windows(n, length, np.random.default_rng(seed))
    assert obs.shape == (n, length, 3) and act.shape == (n, length, 2) and mask.shape == (n, length)
    assert mask.dtype == bool
    if n == 0:
        return
    assert mask[:, 0].all()
    # mask is a prefix: True ... True False ... False
    assert (np.diff(mask.astype(int), axis=1) <= 0).all()
    step = np.rint(obs[..., 0] * 10).astype(int)  # global step index stored in obs[:, 0]
    episode = d.episode_index
    for w in range(n):
        k = step[w, mask[w]]
        assert (np.diff(k) == 1).all(), "masked-True steps are consecutive"
        assert (episode[k] == episode[k[0]]).all(), "and in one episode"
        np.testing.assert_array_equal(act[w, mask[w]], d.actions[k])
        end = d.episode_slices[episode[k[0]]].stop
        assert mask[w].sum() == min(length, end - k[0]), (
            "a window stops only at its length or the episode end"
        )
    assert (obs[~mask] == 0).all() and (act[~mask] == 0).all()


def test_windows_deterministic_and_cover_every_start():
    d = make_demos((4, 2, 3), with_spaces=False)
    a = d.windows(200, 3, np.random.default_rng(7))
    b = d.windows(200, 3, np.random.default_rng(7))
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    starts = np.rint(a[0][:, 0, 0] * 10).astype(int)
    assert set(starts.tolist()) == set(range(len(d))), "every step can start a window"
    c = d.windows(200, 3, np.random.default_rng(8))
    assert not np.array_equal(a[0], c[0])


def test_windows_bad_arguments():
    d = make_demos()
    with pytest.raises(TypeError, match="Generator"):
        d.windows(2, 3, 0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="length"):
        d.windows(2, 0, np.random.default_rng(0))
    with pytest.raises(ValueError, match="n must"):
        d.windows(-1, 2, np.random.default_rng(0))


def test_dict_observations_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    space = gym.spaces.Dict({"pos": gym.spaces.Box(-1, 1, (2,), np.float32), "id": gym.spaces.Discrete(4)})
    d = Demonstrations(
        observations={"pos": rng.uniform(-1, 1, (5, 2)).astype(np.float32), "id": np.arange(5) % 4},
        actions=np.arange(5) % 2,
        rewards=np.ones(5, np.float32),
        episode_lengths=[2, 3],
        final_observations={"pos": np.zeros((2, 2), np.float32), "id": np.array([1, 2])},
        metadata={
            "observation_space": describe_space(space),
            "action_space": describe_space(gym.spaces.Discrete(2)),
        },
    )
    obs, act, mask = d.windows(4, 3, np.random.default_rng(0))
    assert obs["pos"].shape == (4, 3, 2) and obs["id"].shape == (4, 3) and act.shape == (4, 3)
    d.save(tmp_path / "dict.npz")
    assert Demonstrations.load(tmp_path / "dict.npz") == d
    _, _, nxt, _ = d.transitions_with_next()
    assert nxt["id"].tolist() == [1, 1, 3, 0, 2]


# --------------------------------------------------------------------------- save / load
def test_save_load_round_trip_identical(tmp_path):
    d = make_demos((3, 5, 1))
    path = tmp_path / "sub" / "demos.npz"
    d.save(path)
    loaded = Demonstrations.load(path)
    assert loaded == d
    arrays, meta = d.to_arrays_and_metadata()
    larrays, lmeta = loaded.to_arrays_and_metadata()
    assert meta == lmeta and arrays.keys() == larrays.keys()
    for k in arrays:
        assert arrays[k].dtype == larrays[k].dtype and arrays[k].shape == larrays[k].shape
    assert [p.name for p in path.parent.iterdir()] == ["demos.npz"], "no temp file left behind"
    # loading never needs pickle: every member is a plain .npy
    with np.load(path, allow_pickle=False) as f:
        assert all(f[k].dtype != object for k in f.files)


def test_save_is_atomic(tmp_path, monkeypatch):
    path = tmp_path / "demos.npz"
    make_demos(seed=0).save(path)
    before = path.read_bytes()

    def boom(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez_compressed", boom)
    with pytest.raises(OSError, match="disk full"):
        make_demos(seed=1).save(path)
    assert path.read_bytes() == before, "the old file is untouched"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demos.npz"], "temp file removed"


def test_load_missing_file(tmp_path):
    missing = tmp_path / "nope.npz"
    with pytest.raises(FileNotFoundError, match="nope.npz"):
        Demonstrations.load(missing)


def _rewrite(src: Path, dst: Path, drop: str | None = None, replace: dict | None = None) -> Path:
    """Copy an .npz, dropping or replacing members."""
    with np.load(src, allow_pickle=False) as f:
        arrays = {k: f[k] for k in f.files if k != drop}
    arrays.update(replace or {})
    with open(dst, "wb") as fh:
        np.savez_compressed(fh, **arrays)
    return dst


@pytest.fixture
def saved(tmp_path) -> Path:
    path = tmp_path / "good.npz"
    make_demos((3, 5, 1)).save(path)
    return path


def test_load_truncated_and_corrupt(saved, tmp_path):
    data = saved.read_bytes()
    for name, content in {
        "truncated.npz": data[: len(data) // 2],
        "empty.npz": b"",
        "garbage.npz": os.urandom(256),
        "flipped.npz": data[:200] + bytes(b ^ 0xFF for b in data[200:260]) + data[260:],
    }.items():
        bad = tmp_path / name
        bad.write_bytes(content)
        with pytest.raises(ValueError, match=name):
            Demonstrations.load(bad)
    npy = tmp_path / "single.npy"
    np.save(npy, np.zeros(3))
    with pytest.raises(ValueError, match="single .npy array"):
        Demonstrations.load(npy)
    with pytest.raises(ValueError, match="not a regular file"):
        Demonstrations.load(tmp_path)


def test_load_pickled_member_rejected(saved, tmp_path):
    bad = tmp_path / "pickled.npz"
    with np.load(saved, allow_pickle=False) as f:
        arrays = {k: f[k] for k in f.files}
    arrays["actions"] = np.array([{"a": 1}] * 9, dtype=object)
    np.savez(bad, **arrays)
    with pytest.raises(ValueError, match="pickled.npz"):
        Demonstrations.load(bad)


@pytest.mark.parametrize(
    "member",
    [
        "actions",
        "rewards",
        "episode_lengths",
        "observations",
        "final_observations",
        "info.success",
        "metadata",
        "header",
    ],
)
def test_load_missing_array(saved, tmp_path, member):
    bad = _rewrite(saved, tmp_path / "bad.npz", drop=member)
    with pytest.raises(ValueError, match=f"missing array.*{member}"):
        Demonstrations.load(bad)


@pytest.mark.parametrize(
    "replace, message",
    [
        ({"rewards": np.zeros(9, np.float64)}, "'rewards' has dtype float64, expected float32"),
        ({"episode_lengths": np.array([3, 5, 1], np.int32)}, "'episode_lengths' has dtype int32"),
        ({"episode_lengths": np.array([3, 5, 2])}, "observations must have 10 rows"),
        ({"episode_lengths": np.array([4, 5, 0])}, "positive"),
        ({"observations": np.zeros((9, 4), np.float32)}, r"shape \(3,\) dtype float32 vs shape \(4,\)"),
        (
            {
                "observations": np.zeros((9, 4), np.float32),
                "final_observations": np.zeros((3, 4), np.float32),
            },
            "observations shape",
        ),
        ({"observations": np.zeros((9, 3), np.float64)}, "must match the step observations"),
        ({"actions": np.full((9, 2), np.inf, np.float32)}, "actions has a non-finite value"),
        ({"actions": np.array(["x"] * 9)}, "actions must be a numeric"),
        ({"info.success": np.zeros(4, bool)}, r"infos\['success'\] must have shape"),
        ({"extra": np.zeros(1)}, r"unexpected arrays \['extra'\]"),
        ({"metadata": np.array("{not json")}, "'metadata' is not valid JSON"),
        ({"metadata": np.array("[1, 2]")}, "metadata must be a JSON object"),
        ({"metadata": np.zeros(3)}, "0-d unicode"),
        ({"header": np.array(json.dumps({"format": "other"}))}, "header does not name the format"),
        (
            {"header": np.array(json.dumps({"format": "sb3-rirl-demonstrations", "version": 99}))},
            "unsupported format version 99",
        ),
    ],
)
def test_load_invalid_content(saved, tmp_path, replace, message):
    bad = _rewrite(saved, tmp_path / "bad.npz", replace=replace)
    with pytest.raises(ValueError, match=message) as info:
        Demonstrations.load(bad)
    assert "bad.npz" in str(info.value)


def test_load_zip_with_bad_crc(saved, tmp_path):
    """A member whose bytes were altered inside a structurally valid zip."""
    bad = tmp_path / "crc.npz"
    with zipfile.ZipFile(saved) as src, zipfile.ZipFile(bad, "w", zipfile.ZIP_STORED) as dst:
        for item in src.infolist():
            dst.writestr(item.filename, src.read(item.filename), compress_type=zipfile.ZIP_STORED)
    data = bytearray(bad.read_bytes())
    data[len(data) // 3] ^= 0xFF
    bad.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="crc.npz"):
        Demonstrations.load(bad)


# --------------------------------------------------------------------------- check_compatible
def test_check_compatible_accepts_matching_env_and_vec_env():
    from stable_baselines3.common.vec_env import DummyVecEnv

    class Env(gym.Env):
        observation_space, action_space = OBS_SPACE, ACT_SPACE

        def reset(self, *, seed=None, options=None):
            return np.zeros(3, np.float32), {}

        def step(self, action):
            return np.zeros(3, np.float32), 0.0, True, False, {}

    d = make_demos()
    d.check_compatible(Env())
    d.check_compatible(DummyVecEnv([Env, Env]))


def _env_with(obs_space, act_space) -> gym.Env:
    env = gym.Env()
    env.observation_space, env.action_space = obs_space, act_space
    return env


@pytest.mark.parametrize(
    "obs_space, act_space, message",
    [
        (
            gym.spaces.Box(-10, 10, (4,), np.float32),
            ACT_SPACE,
            r"observation_space shape: dataset has \[3\], env has \[4\]",
        ),
        (
            gym.spaces.Box(-10, 10, (3,), np.float64),
            ACT_SPACE,
            "observation_space dtype: dataset has float32, env has float64",
        ),
        (
            gym.spaces.Box(-5, 10, (3,), np.float32),
            ACT_SPACE,
            r"observation_space low bound at index \(0,\): dataset has -10.0, env has -5.0",
        ),
        (OBS_SPACE, gym.spaces.Box(-2, 2, (2,), np.float32), "action_space low bound"),
        (OBS_SPACE, gym.spaces.Discrete(3), "action_space type: dataset has Box, env has Discrete"),
        (OBS_SPACE, gym.spaces.Box(-1, 1, (3,), np.float32), "action_space shape"),
    ],
)
def test_check_compatible_names_the_mismatch(obs_space, act_space, message):
    with pytest.raises(ValueError, match=message):
        make_demos().check_compatible(_env_with(obs_space, act_space))


def test_check_compatible_without_metadata_checks_the_data():
    d = make_demos(with_spaces=False)  # actions in [-1, 1], obs in [-1, 1] (obs[:, 0] up to 0.8)
    d.check_compatible(_env_with(OBS_SPACE, ACT_SPACE))
    with pytest.raises(ValueError, match="actions above the space's high bound"):
        d.check_compatible(_env_with(OBS_SPACE, gym.spaces.Box(-0.5, 0.5, (2,), np.float32)))
    discrete = Demonstrations(
        np.zeros((3, 1), np.float32), np.array([0, 1, 4]), np.zeros(3), [3], np.zeros((1, 1), np.float32)
    )
    with pytest.raises(ValueError, match="value 4 .* outside the Discrete space's range"):
        discrete.check_compatible(_env_with(gym.spaces.Box(-1, 1, (1,), np.float32), gym.spaces.Discrete(3)))
    multi = Demonstrations(
        np.zeros((2, 1), np.float32),
        np.array([[0, 2], [1, 3]]),
        np.zeros(2),
        [2],
        np.zeros((1, 1), np.float32),
    )
    with pytest.raises(ValueError, match="MultiDiscrete"):
        multi.check_compatible(
            _env_with(gym.spaces.Box(-1, 1, (1,), np.float32), gym.spaces.MultiDiscrete([2, 3]))
        )
    multi.check_compatible(
        _env_with(gym.spaces.Box(-1, 1, (1,), np.float32), gym.spaces.MultiDiscrete([2, 4]))
    )


def test_describe_space_round_trips_through_json_and_rejects_unsupported():
    for space in [
        OBS_SPACE,
        gym.spaces.Box(-np.inf, np.inf, (2, 2)),
        gym.spaces.Discrete(3, start=1),
        gym.spaces.MultiDiscrete([2, 5]),
    ]:
        desc = describe_space(space)
        assert json.loads(json.dumps(desc, allow_nan=False)) == desc
    with pytest.raises(NotImplementedError, match="Tuple"):
        describe_space(gym.spaces.Tuple([OBS_SPACE]))
    with pytest.raises(NotImplementedError, match="nested Dict"):
        describe_space(gym.spaces.Dict({"a": gym.spaces.Dict({"b": OBS_SPACE})}))


@pytest.mark.parametrize(
    "bad",
    [
        {"type": "Box"},
        {"type": "Box", "shape": [3], "dtype": "float32", "low": [1, 2], "high": 1.0},
        "Box",
    ],
)
def test_malformed_space_description_in_metadata(saved, tmp_path, bad):
    d = make_demos()
    meta = dict(d.metadata, observation_space=bad)
    with pytest.raises(ValueError, match="metadata 'observation_space' is not a valid space description"):
        Demonstrations(
            d.observations, d.actions, d.rewards, d.episode_lengths, d.final_observations, metadata=meta
        )
    path = _rewrite(saved, tmp_path / "meta.npz", replace={"metadata": np.array(json.dumps(meta))})
    with pytest.raises(ValueError, match="meta.npz.*not a valid space description"):
        Demonstrations.load(path)


def test_pickle_keeps_data_and_read_only_arrays():
    import pickle

    d = make_demos()
    copy = pickle.loads(pickle.dumps(d))
    assert copy == d and not copy.observations.flags.writeable and not copy.episode_starts.flags.writeable

"""Checkpoints a killed run resumes from (``rirl compare`` / ``rirl train --checkpoint-freq``): the model
(SB3's ``save``: policy, D, their optimizers, the counters), VecNormalize's statistics and a manifest of
what ``save`` leaves out (random streams, LSTM and D states, the envs mid-episode, callback counters),
written last and atomically; see docs/reliability.md for what is and is not restored."""

from __future__ import annotations

import copy
import os
import pickle
import random
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cloudpickle
import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback, EvalCallback
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import (
    DummyVecEnv,
    VecCheckNan,
    VecEnv,
    VecEnvWrapper,
    VecFrameStack,
    VecMonitor,
    VecNormalize,
    VecTransposeImage,
)

if TYPE_CHECKING:
    pass


#: env steps between two checkpoints of ``rirl compare`` / ``rirl train`` (0: none); one checkpoint costs
#: well under 2 % of the training time between two (measured in docs/reliability.md)
CHECKPOINT_FREQ = 50_000
CHECKPOINT_PREFIX = "checkpoint"  # checkpoint_<T>_steps.zip, checkpoint_vecnormalize_<T>_steps.pkl
CHECKPOINT_MANIFEST = "checkpoint.pkl"  # written last (temp file + os.replace): it commits a checkpoint
_CHECKPOINT_VERSION = 1
#: model attributes a resumed run needs that SB3's ``save`` leaves out (RecurrentPPO's and the
#: discriminator's carried states, the DAgger memory) ...
_RUNTIME_ATTRIBUTES = ("_last_lstm_states", "_disc_state", "_disc_context", "_dagger_memory")
#: ... and optimizers that are not saved with the model (BC's Adam)
_RUNTIME_OPTIMIZERS = ("bc_optimizer",)
#: the gSDE noise drawn for the rollout after the checkpoint (``StateDependentNoiseDistribution``)
_SDE_NOISE = "sde_noise"
_SDE_NOISE_KEYS = ("weights_dist", "exploration_mat", "exploration_matrices")
#: VecEnv wrappers whose state is known: the attributes that hold it (after an env reset: the second set)
_WRAPPER_STATE: tuple[tuple[type, tuple[str, ...], tuple[str, ...]], ...] = (
    (VecNormalize, ("returns",), ()),  # the statistics themselves are in VecNormalize.save's file
    (
        VecMonitor,
        ("episode_returns", "episode_lengths", "episode_count", "t_start"),
        ("episode_count", "t_start"),
    ),
    (VecFrameStack, ("stacked_obs",), ()),
    (VecCheckNan, ("n_steps",), ("n_steps",)),  # VecCheckFinite's step count (none for VecCheckNan itself)
    (VecTransposeImage, (), ()),
)
_EVAL_CALLBACK_STATE = (
    "best_mean_reward",
    "last_mean_reward",
    "evaluations_results",
    "evaluations_timesteps",
    "evaluations_length",
    "evaluations_successes",
)


def read_checkpoint(run_folder: str | os.PathLike) -> dict[str, Any] | None:
    """The checkpoint manifest of an rl-zoo3 run folder, or ``None`` (none, unreadable, or its files gone)."""
    folder = Path(run_folder)
    path = folder / CHECKPOINT_MANIFEST
    if not path.is_file():
        return None
    try:
        with open(path, "rb") as f:
            manifest = pickle.load(f)
    except Exception:  # noqa: BLE001 - a damaged manifest means "no checkpoint", whatever unpickling raised
        return None
    if not isinstance(manifest, dict) or manifest.get("version") != _CHECKPOINT_VERSION:
        return None
    files = [manifest["model"], *([manifest["vecnormalize"]] if manifest.get("vecnormalize") else [])]
    return manifest if all((folder / name).is_file() for name in files) else None


def _checkpoint_files(folder: Path) -> list[Path]:
    patterns = (
        f"{CHECKPOINT_PREFIX}_*_steps.*",
        f".*{CHECKPOINT_PREFIX}_*.tmp*",  # ours, and the adversarial save()'s inside them
        f"{CHECKPOINT_MANIFEST}.tmp",
    )
    return [p for pattern in patterns for p in folder.glob(pattern)]


def remove_stale_checkpoints(folder: Path, keep: set[str]) -> None:
    """Checkpoint files not named in ``keep``: older checkpoints and what a killed write left."""
    for path in _checkpoint_files(folder):
        if path.name not in keep:
            path.unlink(missing_ok=True)


def discard_checkpoint(run_folder: str | os.PathLike) -> None:
    """Remove a run's checkpoint (once the run is complete, it has none)."""
    folder = Path(run_folder)
    remove_stale_checkpoints(folder, keep=set())
    (folder / CHECKPOINT_MANIFEST).unlink(missing_ok=True)


def resumable_run(log_folder: str | os.PathLike, algo: str, env_id: str) -> Path | None:
    """The latest rl-zoo3 run ``<log_folder>/<algo>/<env_id>_<N>`` if it has a checkpoint to resume from."""
    from rl_zoo3.utils import EnvironmentName, get_latest_run_id

    log_path = os.path.join(log_folder, algo)
    name = EnvironmentName(env_id)
    run_id = get_latest_run_id(log_path, name)
    folder = Path(log_path) / f"{name}_{run_id}"
    return folder if run_id > 0 and read_checkpoint(folder) is not None else None


def _replace_via_tmp(path: Path, write: Callable[[str], Any]) -> None:
    """``write(temp path)`` then ``os.replace``: ``path`` is whole or absent, never half written."""
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        write(str(tmp))
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _rng_state() -> dict[str, Any]:
    cuda = th.cuda.get_rng_state_all() if th.cuda.is_available() and th.cuda.is_initialized() else None
    return {
        "python": random.getstate(),
        "numpy": np.random.get_state(),  # noqa: NPY002 - SB3 draws from the global stream
        "torch": th.random.get_rng_state(),
        "cuda": cuda,
    }


def set_rng_state(state: dict[str, Any]) -> None:
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])  # noqa: NPY002
    th.random.set_rng_state(state["torch"])
    if state.get("cuda") is not None and th.cuda.is_available():
        th.cuda.set_rng_state_all(state["cuda"])


def _compact(value: Any) -> Any:
    """Tensors (also in tuples, e.g. LSTM states) as copies: a view would pickle its whole storage."""
    if isinstance(value, th.Tensor):
        return value.detach().clone()
    if isinstance(value, tuple):
        items = [_compact(v) for v in value]
        return type(value)(*items) if hasattr(value, "_fields") else tuple(items)  # namedtuples too
    return value


def _model_state(model: BaseAlgorithm) -> dict[str, Any]:
    state: dict[str, Any] = {}
    for name in _RUNTIME_ATTRIBUTES:
        if getattr(model, name, None) is not None:
            state[name] = _compact(getattr(model, name))
    for name in _RUNTIME_OPTIMIZERS:
        optimizer = getattr(model, name, None)
        if optimizer is not None:
            state[name] = optimizer.state_dict()
    dist = getattr(model.policy, "action_dist", None)
    if getattr(model, "use_sde", False) and dist is not None:
        state[_SDE_NOISE] = {k: _compact(getattr(dist, k)) for k in _SDE_NOISE_KEYS if hasattr(dist, k)}
    return state


def _put_back_sde_noise(policy: Any, noise: dict[str, Any]) -> None:
    """The policy's next ``reset_noise()`` puts ``noise`` back instead of drawing new noise.

    SB3 draws the gSDE noise at the start of ``collect_rollouts``, before ``on_rollout_start`` where the
    checkpoint was taken: the uninterrupted run drew it before the random streams were saved, so the resumed
    run must not draw it again.
    """

    def reset_noise(*args: Any, **kwargs: Any) -> None:
        del policy.reset_noise  # the method again from the next call on
        for key, value in noise.items():
            setattr(policy.action_dist, key, value)

    policy.reset_noise = reset_noise


def restore_model_state(model: BaseAlgorithm, state: dict[str, Any]) -> None:
    for name, value in state.items():
        if name == _SDE_NOISE:
            _put_back_sde_noise(model.policy, value)
        elif name in _RUNTIME_OPTIMIZERS:
            optimizer = getattr(model, name, None)
            if optimizer is not None:
                optimizer.load_state_dict(value)
        elif hasattr(model, name):
            setattr(model, name, value)


def _gym_layers(env: gym.Env) -> Iterator[gym.Env]:
    """``env`` and every env it wraps, outermost first."""
    layer: Any = env
    while True:
        yield layer
        if not isinstance(layer, gym.Wrapper):
            return
        layer = layer.env


def _vec_layers(env: VecEnv) -> tuple[list[VecEnvWrapper], VecEnv]:
    wrappers, layer = [], env
    while isinstance(layer, VecEnvWrapper):
        wrappers.append(layer)
        layer = layer.venv
    return wrappers, layer


def _wrapper_keys(wrapper: VecEnvWrapper) -> tuple[tuple[str, ...], tuple[str, ...]] | None:
    for cls, keys, kept_over_reset in _WRAPPER_STATE:
        if isinstance(wrapper, cls):
            return tuple(k for k in keys if hasattr(wrapper, k)), kept_over_reset
    return None


def _inner_env_state(venv: VecEnv) -> tuple[bytes | None, str]:
    """The sub-envs' whole state (mid-episode included) as bytes, or ``None`` and why it cannot be saved."""
    from sb3_rirl.envs.vec_env import StoreVecEnv

    if isinstance(venv, StoreVecEnv):  # our batched stores: plain numpy state
        return cloudpickle.dumps({k: v for k, v in vars(venv).items() if k != "_renderers"}), ""
    if not isinstance(venv, DummyVecEnv):
        return None, f"{type(venv).__name__} keeps its envs in other processes"
    for env in venv.envs:
        for layer in _gym_layers(env):
            if isinstance(layer, gym.utils.EzPickle):  # pickles as "construct again": the state is lost
                return None, f"{type(layer).__name__} pickles by construction (gymnasium EzPickle)"
    monitors = [layer for env in venv.envs for layer in _gym_layers(env) if isinstance(layer, Monitor)]
    writers = [m.results_writer for m in monitors]
    try:
        for m in monitors:
            m.results_writer = None  # an open file; the resumed run opens its own
        return cloudpickle.dumps(venv.envs), ""
    except Exception as err:  # noqa: BLE001 - whatever an env holds that does not pickle
        return None, f"the envs do not pickle ({type(err).__name__}: {err})"
    finally:
        for m, writer in zip(monitors, writers, strict=True):
            m.results_writer = writer


def _env_state(env: VecEnv) -> dict[str, Any]:
    wrappers, venv = _vec_layers(env)
    states, reason = [], ""
    for wrapper in wrappers:
        keys = _wrapper_keys(wrapper)
        if keys is None:
            reason = reason or f"the state of the wrapper {type(wrapper).__name__} is unknown"
            keys = ((), ())
        states.append({"type": type(wrapper).__name__, "state": {k: getattr(wrapper, k) for k in keys[0]}})
    inner, why = _inner_env_state(venv)
    reason = reason or why

    def attr(name: str) -> list[Any] | None:
        try:
            return venv.get_attr(name)
        except (AttributeError, NotImplementedError):
            return None

    return {
        "wrappers": states,
        "type": type(venv).__name__,
        "n_envs": venv.num_envs,
        "inner": inner if not reason else None,
        "exact": not reason,
        "reason": reason,
        "np_random": attr("np_random"),  # for a resume that must start new episodes
        "t_start": attr("t_start"),  # Monitor's start time (its CSV's "t" goes on from it)
    }


def restore_env(env: VecEnv, state: dict[str, Any]) -> bool:
    """Put the checkpoint's env state back; returns whether it is exact (else the envs must be reset, and
    their random streams and the Monitors' start times go on from the checkpoint's where they can)."""
    wrappers, venv = _vec_layers(env)
    same = (
        [type(w).__name__ for w in wrappers] == [w["type"] for w in state["wrappers"]]
        and type(venv).__name__ == state["type"]
        and venv.num_envs == state["n_envs"]
    )
    if same and state["exact"] and state["inner"] is not None and _restore_inner_env(venv, state["inner"]):
        for wrapper, saved in zip(wrappers, state["wrappers"], strict=True):
            for key, value in saved["state"].items():
                setattr(wrapper, key, value)
        return True
    if same:
        for wrapper, saved in zip(wrappers, state["wrappers"], strict=True):
            kept = (_wrapper_keys(wrapper) or ((), ()))[1]
            for key in kept:
                if key in saved["state"]:
                    setattr(wrapper, key, saved["state"][key])
    for name in ("np_random", "t_start"):
        values = state.get(name)
        if values is None or len(values) != venv.num_envs:
            continue
        try:
            for i, value in enumerate(values):
                venv.set_attr(name, value, indices=[i])
        except (AttributeError, NotImplementedError):
            continue
        if name == "np_random":
            venv._reset_seeds()  # new episodes from the streams as they were, not from the run's first seeds
    return False


def _restore_inner_env(venv: VecEnv, blob: bytes) -> bool:
    from sb3_rirl.envs.vec_env import StoreVecEnv

    try:
        saved = pickle.loads(blob)
    except Exception:  # noqa: BLE001 - unreadable (e.g. a class that changed): start new episodes
        return False
    if isinstance(venv, StoreVecEnv):
        vars(venv).update(saved)
        return True
    assert isinstance(venv, DummyVecEnv)
    if len(saved) != len(venv.envs):
        return False
    for old, new in zip(venv.envs, saved, strict=True):
        old_monitors = [layer for layer in _gym_layers(old) if isinstance(layer, Monitor)]
        new_monitors = [layer for layer in _gym_layers(new) if isinstance(layer, Monitor)]
        if len(old_monitors) != len(new_monitors):
            return False
        for o, n in zip(old_monitors, new_monitors, strict=True):
            n.results_writer = o.results_writer  # the file this run appends to
    venv.envs = saved
    venv._reset_seeds()  # load() seeded the envs again for a reset that does not come
    return True


def _callback_state(callback: BaseCallback) -> dict[str, Any]:
    state: dict[str, Any] = {"type": type(callback).__name__, "n_calls": callback.n_calls}
    if isinstance(callback, EvalCallback):
        state.update(
            {k: copy.deepcopy(getattr(callback, k)) for k in _EVAL_CALLBACK_STATE if hasattr(callback, k)}
        )
    own = getattr(callback, "checkpoint_state", None)
    if callable(own):
        state["own"] = own()
    return state


def restore_callbacks(callbacks: Sequence[BaseCallback], states: Sequence[dict[str, Any]]) -> None:
    """Each callback's state at the checkpoint (matched by position and class)."""
    for callback, state in zip(callbacks, states, strict=False):
        if type(callback).__name__ != state["type"]:
            continue
        callback.n_calls = state["n_calls"]
        for key in _EVAL_CALLBACK_STATE:
            if key in state:
                setattr(callback, key, state[key])
        restore = getattr(callback, "restore_checkpoint_state", None)
        if "own" in state and callable(restore):
            restore(state["own"])


def truncate(path: Path, size: int) -> None:
    """Cut ``path`` back to ``size`` bytes (rows written after the checkpoint: that work is redone)."""
    if path.is_file() and path.stat().st_size > size:
        os.truncate(path, size)


class ResumableCheckpoint(CheckpointCallback):
    """SB3's ``CheckpointCallback`` (names ``checkpoint_<T>_steps.zip`` and
    ``checkpoint_vecnormalize_<T>_steps.pkl``, ``save_vecnormalize``) made resumable and latest-only.

    It saves at the first rollout start after every ``save_freq`` env steps (not at ``on_step``: a
    half-collected rollout is not saved by SB3, so a resume could not continue that iteration), adds
    ``checkpoint.pkl`` with what SB3's ``save`` leaves out, written last through a temporary file and
    ``os.replace`` so that a run killed at any moment keeps its previous checkpoint whole, and then removes
    the older checkpoint's files.

    :param save_freq: env steps (over all envs) between two checkpoints
    :param manager: the ExperimentManager of the run (its settings, callbacks and wall time go in the manifest)
    :param last: ``num_timesteps`` of the checkpoint the run resumed from (0 for a new run)
    """

    def __init__(self, save_freq: int, manager: Any, last: int = 0, verbose: int = 0) -> None:
        super().__init__(
            save_freq,
            manager.save_path,
            name_prefix=CHECKPOINT_PREFIX,
            save_vecnormalize=True,
            verbose=verbose,
        )
        self.manager = manager
        self.last = int(last)

    def _on_step(self) -> bool:
        return True

    def _on_rollout_start(self) -> None:
        steps = int(self.model.num_timesteps)
        if steps // self.save_freq > self.last // self.save_freq:
            self.write()
            self.last = steps

    def write(self) -> Path:
        """Write a checkpoint of the model now; returns the manifest's path."""
        model, folder = self.model, Path(self.save_path)
        self.num_timesteps = int(model.num_timesteps)  # names the files
        rng = _rng_state()  # first: nothing below draws from the streams, but be sure
        model_path = Path(self._checkpoint_path(extension="zip"))
        _replace_via_tmp(model_path, model.save)
        vec_normalize = model.get_vec_normalize_env()
        vec_path = None
        if vec_normalize is not None:
            vec_path = Path(self._checkpoint_path("vecnormalize_", extension="pkl"))
            _replace_via_tmp(vec_path, vec_normalize.save)
        env = model.get_env()
        assert env is not None, "a checkpoint is taken while training"
        manifest = {
            "version": _CHECKPOINT_VERSION,
            "num_timesteps": int(model.num_timesteps),
            "model": model_path.name,
            "vecnormalize": None if vec_path is None else vec_path.name,
            "settings": self.manager.resume_settings(),
            "meta": dict(self.manager.checkpoint_meta),
            "wall_time_s": float(self.manager.wall_time_s()),
            "rng": rng,
            "model_state": _model_state(model),
            "env": _env_state(env),
            "files": {p.name: p.stat().st_size for p in folder.glob("*monitor.csv")},
            "callbacks": [_callback_state(cb) for cb in self.manager.callbacks],
        }
        manifest_path = folder / CHECKPOINT_MANIFEST
        data = cloudpickle.dumps(manifest)
        _replace_via_tmp(manifest_path, lambda tmp: Path(tmp).write_bytes(data))
        remove_stale_checkpoints(folder, {model_path.name, *([] if vec_path is None else [vec_path.name])})
        # one line per checkpoint: the progress of a long run (rirl compare's train.log)
        if self.verbose >= 1:
            steps, total = int(model.num_timesteps), int(model._total_timesteps)
            print(
                f"{time.strftime('%Y-%m-%d %H:%M:%S')} checkpoint at {steps:,} of {total:,} steps "
                f"({100.0 * steps / max(total, 1):.1f} %), {manifest['wall_time_s']:.0f} s of training: {model_path}",
                flush=True,
            )
        return manifest_path

"""DAgger: the expert's labels for every state the learner visits (a callback), and a memory of the last
labelled rollouts that BC windows are cut from."""

from __future__ import annotations

import collections
import time
from typing import Any

import numpy as np
from sb3_contrib.common.recurrent.buffers import RecurrentDictRolloutBuffer, RecurrentRolloutBuffer
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

from sb3_rirl.cloning.losses import SequenceBatch
from sb3_rirl.demos.windows import sample_windows

__all__ = ["DaggerMemory", "DaggerRecorder"]


class DaggerRecorder(BaseCallback):
    """Asks the expert, for every observation the learner will store in the buffer, which action it would take.

    At ``on_step`` the env has already stepped, so the label queried there is for ``new_obs``, i.e. the
    buffer's *next* position; position 0 is labelled at ``on_rollout_start`` from ``_last_obs`` (or reuses the
    label queried at the previous rollout's last step, for the same state, so the expert sees each state
    once). ``labels[t, i]`` is thus the expert's action at ``buffer.observations[t, i]``.
    """

    def __init__(self, expert: Any) -> None:
        super().__init__()
        self.expert = expert
        self.labels = np.zeros((0, 0), dtype=np.float32)
        self.n_recorded = 0
        self.expert_seconds = 0.0
        self._pending: tuple[int, Any, np.ndarray] | None = None

    def _query(self, obs: Any, episode_start: np.ndarray) -> np.ndarray:
        start = time.perf_counter()
        actions, _ = self.expert.predict(obs, episode_start=np.asarray(episode_start, dtype=bool))
        self.expert_seconds += time.perf_counter() - start
        assert isinstance(self.model, OnPolicyAlgorithm), "the recorder runs inside an on-policy learn()"
        buffer = self.model.rollout_buffer
        return np.asarray(actions, dtype=np.float32).reshape(buffer.n_envs, -1)

    def _on_rollout_start(self) -> None:
        model: Any = self.model
        buffer = model.rollout_buffer
        self.labels = np.zeros((buffer.buffer_size, buffer.n_envs, buffer.action_dim), dtype=np.float32)
        self.n_recorded = 0
        pending, self._pending = self._pending, None
        if (
            pending is not None
            and pending[0] == model.num_timesteps
            and _same_obs(pending[1], model._last_obs)
        ):
            self.labels[0] = pending[2]
        else:
            self.labels[0] = self._query(model._last_obs, model._last_episode_starts)

    def _on_step(self) -> bool:
        nxt = self.n_recorded + 1
        label = self._query(self.locals["new_obs"], self.locals["dones"])
        if nxt < self.labels.shape[0]:
            self.labels[nxt] = label
        else:
            self._pending = (self.model.num_timesteps, _copy_obs(self.locals["new_obs"]), label)
        self.n_recorded += 1
        return True


def _copy_obs(obs: Any) -> Any:
    return {k: np.array(v) for k, v in obs.items()} if isinstance(obs, dict) else np.array(obs)


def _same_obs(a: Any, b: Any) -> bool:
    if isinstance(a, dict):
        return isinstance(b, dict) and all(np.array_equal(a[k], b[k]) for k in a)
    return np.array_equal(a, b)


class DaggerMemory:
    """The last ``n_rollouts`` expert-labelled rollouts, as ``(n_steps, n_envs, ...)`` arrays, and windows of them."""

    def __init__(self, n_rollouts: int) -> None:
        self.rollouts: collections.deque[dict[str, Any]] = collections.deque(maxlen=n_rollouts)
        self._stacked: dict[str, Any] | None = None

    def __len__(self) -> int:
        return len(self.rollouts)

    def add(self, buffer: RolloutBuffer, labels: np.ndarray) -> None:
        """Copy the (not yet flattened) buffer's observations, episode starts, actor LSTM states and ``labels``."""
        record: dict[str, Any] = {
            "observations": _copy_obs(buffer.observations),
            "starts": buffer.episode_starts.copy(),
            "labels": labels.copy(),
        }
        if isinstance(buffer, (RecurrentRolloutBuffer, RecurrentDictRolloutBuffer)):
            record["state"] = (buffer.hidden_states_pi.copy(), buffer.cell_states_pi.copy())
        self.rollouts.append(record)
        self._stacked = None

    def _stack(self) -> dict[str, Any]:
        """The kept rollouts stacked on a new leading axis (cached until the next ``add``)."""
        if self._stacked is None:
            first = self.rollouts[0]
            stacked: dict[str, Any] = {
                key: np.stack([r[key] for r in self.rollouts]) for key in ("starts", "labels")
            }
            obs0 = first["observations"]
            stacked["observations"] = (
                {k: np.stack([r["observations"][k] for r in self.rollouts]) for k in obs0}
                if isinstance(obs0, dict)
                else np.stack([r["observations"] for r in self.rollouts])
            )
            if "state" in first:
                stacked["state"] = tuple(np.stack([r["state"][i] for r in self.rollouts]) for i in (0, 1))
            self._stacked = stacked
        return self._stacked

    def windows(self, n: int, length: int, rng: np.random.Generator) -> SequenceBatch:
        """``n`` windows of one env, first step uniform over all kept steps, cut at episode starts and at
        the rollout's end; each starts from the actor state stored for its first step."""
        data = self._stack()
        windows = sample_windows(data["starts"], int(n), int(length), rng)
        starts = np.zeros(windows.mask.shape, dtype=np.float32)
        starts[:, 0] = windows.first(data["starts"])
        state = None
        if "state" in data:
            # (n_rollouts, n_steps, n_layers, n_envs, H) -> (n_layers, n, H)
            t0 = windows.steps[:, 0]
            h, c = (
                np.ascontiguousarray(s[windows.rollout, t0, :, windows.env].swapaxes(0, 1))
                for s in data["state"]
            )
            state = (h, c)
        obs = windows.take_obs(data["observations"])
        return SequenceBatch(obs, windows.take(data["labels"]), windows.mask, starts, state)

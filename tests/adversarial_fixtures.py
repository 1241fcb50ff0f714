"""Small shared set-up for the RIRL / IADRL / GAIL tests: tiny networks, CartPoleNoVel demonstrations."""

from __future__ import annotations

from typing import Any

import numpy as np
import rl_zoo3.import_envs  # noqa: F401  (registers the NoVel ids)
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import KVWriter, Logger

from sb3_rirl.demos import Demonstrations, record

TINY_POLICY = {"lstm_hidden_size": 8, "net_arch": [8]}
TINY_MLP_POLICY = {"net_arch": [8]}
TINY_RECURRENT_D = {
    "lstm_hidden_size": 8,
    "net_arch": [8],
    "window_length": 8,
    "batch_size": 4,
    "n_updates": 2,
}
TINY_MLP_D = {"net_arch": [8], "batch_size": 16, "n_updates": 2}
VELOCITY_MASK = np.array([1.0, 0.0, 1.0, 0.0], dtype=np.float32)


def balance(obs: np.ndarray) -> int:
    """A CartPole balancing rule on the full state (angle plus angular velocity)."""
    return int(obs[2] + 0.5 * obs[3] > 0.0)


def cartpole_demos(n_episodes: int = 3, max_steps: int = 60, seed: int = 0) -> Demonstrations:
    """Heuristic CartPole-v1 episodes stored with the velocities masked, i.e. as CartPoleNoVel-v1 data."""
    return record(
        "CartPole-v1",
        expert=balance,
        n_episodes=n_episodes,
        seed=seed,
        obs_transform=lambda obs: (obs * VELOCITY_MASK).astype(np.float32),
        env_kwargs={"max_episode_steps": max_steps},
        store_env_id="CartPoleNoVel-v1",
    )


def cartpole_env(n_envs: int = 2, seed: int = 0, max_episode_steps: int | None = None):
    env_kwargs = None if max_episode_steps is None else {"max_episode_steps": max_episode_steps}
    return make_vec_env("CartPoleNoVel-v1", n_envs=n_envs, seed=seed, env_kwargs=env_kwargs)


class CaptureWriter(KVWriter):
    """Keeps every dump of the logger."""

    def __init__(self) -> None:
        self.records: list[dict[str, Any]] = []

    def write(self, key_values: dict[str, Any], key_excluded: dict[str, Any], step: int = 0) -> None:
        self.records.append(dict(key_values))


def capture_logger(model: Any) -> CaptureWriter:
    writer = CaptureWriter()
    model.set_logger(Logger(folder=None, output_formats=[writer]))
    return writer


def make_probe(cls: type) -> type:
    """A subclass recording, per rollout, the buffer before and after relabelling and D's logits."""

    class Probe(cls):  # type: ignore[misc, valid-type]
        def _setup_model(self) -> None:
            super()._setup_model()
            self.records: list[dict[str, Any]] = []
            self._truncated: list[np.ndarray] = []

        def _update_info_buffer(self, infos: list[dict[str, Any]], dones: np.ndarray | None = None) -> None:
            super()._update_info_buffer(infos, dones)
            assert dones is not None
            flags = [
                bool(d) and bool(info.get("TimeLimit.truncated", False))
                for d, info in zip(dones, infos, strict=True)
            ]
            self._truncated.append(np.array(flags))

        def score_rollout(self, buffer: Any) -> np.ndarray:
            self._probe_logits = super().score_rollout(buffer)
            return self._probe_logits

        def relabel_rollout(self, buffer: Any) -> None:
            rec: dict[str, Any] = {
                "before": buffer.rewards.copy(),
                "advantages_before": buffer.advantages.copy(),
                "env": self._env_reward_recorder.rewards.copy(),
                "truncated": np.array(self._truncated[-buffer.buffer_size :]),
                "observations": np.array(buffer.observations),
                "actions": buffer.actions.copy(),
                "episode_starts": buffer.episode_starts.copy(),
                "values": buffer.values.copy(),
            }
            super().relabel_rollout(buffer)
            rec.update(
                after=buffer.rewards.copy(),
                logits=self._probe_logits.copy(),
                advantages=buffer.advantages.copy(),
                returns=buffer.returns.copy(),
                last_values=self._last_values().cpu().numpy().flatten(),
                last_dones=np.array(self._last_episode_starts, dtype=np.float32),
            )
            self.records.append(rec)

    Probe.__name__ = f"Probe{cls.__name__}"
    return Probe

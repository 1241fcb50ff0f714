"""Recording :class:`~sb3_rirl.demos.Demonstrations` from an expert acting in an environment."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import stable_baselines3
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv
from tqdm.auto import tqdm

import sb3_rirl
from sb3_rirl.demos.dataset import Demonstrations
from sb3_rirl.demos.spaces import describe_space, space_mismatches, to_jsonable
from sb3_rirl.experts import DEFAULT_EXPERT, env_spec, expert_names, get_expert, registered_experts
from sb3_rirl.experts import env_id as _env_id

ObsTransform = Callable[[Any], Any]
#: what record(..., store_action=) can store: the action the env stepped with, or the expert's own before its noise
STORE_ACTIONS = ("executed", "intended")
# Final-step info keys that are not per-episode statistics.
_SKIP_INFO = {
    "is_success",
    "terminal_observation",
    "TimeLimit.truncated",
    "episode",
    "final_info",
    "final_observation",
    "final_obs",
}


class _CallablePolicy:
    """SB3-style ``predict`` around a plain ``obs -> action`` callable."""

    def __init__(self, fn: Callable[[Any], Any]) -> None:
        self.fn = fn

    def predict(
        self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[Any, None]:
        return self.fn(observation), None


def _name_of(obj: Any) -> str:
    return getattr(obj, "__qualname__", None) or type(obj).__name__


def _resolve_env(
    env_or_id: str | gym.Env | VecEnv, env_kwargs: dict[str, Any] | None
) -> tuple[gym.Env | VecEnv, bool]:
    """The env to record from and whether ``record`` owns (and must close) it."""
    if isinstance(env_or_id, str):
        try:
            from sb3_rirl.envs import make_env

            return make_env(env_or_id, **(env_kwargs or {})), True
        except gym.error.Error as exc:
            raise ValueError(f"cannot make env {env_or_id!r}: {exc}") from exc
    if env_kwargs:
        raise ValueError("env_kwargs only apply when record() is given an env id, not an env instance")
    if isinstance(env_or_id, (gym.Env, VecEnv)):
        return env_or_id, False
    raise TypeError(
        f"record() needs an env id, a gymnasium Env or an SB3 VecEnv, got {type(env_or_id).__name__}"
    )


def _resolve_expert(
    expert: Any, env: gym.Env | VecEnv, env_id: str | None, seed: int, noise: float
) -> tuple[Any, str]:
    """An object with SB3 ``predict`` and its name for the metadata."""
    if expert is None or isinstance(expert, str):
        name = expert or DEFAULT_EXPERT
        factory = get_expert(env_id, name)
        if factory is None:
            raise ValueError(
                f"no expert {name!r} registered for env id {env_id!r} (ids with one: {registered_experts(name)}; "
                f"experts of this id: {expert_names(env_id)}); pass expert= (a registered name, an SB3 model or "
                "any object with predict, or a callable obs -> action)"
            )
        return factory(env, seed=seed, noise=noise), f"registered:{factory.__module__}.{_name_of(factory)}"
    if noise:
        raise ValueError(
            "noise only applies to a registered expert (expert=None or a name); add noise in your own policy"
        )
    if hasattr(expert, "predict"):
        return expert, type(expert).__name__
    if callable(expert):
        return _CallablePolicy(expert), _name_of(expert)
    raise TypeError(
        f"expert must have an SB3 predict method or be a callable obs -> action, got {type(expert).__name__}"
    )


def _intended(policy: Any, name: str, wanted: bool) -> Callable[[], Any] | None:
    """``None`` (the executed action is stored), or what reads the expert's last action before its noise
    (its ``intended_actions``, set by every expert of :mod:`sb3_rirl.experts`)."""
    if not wanted:
        return None
    if not hasattr(policy, "intended_actions"):
        raise ValueError(
            f"store_action='intended' needs an expert that keeps its actions before the noise in "
            f"intended_actions after predict; {name} does not"
        )

    def intended_action() -> Any:
        if policy.intended_actions is None:
            raise ValueError(f"{name} set no intended_actions in predict")
        return policy.intended_actions

    return intended_action


def _env_action(action: Any, space: spaces.Space, batch: int | None) -> np.ndarray:
    """The expert's action as the env expects it (clipped to Box bounds, cast to the space's dtype)."""
    assert space.shape is not None, f"{space} has no fixed shape (SB3 supports no such action space)"
    shape = space.shape if batch is None else (batch, *space.shape)
    arr = np.asarray(action)
    if arr.shape != shape and arr.size == int(np.prod(shape)):
        arr = arr.reshape(shape)  # e.g. (1, 2) from a batched predict on a single env, or (n,) vs (n, 1)
    if arr.shape != shape:
        raise ValueError(f"expert returned an action of shape {np.shape(action)}, the env needs {shape}")
    if isinstance(space, spaces.Box):
        arr = np.clip(arr, space.low, space.high)
    elif not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.bool_)):
        raise ValueError(
            f"expert returned {arr.dtype} actions for a {type(space).__name__} action space (needs integers)"
        )
    return arr.astype(space.dtype)


def _stored_obs(obs: Any, transform: ObsTransform | None, space: spaces.Space | None) -> Any:
    out = obs if transform is None else transform(obs)
    if isinstance(out, dict):
        return {k: np.array(v) for k, v in out.items()}
    out = np.array(out)
    if isinstance(space, spaces.Box):
        out = out.astype(space.dtype, copy=False)
    return out


def _index_obs(obs: Any, j: int) -> Any:
    return {k: v[j] for k, v in obs.items()} if isinstance(obs, dict) else obs[j]


def _episode_info(info: dict[str, Any], terminated: bool, truncated: bool) -> dict[str, Any]:
    """Per-episode statistics from the last step's info: success, termination and numeric scalars."""
    out: dict[str, Any] = {"terminated": bool(terminated), "truncated": bool(truncated)}
    if "is_success" in info:
        out["success"] = bool(info["is_success"])
    for key, value in info.items():
        if key in _SKIP_INFO or key in out:
            continue
        arr = np.asarray(value)
        if arr.shape == () and arr.dtype.kind in "biuf":
            out[key] = arr.item()
    return out


def _stack_infos(episode_infos: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    """Per-episode arrays of the keys every episode has (non-finite floats dropped)."""
    common = set.intersection(*(set(e) for e in episode_infos))
    out = {}
    for key in sorted(common):
        arr = np.array([e[key] for e in episode_infos])
        if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
            continue
        out[key] = arr
    return out


class _Episodes:
    """Accumulates finished episodes."""

    def __init__(self) -> None:
        self.obs: list[Any] = []
        self.final: list[Any] = []
        self.actions: list[np.ndarray] = []
        self.rewards: list[float] = []
        self.lengths: list[int] = []
        self.infos: list[dict[str, Any]] = []

    def add(
        self,
        obs: list[Any],
        actions: list[np.ndarray],
        rewards: list[float],
        final: Any,
        info: dict[str, Any],
    ) -> None:
        self.obs += obs
        self.actions += actions
        self.rewards += rewards
        self.final.append(final)
        self.lengths.append(len(actions))
        self.infos.append(info)

    @staticmethod
    def _stack(items: list[Any]) -> Any:
        if isinstance(items[0], dict):
            return {k: np.stack([x[k] for x in items]) for k in items[0]}
        return np.stack(items)

    def build(self, metadata: dict[str, Any]) -> Demonstrations:
        return Demonstrations(
            observations=self._stack(self.obs),
            actions=np.stack(self.actions),
            rewards=np.asarray(self.rewards, dtype=np.float32),
            episode_lengths=np.asarray(self.lengths, dtype=np.int64),
            final_observations=self._stack(self.final),
            infos=_stack_infos(self.infos),
            metadata=metadata,
        )


def _record_single(
    env: gym.Env,
    policy: Any,
    n_episodes: int,
    seed: int,
    deterministic: bool,
    store: Callable[[Any], Any],
    bar: Any,
    intended: Callable[[], Any] | None,
) -> _Episodes:
    eps = _Episodes()
    for i in range(n_episodes):
        obs, info = env.reset(seed=seed + i)
        state, start = None, True
        ep_obs, ep_act, ep_rew = [], [], []
        while True:
            action, state = policy.predict(
                obs, state=state, episode_start=np.array([start]), deterministic=deterministic
            )
            action = _env_action(action, env.action_space, None)
            stored = action if intended is None else _env_action(intended(), env.action_space, None)
            start = False
            ep_obs.append(store(obs))
            ep_act.append(stored)
            obs, reward, terminated, truncated, info = env.step(action)
            ep_rew.append(float(reward))
            if terminated or truncated:
                break
        eps.add(ep_obs, ep_act, ep_rew, store(obs), _episode_info(info, terminated, truncated))
        bar.update(1)
    return eps


def _record_vec(
    venv: VecEnv,
    policy: Any,
    n_episodes: int,
    seed: int,
    deterministic: bool,
    store: Callable[[Any], Any],
    bar: Any,
    intended: Callable[[], Any] | None,
) -> _Episodes:
    """Sub-env j contributes its first ``quota[j]`` episodes (fixed quotas: no bias towards short episodes)."""
    n = venv.num_envs
    quota = [n_episodes // n + (j < n_episodes % n) for j in range(n)]
    done = [0] * n
    per_env: list[list[tuple[Any, ...]]] = [[] for _ in range(n)]
    bufs: list[tuple[list[Any], list[np.ndarray], list[float]]] = [([], [], []) for _ in range(n)]
    venv.seed(seed)
    obs = venv.reset()
    state, starts = None, np.ones(n, dtype=bool)
    while any(d < q for d, q in zip(done, quota, strict=True)):
        actions, state = policy.predict(obs, state=state, episode_start=starts, deterministic=deterministic)
        actions = _env_action(actions, venv.action_space, n)
        stored = actions if intended is None else _env_action(intended(), venv.action_space, n)
        for j in range(n):
            if done[j] < quota[j]:
                bufs[j][0].append(store(_index_obs(obs, j)))
                bufs[j][1].append(stored[j])
        obs, rewards, dones, infos = venv.step(actions)
        for j in range(n):
            if done[j] >= quota[j]:
                continue
            bufs[j][2].append(float(rewards[j]))
            if dones[j]:
                if "terminal_observation" not in infos[j]:
                    raise ValueError(
                        f"{type(venv).__name__} did not put 'terminal_observation' in the info of a finished episode (SB3 VecEnv convention)"
                    )
                truncated = bool(infos[j].get("TimeLimit.truncated", False))
                final = store(infos[j]["terminal_observation"])
                per_env[j].append((*bufs[j], final, _episode_info(infos[j], not truncated, truncated)))
                bufs[j] = ([], [], [])
                done[j] += 1
                bar.update(1)
        starts = np.asarray(dones, dtype=bool)
    eps = _Episodes()
    for episodes in per_env:
        for episode in episodes:
            eps.add(*episode)
    return eps


def _env_config(env: gym.Env | VecEnv) -> Any:
    if isinstance(env, VecEnv):
        config = getattr(env, "config", None)
        if config is None:
            try:
                config = env.get_attr("config", indices=[0])[0]
            except (AttributeError, NotImplementedError):
                config = None
        return config
    return getattr(env.unwrapped, "config", None)


def _stored_space(
    env: gym.Env | VecEnv,
    obs_transform: ObsTransform | None,
    observation_space: spaces.Space | None,
    store_env_id: str | None,
    store: Callable[[Any], Any],
) -> spaces.Space:
    if observation_space is not None:
        return observation_space
    if store_env_id is not None and obs_transform is not None:
        try:
            twin = gym.make(store_env_id)
        except gym.error.Error as exc:
            raise ValueError(f"cannot make store_env_id {store_env_id!r}: {exc}") from exc
        try:
            mismatch = space_mismatches(
                describe_space(env.action_space), describe_space(twin.action_space), "action_space"
            )
            if mismatch:
                raise ValueError(
                    f"store_env_id {store_env_id!r} has a different action space: " + "; ".join(mismatch)
                )
            return twin.observation_space
        finally:
            twin.close()
    if obs_transform is None:
        return env.observation_space
    sample = store(env.observation_space.sample())
    if isinstance(sample, dict):
        raise ValueError(
            "obs_transform returning dicts needs observation_space= (or store_env_id=) to describe them"
        )
    return spaces.Box(-np.inf, np.inf, shape=sample.shape, dtype=sample.dtype)


def record(
    env_or_id: str | gym.Env | VecEnv,
    expert: Any = None,
    n_episodes: int = 10,
    seed: int = 0,
    obs_transform: ObsTransform | None = None,
    deterministic: bool = True,
    progress: bool = False,
    env_kwargs: dict[str, Any] | None = None,
    *,
    store_env_id: str | None = None,
    observation_space: spaces.Space | None = None,
    noise: float = 0.0,
    store_action: str = "executed",
    expert_name: str | None = None,
) -> Demonstrations:
    """Record ``n_episodes`` whole episodes of ``expert`` acting in ``env_or_id``.

    :param env_or_id: an env id (made with ``gym.make(id, **env_kwargs)`` and closed afterwards), a
        gymnasium Env, or an SB3 VecEnv.
    :param expert: ``None`` for the expert registered for the env id (``sb3_rirl.experts``), any object with
        SB3's ``predict`` (an SB3 model, recurrent ones included: state and ``episode_start`` are threaded
        through), or a callable ``obs -> action``. Box actions are clipped to the action space before
        stepping, and the clipped action is stored.
    :param seed: single env: episode ``i`` is reset with ``seed + i``. VecEnv: ``venv.seed(seed)`` once
        (sub-env ``j`` starts from ``seed + j``, SB3's convention); sub-env ``j`` then contributes its first
        ``n_episodes // n_envs`` (+1 for the first ``n_episodes % n_envs``) episodes, in sub-env order.
    :param obs_transform: the expert always sees the env's own observation; what is *stored* is
        ``obs_transform(obs)`` of each (single, unbatched) observation (e.g. rl_zoo3's ``MaskVelocityWrapper(...).observation`` to record a fully
        observed CartPole-v1 expert as CartPoleNoVel-v1 demonstrations).
    :param store_env_id: the id the demonstrations are for (metadata ``env_id``; default: the recording
        env's id, which is kept as ``record_env_id``). With ``obs_transform`` its observation space describes
        the stored observations (and must hold them); otherwise pass ``observation_space`` or an unbounded
        Box of the transformed shape is recorded.
    :param deterministic: passed to the expert's ``predict``.
    :param progress: show a tqdm progress bar (episodes).
    :param env_kwargs: ``gym.make`` overrides (only with an env id); recorded in the metadata.
    :param observation_space: the space of the stored (transformed) observations, when not ``store_env_id``'s.
    :param noise: action noise of the registered expert (only with ``expert=None`` or a registered name).
    :param store_action: which action is stored when the expert has noise: ``"executed"`` (the noisy action
        the env stepped with, the default) or ``"intended"`` (the expert's own action before the noise, read
        from its ``intended_actions``: DART-style labels, the expert's answer in the states its noise leads
        to). The episodes are the same either way; only the stored actions differ.
    :param expert_name: name recorded in the metadata (default: the model's class, the callable's name, or
        ``registered:<factory>``).
    :return: the episodes with metadata (env ids, env kwargs and config, both spaces, expert, seed, versions)
        and per-episode infos: ``return``, ``length``, ``terminated``, ``truncated``, ``success`` (from the
        last step's ``is_success``) and every numeric scalar of the last step's info (e.g. ``tags_read``).
    """
    if isinstance(n_episodes, bool) or not isinstance(n_episodes, (int, np.integer)) or n_episodes < 1:
        raise ValueError(f"n_episodes must be a positive integer, got {n_episodes!r}")
    if store_action not in STORE_ACTIONS:
        raise ValueError(f"store_action must be one of {STORE_ACTIONS}, got {store_action!r}")
    env, owned = _resolve_env(env_or_id, env_kwargs)
    try:
        recording_id = _env_id(env)
        policy, default_name = _resolve_expert(expert, env, recording_id, seed, noise)
        intended = _intended(policy, default_name, store_action == "intended" and bool(noise))

        def transform_only(obs: Any) -> Any:
            return _stored_obs(obs, obs_transform, None)

        space = _stored_space(env, obs_transform, observation_space, store_env_id, transform_only)

        def store(obs: Any) -> Any:
            return _stored_obs(obs, obs_transform, space)

        spec = env_spec(env)
        metadata = {
            "env_id": store_env_id or recording_id,
            "record_env_id": recording_id,
            "env_kwargs": to_jsonable(
                env_kwargs if env_kwargs is not None else (spec.kwargs if spec else {})
            ),
            "env_config": to_jsonable(_env_config(env)),
            "observation_space": describe_space(space),
            "action_space": describe_space(env.action_space),
            "expert": expert_name or default_name,
            "deterministic": bool(deterministic),
            "noise": float(noise),
            "store_action": store_action,
            "obs_transform": None if obs_transform is None else _name_of(obs_transform),
            "seed": int(seed),
            "n_episodes": int(n_episodes),
            "n_envs": env.num_envs if isinstance(env, VecEnv) else 1,
            "sb3_rirl_version": sb3_rirl.__version__,
            "gymnasium_version": gym.__version__,
            "stable_baselines3_version": stable_baselines3.__version__,
        }
        with tqdm(total=int(n_episodes), disable=not progress, desc="recording", unit="ep") as bar:
            if isinstance(env, VecEnv):
                eps = _record_vec(
                    env, policy, int(n_episodes), int(seed), deterministic, store, bar, intended
                )
            else:
                eps = _record_single(
                    env, policy, int(n_episodes), int(seed), deterministic, store, bar, intended
                )
        return eps.build(metadata)
    finally:
        if owned:
            env.close()


__all__ = ["STORE_ACTIONS", "record"]

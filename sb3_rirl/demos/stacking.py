"""Demonstrations as SB3's ``VecFrameStack`` (rl-zoo3's ``frame_stack``) shows an env's observations."""

from __future__ import annotations

import copy

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecFrameStack
from stable_baselines3.common.vec_env.stacked_observations import StackedObservations

from sb3_rirl.common.utils import Observations, map_obs
from sb3_rirl.demos.dataset import Demonstrations
from sb3_rirl.demos.spaces import describe_space

__all__ = ["frame_stacked"]


def _channels_order(stacked: StackedObservations) -> str | dict[str, str]:
    """The ``channels_order`` that builds a stacker like ``stacked`` (per key for a Dict space)."""
    subs = getattr(stacked, "sub_stacked_observations", None)
    if subs is not None:
        return {key: "first" if sub.channels_first else "last" for key, sub in subs.items()}
    return "first" if stacked.channels_first else "last"


def _concat(parts: list[Observations]) -> Observations:
    if isinstance(parts[0], dict):
        return {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}
    return np.concatenate(parts)  # type: ignore[arg-type]


def frame_stacked(demos: Demonstrations, frame_stack: VecFrameStack) -> Demonstrations:
    """``demos``, recorded on the env under ``frame_stack``, with each observation stacked as ``frame_stack``
    stacks the env's: the last ``n_stack`` observations of its episode, zeros before the episode's first.

    Every episode goes through SB3's own ``StackedObservations`` (reset at its first observation, then
    updated step by step, its final observation included), so the stacking is the wrapper's exactly.
    """
    space = frame_stack.venv.observation_space
    order = _channels_order(frame_stack.stacked_obs)
    n_stack = frame_stack.stacked_obs.n_stack
    no_done = np.zeros(1, dtype=bool)
    no_info: list[dict] = [{}]
    steps: list[Observations] = []
    finals: list[Observations] = []

    def row(obs: Observations, i: int) -> Observations:
        return map_obs(obs, lambda a: a[i : i + 1])

    def kept(obs: Observations) -> Observations:  # the stacker reuses its buffer: copy what it returns
        return map_obs(obs, np.array)

    for episode, steps_of in enumerate(demos.episode_slices):
        stacker = StackedObservations(1, n_stack, space, order)  # type: ignore[arg-type]
        steps.append(kept(stacker.reset(row(demos.observations, steps_of.start))))  # type: ignore[arg-type]
        for t in range(steps_of.start + 1, steps_of.stop):
            steps.append(kept(stacker.update(row(demos.observations, t), no_done, no_info)[0]))  # type: ignore[arg-type]
        final = row(demos.final_observations, episode)
        finals.append(kept(stacker.update(final, no_done, no_info)[0]))  # type: ignore[arg-type]
    metadata = copy.deepcopy(demos.metadata)
    metadata["observation_space"] = describe_space(frame_stack.observation_space)
    metadata["frame_stack"] = int(n_stack)
    try:
        return Demonstrations(
            _concat(steps),
            demos.actions,
            demos.rewards,
            demos.episode_lengths,
            _concat(finals),
            demos.infos,
            metadata,
        )
    except ValueError as err:
        if not _bounds_misdescribed(frame_stack.stacked_obs):
            raise
        raise ValueError(
            f"the frame-stacked demonstrations fall outside the space VecFrameStack declares ({err}). SB3's "
            "StackedObservations declares the bounds of stacked observations with np.repeat (each entry's bound "
            f"{n_stack} times in a row) while it concatenates whole observations, so where the bounds differ "
            "between entries the declared space does not describe the stacked data (the env's own stacked "
            "observations included); frame stacking is not supported for such an observation space"
        ) from err


def _bounds_misdescribed(stacked: StackedObservations) -> bool:
    """Whether ``stacked``'s declared bounds (np.repeat) differ from those of its data's layout (np.tile)."""
    subs = getattr(stacked, "sub_stacked_observations", None)
    if subs is not None:
        return any(_bounds_misdescribed(sub) for sub in subs.values())
    space, n, axis = stacked.observation_space, stacked.n_stack, stacked.repeat_axis
    assert isinstance(space, spaces.Box), "StackedObservations stacks Box and Dict spaces"
    reps = [1] * len(space.shape)
    reps[axis] = n
    return any(
        not np.array_equal(np.repeat(bound, n, axis=axis), np.tile(bound, reps), equal_nan=True)
        for bound in (space.low, space.high)
    )

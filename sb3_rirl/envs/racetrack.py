"""``RacetrackNoVel-v0``: highway-env's racetrack with a velocity-free observation.

The simulator is highway-env's own ``racetrack-v1`` (``ConnectedLaneRacetrackEnv``), configured through its
config keys (continuous steering *and* acceleration, a distance lidar, 15/5 Hz) and wrapped with gymnasium
wrappers; none of its code is copied. The observation hides every speed: the lidar's radial-speed channel is
dropped and the ego features are positions and angles only, so motion must be inferred from history.

Observation (float32, all in [-1, 1]): ``lidar_cells`` distances (``LidarObservation`` channel 0, divided by
its ``maximum_range``; world-frame sectors, sector ``k`` points at angle ``2*pi*k/cells``) followed by
:data:`EGO_FEATURES`. Reward, termination (crash or off-road) and dynamics are highway-env's; truncation
happens at ``horizon`` steps (a :class:`gymnasium.wrappers.TimeLimit`), and ``info`` gains ``distance``
(metres of progress along the track), ``on_road`` and ``is_success`` (reached the horizon uncrashed).

Heavy imports (highway-env, pygame) happen only when an env is made, so :func:`register` stays cheap.
"""

from __future__ import annotations

import bisect
import copy
from typing import Any, Protocol, SupportsFloat, cast

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.wrappers import TimeLimit

ENV_ID = "RacetrackNoVel-v0"
HORIZON = 1500
"""Policy steps per episode (300 s at 5 Hz, as highway-env's racetrack)."""

RACETRACK_CONFIG: dict[str, Any] = {
    "observation": {"type": "LidarObservation", "cells": 16, "maximum_range": 60.0, "normalize": True},
    # [acceleration, steering] in [-1, 1] -> (-5, 5) m/s^2 and (-pi/4, pi/4) rad (ContinuousAction defaults).
    # speed_range keeps the ego between 5 and 15 m/s: the racetrack reward has no progress term, so without a
    # floor the best policy would be to stop; 5 m/s is below the other car's slowest speed (6 m/s), so
    # following it is always possible.
    "action": {"type": "ContinuousAction", "longitudinal": True, "lateral": True, "speed_range": [5.0, 15.0]},
    "simulation_frequency": 15,
    "policy_frequency": 5,
    "other_vehicles": 1,
}
"""Overrides of highway-env's ``racetrack-v1`` defaults (``duration`` is derived from ``horizon``)."""

LOOKAHEAD = (10.0, 20.0, 30.0)
"""Distances [m] along the track at which the heading change of the road is previewed."""

EGO_FEATURES = (
    "cross_position",  # position across the road: -1 / +1 at the outer edge of lane 0 / lane 1
    "sin_heading_error",  # heading minus the heading of the closest lane
    "cos_heading_error",
    "sin_heading",  # world-frame heading, to relate to the world-frame lidar sectors
    "cos_heading",
    *(f"road_turn_{d:g}m" for d in LOOKAHEAD),  # heading change of the road d metres ahead, / pi
)
"""Names of the ego features appended after the lidar distances (none is a speed)."""


class TrackFrame:
    """Track coordinates on a single-loop highway-env road network: progress ``s`` and cross position ``y``.

    Edges are chained from ``start`` through their unique successors back to ``start``. ``s`` runs along
    the mean length of each edge's lanes (so both lanes map onto the same ``s``); ``y`` is the lateral
    coordinate in lane 0's frame (lane ``k``'s centre sits at ``lane_centres[k]``).

    :param network: a highway-env ``RoadNetwork`` whose graph is one loop.
    :param start: the node where ``s = 0``.
    """

    def __init__(self, network: Any, start: str = "a") -> None:
        if start not in network.graph:
            raise ValueError(f"node {start!r} is not in the road network")
        self.network = network
        self.edges: list[tuple[str, str]] = []
        node = start
        while True:
            successors = list(network.graph[node])
            if len(successors) != 1:
                raise ValueError(
                    f"node {node!r} has {len(successors)} successors; the track must be one loop"
                )
            self.edges.append((node, successors[0]))
            node = successors[0]
            if node == start:
                break
            if len(self.edges) > len(network.graph):
                raise ValueError(f"the road network does not loop back to {start!r}")
        self.index = {edge: i for i, edge in enumerate(self.edges)}
        self.ref_lengths = [
            float(np.mean([lane.length for lane in network.graph[a][b]])) for a, b in self.edges
        ]
        self.offsets = [0.0, *np.cumsum(self.ref_lengths).tolist()]
        self.length = self.offsets[-1]
        # Lateral offset of each lane's centre in lane 0's frame (measured at mid-lane).
        self._lane_offset: dict[tuple[str, str, int], float] = {}
        for a, b in self.edges:
            lanes = network.graph[a][b]
            for k, lane in enumerate(lanes):
                mid = lane.position(lane.length / 2, 0)
                self._lane_offset[(a, b, k)] = float(lanes[0].local_coordinates(mid)[1])
        self.lane_centres = [
            self._lane_offset[(*self.edges[0], k)] for k in range(len(network.graph[start][self.edges[0][1]]))
        ]
        self.half_width = float(network.graph[start][self.edges[0][1]][0].width_at(0)) / 2

    def project(self, lane_index: tuple[str, str, int], position: np.ndarray) -> tuple[float, float]:
        """``(s, y)`` of a world position, using the lane ``lane_index`` (e.g. a vehicle's closest lane)."""
        lane = self.network.get_lane(lane_index)
        longitudinal, lateral = lane.local_coordinates(position)
        i = self.index[lane_index[:2]]
        s = self.offsets[i] + longitudinal * self.ref_lengths[i] / lane.length
        return float(s) % self.length, float(lateral) + self._lane_offset[lane_index]

    def project_vehicle(self, vehicle: Any) -> tuple[float, float]:
        """``(s, y)`` of a highway-env vehicle, on its current (closest) lane."""
        return self.project(vehicle.lane_index, vehicle.position)

    def heading_at(self, s: float) -> float:
        """Heading [rad] of lane 0 at track coordinate ``s`` (taken modulo the lap length)."""
        s = s % self.length
        i = min(bisect.bisect_right(self.offsets, s) - 1, len(self.edges) - 1)
        a, b = self.edges[i]
        lane = self.network.graph[a][b][0]
        return float(lane.heading_at((s - self.offsets[i]) * lane.length / self.ref_lengths[i]))

    def signed_gap(self, s_from: float, s_to: float) -> float:
        """Progress from ``s_from`` to ``s_to``, wrapped into ``[-length/2, length/2)``."""
        return (s_to - s_from + self.length / 2) % self.length - self.length / 2


class TrackFrameCache:
    """The :class:`TrackFrame` of an env's current road (rebuilt when a reset builds a new network)."""

    def __init__(self) -> None:
        self._frame: TrackFrame | None = None

    def get(self, base_env: Any) -> TrackFrame:
        network = base_env.road.network
        if self._frame is None or self._frame.network is not network:
            self._frame = TrackFrame(network)
        return self._frame


def _wrap_to_pi(angle: float) -> float:
    return (angle + np.pi) % (2 * np.pi) - np.pi


def ego_features(vehicle: Any, frame: TrackFrame) -> np.ndarray:
    """The :data:`EGO_FEATURES` of a highway-env vehicle (positions and angles only, no speed)."""
    s, y = frame.project_vehicle(vehicle)
    road_centre = (frame.lane_centres[0] + frame.lane_centres[-1]) / 2
    road_half = (frame.lane_centres[-1] - frame.lane_centres[0]) / 2 + frame.half_width
    longitudinal, _ = vehicle.lane.local_coordinates(vehicle.position)
    heading_error = vehicle.lane.local_angle(vehicle.heading, longitudinal)
    here = frame.heading_at(s)
    turns = [_wrap_to_pi(frame.heading_at(s + d) - here) / np.pi for d in LOOKAHEAD]
    features = [
        (y - road_centre) / road_half,
        np.sin(heading_error),
        np.cos(heading_error),
        np.sin(vehicle.heading),
        np.cos(vehicle.heading),
        *turns,
    ]
    return np.clip(np.asarray(features, dtype=np.float32), -1.0, 1.0)


class _HighwayEnv(Protocol):
    """What the wrappers below read of the highway-env ``AbstractEnv`` they wrap (highway-env is untyped)."""

    config: dict[str, Any]
    observation_type: Any
    vehicle: Any
    road: Any


def _highway_base(env: gym.Env) -> _HighwayEnv:
    """``env.unwrapped``, the highway-env env (gymnasium annotates ``unwrapped`` as a plain ``Env``)."""
    return cast(_HighwayEnv, env.unwrapped)


class VelocityFreeObservation(gym.ObservationWrapper):
    """Lidar distances (speed channel dropped) + :data:`EGO_FEATURES`, flattened to a float32 ``Box``.

    :param env: a highway-env racetrack env whose observation type is ``LidarObservation``.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        obs_config = _highway_base(env).config["observation"]
        if obs_config.get("type") != "LidarObservation":
            raise ValueError(
                f"VelocityFreeObservation needs a LidarObservation, got {obs_config.get('type')!r}"
            )
        self.cells = int(_highway_base(env).observation_type.cells)
        size = self.cells + len(EGO_FEATURES)
        self.observation_space = spaces.Box(-1.0, 1.0, shape=(size,), dtype=np.float32)
        self._frames = TrackFrameCache()

    def observation(self, observation: np.ndarray) -> np.ndarray:
        base = _highway_base(self.env)
        distances = np.asarray(observation, dtype=np.float32)[:, base.observation_type.DISTANCE]
        ego = ego_features(base.vehicle, self._frames.get(base))
        return np.clip(np.concatenate([distances, ego]), -1.0, 1.0).astype(np.float32)


class RacetrackEpisode(TimeLimit):
    """Truncates at ``max_episode_steps`` and adds ``distance``, ``on_road``, ``crashed``, ``is_success`` to info.

    ``distance`` is the signed progress along the track since reset [m] (laps included), summed from per-step
    changes of the track coordinate, so it telescopes exactly. ``is_success`` is ``True`` on the step that
    reaches the horizon without a crash or leaving the road.
    """

    def __init__(self, env: gym.Env, max_episode_steps: int) -> None:
        super().__init__(env, max_episode_steps)
        self._frames = TrackFrameCache()
        self._s = 0.0
        self.distance = 0.0

    def _track_s(self) -> float:
        base = _highway_base(self.env)
        return self._frames.get(base).project_vehicle(base.vehicle)[0]

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = super().reset(**kwargs)
        self._s, self.distance = self._track_s(), 0.0
        return obs, self._add_info(info, terminated=False, truncated=False)

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = super().step(action)
        s = self._track_s()
        self.distance += self._frames.get(_highway_base(self.env)).signed_gap(self._s, s)
        self._s = s
        return obs, reward, terminated, truncated, self._add_info(info, terminated, truncated)

    def _add_info(self, info: dict[str, Any], terminated: bool, truncated: bool) -> dict[str, Any]:
        vehicle = _highway_base(self.env).vehicle
        info["crashed"] = bool(vehicle.crashed)
        info["on_road"] = bool(vehicle.on_road)
        info["distance"] = float(self.distance)
        info["is_success"] = bool(truncated and not terminated and not vehicle.crashed)
        return info


def racetrack_config(horizon: int = HORIZON, config: dict[str, Any] | None = None) -> dict[str, Any]:
    """highway-env config for :func:`make_racetrack_env`: :data:`RACETRACK_CONFIG` updated by ``config``.

    Nested dicts (``observation``, ``action``) are merged key by key. ``duration`` is set one policy step
    beyond ``horizon`` so that the :class:`TimeLimit` (exactly ``horizon`` steps) truncates, not highway-env.
    """
    if not isinstance(horizon, (int, np.integer)) or isinstance(horizon, bool) or horizon < 1:
        raise ValueError(f"horizon must be a positive int, got {horizon!r}")
    merged = copy.deepcopy(RACETRACK_CONFIG)
    for key, value in (config or {}).items():
        if key == "duration":
            raise ValueError("do not set 'duration': pass horizon (in policy steps) instead")
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key].update(value)
        else:
            merged[key] = copy.deepcopy(value)
    if merged["observation"].get("type") != "LidarObservation":
        raise ValueError(
            f"observation type must be 'LidarObservation', got {merged['observation'].get('type')!r}"
        )
    action = merged["action"]
    if action.get("type") != "ContinuousAction" or not (action.get("longitudinal") and action.get("lateral")):
        raise ValueError("action must be a ContinuousAction with longitudinal and lateral control")
    merged["duration"] = (horizon + 1) / merged["policy_frequency"]
    return merged


def make_racetrack_env(
    horizon: int = HORIZON, config: dict[str, Any] | None = None, render_mode: str | None = None
) -> gym.Env:
    """Entry point of :data:`ENV_ID`: highway-env's ``racetrack-v1`` + :class:`VelocityFreeObservation`
    + :class:`RacetrackEpisode`.

    :param horizon: policy steps per episode (truncation).
    :param config: overrides of :data:`RACETRACK_CONFIG` (highway-env config keys).
    :param render_mode: ``None``, ``"rgb_array"`` or ``"human"`` (highway-env's renderer).
    """
    from highway_env.envs.racetrack_env import ConnectedLaneRacetrackEnv

    env = ConnectedLaneRacetrackEnv(config=racetrack_config(horizon, config), render_mode=render_mode)
    return RacetrackEpisode(VelocityFreeObservation(env), max_episode_steps=horizon)


def register() -> None:
    """Register :data:`ENV_ID` with gymnasium (idempotent, imports nothing heavy)."""
    if ENV_ID not in gym.registry:
        gym.register(
            ENV_ID, entry_point="sb3_rirl.envs.racetrack:make_racetrack_env", kwargs={"horizon": HORIZON}
        )


__all__ = [
    "EGO_FEATURES",
    "ENV_ID",
    "HORIZON",
    "LOOKAHEAD",
    "RACETRACK_CONFIG",
    "RacetrackEpisode",
    "TrackFrame",
    "TrackFrameCache",
    "VelocityFreeObservation",
    "ego_features",
    "make_racetrack_env",
    "racetrack_config",
    "register",
]

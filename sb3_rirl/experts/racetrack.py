"""Scripted expert for ``RacetrackNoVel-v0``, built on highway-env's own control laws.

Lateral: :meth:`ControlledVehicle.steering_control` (lateral P -> heading reference with pursuit look-ahead
-> heading P -> slip angle -> steering) towards the centre of the chosen lane. Longitudinal: the minimum of
:meth:`ControlledVehicle.speed_control` (P control to a cruise speed) and, for each car ahead in the current
or target lane, :meth:`IDMVehicle.acceleration` (IDM gap keeping). Lane choice: stay in the closest lane, or
move to the neighbouring lane to overtake a slower car ahead when that lane is clear and freer. The laws are evaluated
on the ego's live state (privileged: ``env.unwrapped.vehicle`` and ``road``) through :class:`_EgoView`, with
distances measured along the track by :class:`~sb3_rirl.envs.racetrack.TrackFrame`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from highway_env.vehicle.behavior import IDMVehicle
from stable_baselines3.common.vec_env import VecEnv

from sb3_rirl.envs.racetrack import TrackFrame, TrackFrameCache
from sb3_rirl.experts.base import ScriptedExpert


@dataclass(frozen=True)
class RacetrackExpertParams:
    """Tuning of :class:`RacetrackController` (distances in m, speeds in m/s).

    :param cruise_speed: desired speed on a free road (IDM also caps it at the lane's speed limit, 10 m/s).
    :param overtake: whether to change lane to pass a slower car ahead.
    :param overtake_distance: bumper-to-bumper gap below which a slower car ahead is passed.
    :param overtake_speed_margin: the car ahead must be at least this much slower than ``cruise_speed``.
    :param clear_ahead: the target lane must have no car up to this far ahead (centre to centre) ...
    :param clear_behind: ... and this far behind ...
    :param overtake_gain: ... and its nearest car ahead must be at least this much farther than the current
        lane's (so the choice cannot flip back and forth between two lanes that both have a car ahead).
    :param lane_overlap: a car occupies lane ``k`` when its centre is within this distance of lane ``k``'s
        centre line (half a lane + half a car + margin).
    """

    cruise_speed: float = 10.0
    overtake: bool = True
    overtake_distance: float = 40.0
    overtake_speed_margin: float = 0.5
    clear_ahead: float = 25.0
    clear_behind: float = 20.0
    overtake_gain: float = 20.0
    lane_overlap: float = 3.75

    def __post_init__(self) -> None:
        for name in (
            "cruise_speed",
            "overtake_distance",
            "clear_ahead",
            "clear_behind",
            "overtake_gain",
            "lane_overlap",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")


class _EgoView(IDMVehicle):
    """highway-env's controller methods evaluated on another vehicle's live state (nothing is copied).

    The ego of a ``ContinuousAction`` env is a plain ``Vehicle``, which lacks the controller methods; this view
    forwards the state attributes they read and measures ``lane_distance_to`` along the track, which stays
    correct across lane segment boundaries.
    """

    def __init__(self, vehicle: Any, frame: TrackFrame, target_speed: float) -> None:  # no super().__init__
        self._vehicle = vehicle
        self._frame = frame
        self._s = frame.project_vehicle(vehicle)[0]
        self.target_speed = target_speed

    road = property(lambda self: self._vehicle.road)
    position = property(lambda self: self._vehicle.position)
    heading = property(lambda self: self._vehicle.heading)
    speed = property(lambda self: self._vehicle.speed)
    lane = property(lambda self: self._vehicle.lane)
    lane_index = property(lambda self: self._vehicle.lane_index)

    def lane_distance_to(self, other: Any, lane: Any = None) -> float:
        return self._frame.signed_gap(self._s, self._frame.project_vehicle(other)[0])


class RacetrackController:
    """Deterministic driving law for one racetrack env; stateless (the lane choice is re-derived each step)."""

    def __init__(self, params: RacetrackExpertParams | None = None) -> None:
        self.params = params or RacetrackExpertParams()
        self._frames = TrackFrameCache()

    def reset(self) -> None:
        """Nothing to forget: the controller keeps no episode state."""

    def act(self, base_env: Any) -> np.ndarray:
        """``[acceleration, steering]`` in [-1, 1] for the unwrapped highway-env ``base_env``."""
        p = self.params
        ego, frame = base_env.vehicle, self._frames.get(base_env)
        s, _ = frame.project_vehicle(ego)
        others = []
        for vehicle in base_env.road.vehicles:
            if vehicle is not ego:
                s_other, y_other = frame.project_vehicle(vehicle)
                others.append((frame.signed_gap(s, s_other), y_other, vehicle))

        def occupants(lane: int) -> list[tuple[float, Any]]:
            return [(gap, v) for gap, y, v in others if abs(y - frame.lane_centres[lane]) < p.lane_overlap]

        def leader(lane: int) -> tuple[float, Any] | None:
            ahead = [(gap, v) for gap, v in occupants(lane) if gap > 0]
            return min(ahead, key=lambda item: item[0]) if ahead else None

        edge_from, edge_to, lane = ego.lane_index
        target = lane
        lead = leader(lane)
        if (
            p.overtake
            and lead is not None
            and lead[0] - ego.LENGTH < p.overtake_distance
            and lead[1].speed < p.cruise_speed - p.overtake_speed_margin
        ):
            for other_lane in (lane - 1, lane + 1):
                if not 0 <= other_lane < len(frame.lane_centres):
                    continue
                blocked = any(-p.clear_behind < gap < p.clear_ahead for gap, _ in occupants(other_lane))
                other_lead = leader(other_lane)
                if not blocked and (other_lead is None or other_lead[0] > lead[0] + p.overtake_gain):
                    target = other_lane
                    break

        view = _EgoView(ego, frame, p.cruise_speed)
        steering = view.steering_control((edge_from, edge_to, target))
        acceleration = view.speed_control(p.cruise_speed)
        for watched in {lane, target}:
            lead = leader(watched)
            if lead is not None:
                acceleration = min(acceleration, view.acceleration(ego_vehicle=view, front_vehicle=lead[1]))
        action_type = base_env.action_type
        return np.array(
            [
                _to_unit(acceleration, action_type.acceleration_range),
                _to_unit(steering, action_type.steering_range),
            ],
            dtype=np.float32,
        )


def _to_unit(value: float, bounds: tuple[float, float]) -> float:
    """Inverse of ContinuousAction's ``lmap([-1, 1] -> bounds)``, clipped to [-1, 1]."""
    low, high = bounds
    return float(np.clip(2 * (value - low) / (high - low) - 1, -1.0, 1.0))


class RacetrackExpert(ScriptedExpert):
    """SB3-style ``predict`` for a racetrack env or a VecEnv of them, reading each sub-env's live state.

    :param env: a ``RacetrackNoVel-v0`` env (any wrappers) or a ``VecEnv`` of them. Sub-envs are read with
        ``get_attr("unwrapped")``: live objects for ``DummyVecEnv``, a fresh (slow) copy per step for
        ``SubprocVecEnv``.
    :param seed: seed of the action-noise generator (the controller itself is deterministic).
    :param noise: standard deviation of Gaussian action noise (see :class:`ScriptedExpert`).
    :param params: controller tuning.
    """

    def __init__(
        self,
        env: gym.Env | VecEnv,
        seed: int | None = None,
        noise: float = 0.0,
        params: RacetrackExpertParams | None = None,
    ) -> None:
        super().__init__(env, lambda: RacetrackController(params), seed, noise)
        for base in self._privileged():
            if not hasattr(base, "action_type") or not hasattr(base.action_type, "acceleration_range"):
                raise TypeError(
                    f"{type(base).__name__} is not a highway-env env with ContinuousAction: "
                    "the racetrack expert needs one"
                )

    def _privileged(self) -> list[Any]:
        if isinstance(self.env, VecEnv):  # i.e. self.is_vec
            return list(self.env.get_attr("unwrapped"))
        return [self.env.unwrapped]


def make_racetrack_expert(
    env: gym.Env | VecEnv,
    seed: int | None = None,
    noise: float = 0.0,
    params: RacetrackExpertParams | None = None,
) -> RacetrackExpert:
    """Expert factory registered for ``RacetrackNoVel-v0``: ``make_racetrack_expert(env, seed, noise).predict(obs)``."""
    return RacetrackExpert(env, seed=seed, noise=noise, params=params)


__all__ = ["RacetrackController", "RacetrackExpert", "RacetrackExpertParams", "make_racetrack_expert"]

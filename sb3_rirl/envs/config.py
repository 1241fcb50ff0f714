"""Typed, validated configuration of the RFID store and the registered presets.

Every number of the environment lives in :class:`StoreConfig`. ``StoreConfig(**fields)`` validates each field
and raises ``ValueError`` naming the offending field; :meth:`StoreConfig.with_overrides` applies
``gym.make(id, **overrides)``-style keyword overrides (unknown names are a ``ValueError`` too).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, field
from typing import Any

import numpy as np

# Episode limits of the presets, kept in one place. Small/Medium are meant to be about 3.5x the scripted
# expert's median episode length on that preset (see docs/environment.md); the paper preset uses the
# paper's 20,000.
MAX_STEPS: dict[str, int] = {
    "paper": 20_000,
    "medium": 1_650,
    "medium_coverage": 1_650,
    "small": 450,
    "dynamic": 20_000,
}

# Registered gymnasium ids and the preset each one builds.
ENV_IDS: dict[str, str] = {
    "RFIDStore-v0": "paper",
    "RFIDStoreMedium-v0": "medium",
    "RFIDStoreMediumCoverage-v0": "medium_coverage",
    "RFIDStoreSmall-v0": "small",
    "RFIDStoreDynamic-v0": "dynamic",
}


@dataclass(frozen=True)
class StoreConfig:
    """All parameters of one RFID store (lengths in metres, times in seconds, angles in radians)."""

    # room and objects
    room_size: float = 50.0
    n_racks: int = 40
    rack_radius: float = 0.5
    tags_per_rack: int = 10
    n_obstacles: int = 10
    obstacle_min_side: float = 1.0
    obstacle_max_side: float = 4.0
    n_shoppers: int = 0
    shopper_radius: float = 0.3
    shopper_min_speed: float = 0.5
    shopper_max_speed: float = 1.0
    # layout generation
    clearance: float = 1.5
    start_clearance: float = 0.5
    layout_attempts: int = 50
    grid_resolution: float = 0.25
    # robot
    robot_radius: float = 0.3
    dt: float = 0.25
    v_max: float = 1.0
    phi_max: float = 1.5
    # sensors
    n_rays: int = 32
    lidar_range: float = 8.0
    read_range: float = 2.0
    read_p_max: float = 0.9
    odometry: bool = True
    # coverage sensor (off by default: the paper's observation): the robot's own trail, egocentric
    coverage_sectors: int = 0
    coverage_cell: float = 1.0
    coverage_far: bool = False  # a third ring per sector: the room's floor beyond lidar range
    # reward and episode
    reward_new_tag: float = 10.0
    reward_collision: float = -1.0
    # the k-th blocked step in a row costs reward_collision * (1 + collision_escalation * (k - 1)); 0: flat
    collision_escalation: float = 0.0
    reward_step: float = -0.001
    max_steps: int = 20_000
    # rendering
    render_size: int = 600
    render_lidar: bool = True
    render_trail: bool = True
    name: str = field(default="custom", compare=False)

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.type in ("int", int):
                if isinstance(value, bool) or not isinstance(value, numbers.Integral):
                    raise ValueError(f"StoreConfig.{f.name} must be an int, got {value!r}")
                object.__setattr__(self, f.name, int(value))
            if f.type in ("float", float):
                if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
                    raise ValueError(f"StoreConfig.{f.name} must be a finite number, got {value!r}")
                object.__setattr__(self, f.name, float(value))
            if f.type in ("bool", bool):
                if not isinstance(value, (bool, np.bool_)):
                    raise ValueError(f"StoreConfig.{f.name} must be a bool, got {value!r}")
                object.__setattr__(self, f.name, bool(value))
        positive = (
            "room_size", "rack_radius", "tags_per_rack", "obstacle_min_side", "shopper_radius",
            "layout_attempts", "grid_resolution", "robot_radius", "dt", "v_max", "phi_max", "n_rays",
            "lidar_range", "read_range", "max_steps", "render_size", "coverage_cell",
        )  # fmt: skip
        for name in positive:
            if getattr(self, name) <= 0:
                raise ValueError(f"StoreConfig.{name} must be > 0, got {getattr(self, name)!r}")
        for name in (
            "n_racks",
            "n_obstacles",
            "n_shoppers",
            "clearance",
            "start_clearance",
            "shopper_min_speed",
            "coverage_sectors",
            "collision_escalation",
        ):
            if getattr(self, name) < 0:
                raise ValueError(f"StoreConfig.{name} must be >= 0, got {getattr(self, name)!r}")
        if self.n_racks < 1:
            raise ValueError(
                f"StoreConfig.n_racks must be >= 1 (there must be tags to read), got {self.n_racks}"
            )
        if self.obstacle_max_side < self.obstacle_min_side:
            raise ValueError(
                f"StoreConfig.obstacle_max_side ({self.obstacle_max_side}) must be >= obstacle_min_side "
                f"({self.obstacle_min_side})"
            )
        if self.shopper_max_speed < self.shopper_min_speed:
            raise ValueError(
                f"StoreConfig.shopper_max_speed ({self.shopper_max_speed}) must be >= shopper_min_speed "
                f"({self.shopper_min_speed})"
            )
        if self.coverage_far and not self.coverage_sectors:
            raise ValueError(
                "StoreConfig.coverage_far needs coverage_sectors > 0 (the sectors it is split into)"
            )
        if not 0.0 < self.read_p_max <= 1.0:
            raise ValueError(f"StoreConfig.read_p_max must be in (0, 1], got {self.read_p_max}")
        if self.n_obstacles and self.obstacle_max_side + 2 * self.clearance >= self.room_size:
            raise ValueError(
                f"StoreConfig.room_size ({self.room_size}) is too small for obstacle_max_side "
                f"({self.obstacle_max_side}) plus clearance ({self.clearance}) on both sides"
            )
        if 2 * (self.rack_radius + self.clearance) >= self.room_size:
            raise ValueError(
                f"StoreConfig.room_size ({self.room_size}) is too small for one rack with clearance"
            )

    @property
    def n_tags(self) -> int:
        """Total number of tags in the store."""
        return self.n_racks * self.tags_per_rack

    def with_overrides(self, **overrides: Any) -> StoreConfig:
        """A validated copy with ``overrides`` applied; an unknown field name is a ``ValueError``."""
        names = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(overrides) - names)
        if unknown:
            raise ValueError(f"unknown StoreConfig field(s) {unknown}; valid fields: {sorted(names)}")
        return dataclasses.replace(self, **overrides)

    def to_dict(self) -> dict[str, Any]:
        """The fields as a plain dict (for logging and metadata)."""
        return dataclasses.asdict(self)


_PAPER = StoreConfig(name="paper", max_steps=MAX_STEPS["paper"])
_MEDIUM = dataclasses.replace(
    _PAPER,
    name="medium",
    room_size=30.0,
    n_racks=16,
    n_obstacles=5,
    tags_per_rack=8,
    max_steps=MAX_STEPS["medium"],
)

PRESETS: dict[str, StoreConfig] = {
    # the paper's store: 50 x 50 m, 40 racks, 10 obstacles, 10 tags per rack, 20,000 steps
    "paper": _PAPER,
    "medium": _MEDIUM,
    # Medium with the coverage sensor and its far ring: the robot's own trail in the observation, 24 values
    # after the paper's 169 (the best Medium results, docs/results.md "A coverage sensor")
    "medium_coverage": dataclasses.replace(
        _MEDIUM,
        name="medium_coverage",
        coverage_sectors=8,
        coverage_far=True,
        max_steps=MAX_STEPS["medium_coverage"],
    ),
    "small": dataclasses.replace(
        _PAPER,
        name="small",
        room_size=15.0,
        n_racks=6,
        n_obstacles=2,
        tags_per_rack=5,
        max_steps=MAX_STEPS["small"],
    ),
    # the paper's store with 10 moving shoppers
    "dynamic": dataclasses.replace(_PAPER, name="dynamic", n_shoppers=10, max_steps=MAX_STEPS["dynamic"]),
}


def get_config(preset: str | StoreConfig = "paper", **overrides: Any) -> StoreConfig:
    """The config of ``preset`` (a preset name, a registered id, or a :class:`StoreConfig`) with overrides."""
    if isinstance(preset, StoreConfig):
        base = preset
    elif preset in PRESETS:
        base = PRESETS[preset]
    elif preset in ENV_IDS:
        base = PRESETS[ENV_IDS[preset]]
    else:
        raise ValueError(
            f"unknown store preset {preset!r}; choose one of {sorted(PRESETS)} or {sorted(ENV_IDS)}"
        )
    return base.with_overrides(**overrides) if overrides else base

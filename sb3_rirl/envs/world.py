"""The batched simulation core: the state of B stores of one config, stepped in one numpy pass.

Both :class:`~sb3_rirl.envs.store_env.StoreEnv` (B = 1) and :class:`~sb3_rirl.envs.vec_env.StoreVecEnv`
(B stores) are thin views of :class:`StoreWorld`, so batched and unbatched stepping agree by construction.

Randomness. Layouts are drawn at reset from the store's own ``numpy.random.Generator`` (``env.np_random``
for the single env, one generator per sub-store for the VecEnv); the same reset also draws a 64-bit key.
Per-step randomness (RFID reads, shopper waypoints) is a counter-based hash (SplitMix64) of
``(key, step, index)``, so it is vectorised over stores and tags and yet each store's stream depends only on
its own generator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_rirl.envs import geometry
from sb3_rirl.envs.config import StoreConfig
from sb3_rirl.envs.layout import Layout, generate_layout, validate_layout

# lidar classes: index into the per-ray one-hot (all-zero = no hit within range)
LIDAR_CLASSES: tuple[str, ...] = ("wall", "rack", "obstacle", "shopper")
N_LIDAR_CLASSES = len(LIDAR_CLASSES)
ODOMETRY_FIELDS: tuple[str, ...] = ("x", "y", "sin_heading", "cos_heading", "v", "omega")
INFO_KEYS: tuple[str, ...] = ("tags_read", "tags_total", "unscanned_fraction", "collisions", "is_success")


@dataclass(frozen=True)
class ObservationLayout:
    """Indices of the blocks of the flat float32 observation (see docs/environment.md)."""

    n_rays: int
    odometry: bool
    coverage_sectors: int = 0
    coverage_far: bool = False

    @property
    def lidar_distance(self) -> slice:
        """Normalised hit distance per ray (1.0 = nothing within range); ray k at angle 2*pi*k/K from heading."""
        return slice(0, self.n_rays)

    @property
    def lidar_class(self) -> slice:
        """One-hot class per ray, ray-major: element ``K + 4k + c`` is ray k, class c of LIDAR_CLASSES."""
        return slice(self.n_rays, self.n_rays * (1 + N_LIDAR_CLASSES))

    @property
    def rfid_new(self) -> int:
        """Tags read for the first time this step, divided by tags_per_rack, clipped to 1."""
        return self.n_rays * (1 + N_LIDAR_CLASSES)

    @property
    def rfid_repeat(self) -> int:
        """Already-read tags read again this step, divided by tags_per_rack, clipped to 1."""
        return self.rfid_new + 1

    @property
    def bump(self) -> int:
        """1.0 if this step's move was blocked (a collision), else 0.0."""
        return self.rfid_new + 2

    @property
    def odometry_block(self) -> slice | None:
        """x, y (start frame, / room_size), sin, cos (heading - start heading), v / v_max, omega / phi_max."""
        if not self.odometry:
            return None
        return slice(self.bump + 1, self.bump + 1 + len(ODOMETRY_FIELDS))

    @property
    def coverage(self) -> slice | None:
        """Unscanned floor around the robot: ``coverage_rings * coverage_sectors`` shares, ring-major.

        Element ``r * S + s`` is the share of the floor cells in sector ``s`` (centred on the heading + 2*pi*s/S)
        and ring ``r`` (0: < lidar_range / 2, 1: < lidar_range, 2 with ``coverage_far``: the room's cells
        beyond lidar_range) that the robot has never been within ``read_range`` of in this episode (in rings
        0-1 cells outside the room count as scanned; ``0.0`` where a sector-ring holds no cell). The robot's
        own trail, so no privileged information.
        """
        if not self.coverage_sectors:
            return None
        return slice(self.size - self.coverage_rings * self.coverage_sectors, self.size)

    @property
    def coverage_rings(self) -> int:
        """Rings of the coverage block per sector: 2, or 3 with ``coverage_far`` (0 without the sensor)."""
        return (3 if self.coverage_far else 2) if self.coverage_sectors else 0

    @property
    def size(self) -> int:
        n_odometry = len(ODOMETRY_FIELDS) if self.odometry else 0
        return self.bump + 1 + n_odometry + self.coverage_rings * self.coverage_sectors

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Elementwise (low, high) of the observation Box."""
        low = np.zeros(self.size, dtype=np.float32)
        high = np.ones(self.size, dtype=np.float32)
        if self.odometry_block is not None:
            o = self.odometry_block.start
            low[o : o + 2], high[o : o + 2] = -1.5, 1.5  # |position - start| <= sqrt(2) * room_size
            low[o + 2 :] = -1.0
        return low, high


# default layout (32 rays, odometry on): constants for readers of the flat observation
DEFAULT_OBS_LAYOUT = ObservationLayout(n_rays=32, odometry=True)
OBS_LIDAR_DISTANCE = DEFAULT_OBS_LAYOUT.lidar_distance  # 0:32
OBS_LIDAR_CLASS = DEFAULT_OBS_LAYOUT.lidar_class  # 32:160
OBS_RFID_NEW = DEFAULT_OBS_LAYOUT.rfid_new  # 160
OBS_RFID_REPEAT = DEFAULT_OBS_LAYOUT.rfid_repeat  # 161
OBS_BUMP = DEFAULT_OBS_LAYOUT.bump  # 162
OBS_ODOMETRY = DEFAULT_OBS_LAYOUT.odometry_block  # 163:169
OBS_SIZE = DEFAULT_OBS_LAYOUT.size  # 169


def _ro(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class StoreSnapshot:
    """Read-only copy of one store's privileged state (for scripted experts, evaluation and rendering)."""

    config: StoreConfig
    rack_xy: np.ndarray  # (R, 2)
    rack_radius: float
    obstacle_lo: np.ndarray  # (M, 2)
    obstacle_hi: np.ndarray  # (M, 2)
    shopper_xy: np.ndarray  # (S, 2)
    shopper_radius: float
    robot_xy: np.ndarray  # (2,)
    robot_theta: float
    robot_radius: float
    tag_xy: np.ndarray  # (R, T, 2)
    tags_read: np.ndarray  # (R, T) bool
    step: int
    max_steps: int


# cull objects out of lidar range before ray casting when at least this many stores are cast at once
# (exact either way; below this the culling's own numpy calls cost more than they save)
_CULL_MIN_ROWS = 4

# SplitMix64 constants
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)


def hash_uniform(key: np.ndarray, counter: np.ndarray) -> np.ndarray:
    """Uniform [0, 1) float64 from uint64 ``key`` and ``counter`` arrays (SplitMix64 output of key + counter*gamma)."""
    with np.errstate(over="ignore"):
        z = key + counter * _GOLDEN
        z = (z ^ (z >> np.uint64(30))) * _MIX1
        z = (z ^ (z >> np.uint64(27))) * _MIX2
        z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)


class StoreWorld:
    """State and dynamics of ``n_envs`` stores sharing one :class:`StoreConfig`."""

    def __init__(self, config: StoreConfig, n_envs: int = 1) -> None:
        if n_envs < 1:
            raise ValueError(f"n_envs must be >= 1, got {n_envs}")
        c = self.config = config
        self.n_envs = B = n_envs
        R, T, M, S = c.n_racks, c.tags_per_rack, c.n_obstacles, c.n_shoppers
        self.n_tags = N = R * T
        self.obs_layout = ObservationLayout(c.n_rays, c.odometry, c.coverage_sectors, c.coverage_far)
        low, high = self.obs_layout.bounds()
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        ang = 2 * np.pi * np.arange(c.n_rays) / c.n_rays
        self._cos_base, self._sin_base = np.cos(ang), np.sin(ang)
        z = np.zeros
        self.rack_x, self.rack_y = z((B, R)), z((B, R))
        self.box_lox, self.box_loy, self.box_hix, self.box_hiy = z((B, M)), z((B, M)), z((B, M)), z((B, M))
        self.tag_x, self.tag_y = z((B, N)), z((B, N))
        self.shop_x, self.shop_y = z((B, S)), z((B, S))
        self.goal_x, self.goal_y, self.shop_speed = z((B, S)), z((B, S)), z((B, S))
        self._not_self = ~np.tile(np.eye(S, dtype=bool), (1, 2))  # (S, 2S): a shopper vs the others, twice
        self.x, self.y, self.theta = z(B), z(B), z(B)
        self.cos_t, self.sin_t = np.ones(B), z(B)  # cos/sin of theta, cached
        self.x0, self.y0, self.theta0 = z(B), z(B), z(B)
        self.tags_read = z((B, N), dtype=bool)
        self.n_read = z(B, dtype=np.int64)
        self.steps = z(B, dtype=np.int64)
        self.collisions = z(B, dtype=np.int64)
        # blocked steps in a row (counted with collision_escalation only)
        self.blocked_run = z(B, dtype=np.int64)
        self.key = z(B, dtype=np.uint64)
        # last step's sensor values
        self.v_exec, self.omega = z(B), z(B)
        self.bump = z(B, dtype=bool)
        self.new_reads = z(B, dtype=np.int64)
        self.repeat_reads = z(B, dtype=np.int64)
        self.lidar_t = np.full((B, c.n_rays), c.lidar_range)
        self.lidar_cls = z((B, c.n_rays), dtype=np.int64)  # 0 = none, 1 + index into LIDAR_CLASSES
        if c.coverage_sectors:
            self._coverage = _CoverageGrid(c, B)

    # ------------------------------------------------------------------ reset
    def reset_env(self, i: int, rng: np.random.Generator, layout: Layout | None = None) -> None:
        """Start a new episode in store ``i``: a layout from ``rng`` (or the given one) and a fresh hash key."""
        c = self.config
        if layout is None:
            layout = generate_layout(c, rng)
        else:
            validate_layout(c, layout)
        self.key[i] = np.uint64(rng.integers(0, 2**63, dtype=np.int64))
        self.rack_x[i], self.rack_y[i] = layout.rack_xy[:, 0], layout.rack_xy[:, 1]
        self.box_lox[i], self.box_loy[i] = layout.obstacle_lo[:, 0], layout.obstacle_lo[:, 1]
        self.box_hix[i], self.box_hiy[i] = layout.obstacle_hi[:, 0], layout.obstacle_hi[:, 1]
        self.tag_x[i] = layout.tag_xy[..., 0].reshape(-1)
        self.tag_y[i] = layout.tag_xy[..., 1].reshape(-1)
        self.shop_x[i], self.shop_y[i] = layout.shopper_xy[:, 0], layout.shopper_xy[:, 1]
        # shoppers start "at their goal": they draw their first waypoint and speed on the first step
        self.goal_x[i], self.goal_y[i] = self.shop_x[i], self.shop_y[i]
        self.shop_speed[i] = c.shopper_min_speed
        self.x[i], self.y[i] = layout.robot_xy
        self.theta[i] = _wrap(np.asarray(layout.robot_theta, dtype=np.float64))
        self.x0[i], self.y0[i], self.theta0[i] = self.x[i], self.y[i], self.theta[i]
        self.cos_t[i], self.sin_t[i] = np.cos(self.theta[i]), np.sin(self.theta[i])
        self.tags_read[i] = False
        self.n_read[i] = self.steps[i] = self.collisions[i] = self.blocked_run[i] = 0
        self.v_exec[i] = self.omega[i] = 0.0
        self.bump[i] = False
        self.new_reads[i] = self.repeat_reads[i] = 0
        self._lidar(np.array([i]))
        if c.coverage_sectors:
            self._coverage.reset(i, self.x[i], self.y[i])

    # ------------------------------------------------------------------ step
    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance every store by one step; returns ``(rewards float64, terminated, truncated)`` of shape (B,)."""
        c = self.config
        a = np.clip(np.asarray(actions, dtype=np.float64).reshape(self.n_envs, 2), -1.0, 1.0)
        v = a[:, 0] * c.v_max
        omega = a[:, 1] * c.phi_max
        # translate along the current heading, then rotate (rotation is always executed)
        nx = self.x + v * c.dt * self.cos_t
        ny = self.y + v * c.dt * self.sin_t
        blocked = self._robot_blocked(nx, ny) & (v != 0.0)
        self.x = np.where(blocked, self.x, nx)
        self.y = np.where(blocked, self.y, ny)
        self.theta = _wrap(self.theta + omega * c.dt)
        self.cos_t, self.sin_t = np.cos(self.theta), np.sin(self.theta)
        self.v_exec = np.where(blocked, 0.0, v)
        self.omega = omega
        self.bump = blocked
        self.collisions += blocked
        self.steps += 1
        if c.n_shoppers:
            self._move_shoppers()
        new = self._read_tags()
        self._lidar(None)
        if c.coverage_sectors:
            self._coverage.mark(self.x, self.y)
        collision = c.reward_collision * blocked
        if c.collision_escalation:  # the run is only counted where it is priced
            self.blocked_run = np.where(blocked, self.blocked_run + 1, 0)
            collision = collision * (1.0 + c.collision_escalation * np.maximum(self.blocked_run - 1, 0))
        rewards = c.reward_new_tag * new + collision + c.reward_step
        terminated = self.n_read == self.n_tags
        truncated = self.steps >= c.max_steps
        return rewards, terminated, truncated

    def _robot_blocked(self, nx: np.ndarray, ny: np.ndarray) -> np.ndarray:
        c = self.config
        hit = geometry.discs_hit_static(
            nx[:, None], ny[:, None], c.robot_radius, c.room_size, self.rack_x, self.rack_y, c.rack_radius,
            self.box_lox, self.box_loy, self.box_hix, self.box_hiy,
        )[:, 0]  # fmt: skip
        if c.n_shoppers:
            hit |= geometry.discs_hit_discs(
                nx[:, None], ny[:, None], self.shop_x, self.shop_y, c.robot_radius + c.shopper_radius
            )[:, 0]
        return hit

    def _move_shoppers(self) -> None:
        c = self.config
        gx, gy = self.goal_x - self.shop_x, self.goal_y - self.shop_y
        dist = np.hypot(gx, gy)
        step_len = self.shop_speed * c.dt
        arrive = dist <= step_len
        scale = np.where(arrive, 1.0, step_len / np.maximum(dist, 1e-12))
        nx, ny = self.shop_x + gx * scale, self.shop_y + gy * scale
        r = c.shopper_radius
        blocked = geometry.discs_hit_static(
            nx, ny, r, c.room_size, self.rack_x, self.rack_y, c.rack_radius,
            self.box_lox, self.box_loy, self.box_hix, self.box_hiy,
        )  # fmt: skip
        blocked |= geometry.discs_hit_discs(nx, ny, self.x[:, None], self.y[:, None], r + c.robot_radius)
        # against the others' current and proposed positions: the result never overlaps whoever moves
        S = c.n_shoppers
        both_x, both_y = np.concatenate([self.shop_x, nx], axis=1), np.concatenate([self.shop_y, ny], axis=1)
        blocked |= geometry.discs_hit_discs(nx, ny, both_x, both_y, 2 * r, consider=self._not_self)
        self.shop_x = np.where(blocked, self.shop_x, nx)
        self.shop_y = np.where(blocked, self.shop_y, ny)
        renew = arrive | blocked
        if not renew.any():
            return
        # counter-based draws: skipping them on quiet steps does not shift any stream
        counter = (self.steps * (self.n_tags + 3 * S) + self.n_tags)[:, None] + np.arange(3 * S)[None, :]
        u = hash_uniform(self.key[:, None], counter.astype(np.uint64))
        span = c.room_size - 2 * r
        self.goal_x = np.where(renew, r + span * u[:, :S], self.goal_x)
        self.goal_y = np.where(renew, r + span * u[:, S : 2 * S], self.goal_y)
        speed = c.shopper_min_speed + (c.shopper_max_speed - c.shopper_min_speed) * u[:, 2 * S :]
        self.shop_speed = np.where(renew, speed, self.shop_speed)

    def _read_tags(self) -> np.ndarray:
        """Probabilistic RFID reads; updates tag state and read counters; returns new reads (B,)."""
        c = self.config
        dx = self.tag_x - self.x[:, None]
        dy = self.tag_y - self.y[:, None]
        d2 = dx * dx + dy * dy
        r2 = c.read_range * c.read_range
        b, t = np.nonzero(d2 < r2)
        if len(b) == 0:
            self.new_reads = self.repeat_reads = np.zeros(self.n_envs, dtype=np.int64)
            return self.new_reads
        p = c.read_p_max * (1.0 - d2[b, t] / r2)
        counter = (self.steps[b] * (self.n_tags + 3 * c.n_shoppers) + t).astype(np.uint64)
        read = hash_uniform(self.key[b], counter) < p
        b, t = b[read], t[read]
        was_read = self.tags_read[b, t]
        new = np.bincount(b[~was_read], minlength=self.n_envs)
        self.repeat_reads = np.bincount(b[was_read], minlength=self.n_envs)
        self.tags_read[b, t] = True
        self.new_reads = new
        self.n_read = self.n_read + new
        return new

    def _lidar(self, idx: np.ndarray | None) -> None:
        """Cast the rays of the stores ``idx`` (all when ``None``) and cache distances and classes.

        When at least ``_CULL_MIN_ROWS`` stores are cast, objects that no ray can hit within ``lidar_range``
        are culled first; this is exact (hits beyond the range are clipped anyway).
        """
        c = self.config
        sel = slice(None) if idx is None else idx
        px, py = self.x[sel], self.y[sel]
        dx, dy = geometry.ray_directions(self.cos_t[sel], self.sin_t[sel], self._cos_base, self._sin_base)
        ix, iy = geometry.inverse(dx), geometry.inverse(dy)
        t = geometry.ray_room(px, py, ix, iy, c.room_size)
        cls = np.zeros(t.shape, dtype=np.int64)  # index into LIDAR_CLASSES
        reach = c.lidar_range
        cull = t.shape[0] >= _CULL_MIN_ROWS
        circles = (
            (1, self.rack_x, self.rack_y, c.rack_radius),
            (3, self.shop_x, self.shop_y, c.shopper_radius),
        )
        for k, ox, oy, radius in circles:
            if ox.shape[1] == 0:
                continue
            cx, cy = ox[sel], oy[sel]
            if cull:
                near = geometry.nearest(
                    np.square(cx - px[:, None]) + np.square(cy - py[:, None]), (reach + radius) ** 2
                )
                if near is None:
                    continue
                cx, cy = np.take_along_axis(cx, near, 1), np.take_along_axis(cy, near, 1)
            tk = geometry.ray_circles(px, py, dx, dy, cx, cy, radius)
            closer = tk < t
            t = np.where(closer, tk, t)
            cls[closer] = k
        if c.n_obstacles:
            box: tuple[np.ndarray, ...] = (
                self.box_lox[sel],
                self.box_loy[sel],
                self.box_hix[sel],
                self.box_hiy[sel],
            )
            if cull:
                d2 = geometry.point_box_sq_distance(px[:, None], py[:, None], *box)[:, 0, :]
                near = geometry.nearest(d2, reach * reach)
                box = () if near is None else tuple(np.take_along_axis(b, near, 1) for b in box)
            if box:
                tk = geometry.ray_boxes(px, py, ix, iy, *box)
                closer = tk < t
                t = np.where(closer, tk, t)
                cls[closer] = 2
        miss = t > reach
        self.lidar_t[sel] = np.where(miss, reach, t)
        self.lidar_cls[sel] = np.where(miss, 0, cls + 1)

    # ------------------------------------------------------------------ outputs
    def observe(self, idx: np.ndarray | None = None) -> np.ndarray:
        """Observations (n, obs_size) float32 of the stores ``idx`` (all when ``None``)."""
        c = self.config
        lay = self.obs_layout
        sel = slice(None) if idx is None else idx
        lidar_t = self.lidar_t[sel]
        n = lidar_t.shape[0]
        out = np.empty((n, lay.size), dtype=np.float32)
        K = c.n_rays
        out[:, lay.lidar_distance] = lidar_t / c.lidar_range
        onehot = self.lidar_cls[sel][:, :, None] == np.arange(1, N_LIDAR_CLASSES + 1)[None, None, :]
        out[:, lay.lidar_class] = onehot.reshape(n, K * N_LIDAR_CLASSES)
        out[:, lay.rfid_new] = np.minimum(self.new_reads[sel] / c.tags_per_rack, 1.0)
        out[:, lay.rfid_repeat] = np.minimum(self.repeat_reads[sel] / c.tags_per_rack, 1.0)
        out[:, lay.bump] = self.bump[sel]
        if lay.odometry_block is not None:
            o = lay.odometry_block.start
            ddx, ddy = self.x[sel] - self.x0[sel], self.y[sel] - self.y0[sel]
            c0, s0 = np.cos(self.theta0[sel]), np.sin(self.theta0[sel])
            out[:, o] = (c0 * ddx + s0 * ddy) / c.room_size
            out[:, o + 1] = (-s0 * ddx + c0 * ddy) / c.room_size
            rel = self.theta[sel] - self.theta0[sel]
            out[:, o + 2] = np.sin(rel)
            out[:, o + 3] = np.cos(rel)
            out[:, o + 4] = self.v_exec[sel] / c.v_max
            out[:, o + 5] = self.omega[sel] / c.phi_max
        if lay.coverage is not None:
            out[:, lay.coverage] = self._coverage.observe(sel, self.x[sel], self.y[sel], self.theta[sel])
        return out

    def _info(self, n_read: int, collisions: int) -> dict[str, Any]:
        total = self.n_tags
        return {
            "tags_read": n_read,
            "tags_total": total,
            "unscanned_fraction": 1.0 - n_read / total,
            "collisions": collisions,
            "is_success": n_read == total,
        }

    def infos(self, time_limit: np.ndarray | None = None) -> list[dict[str, Any]]:
        """The per-store info dicts (keys INFO_KEYS), plus SB3's ``TimeLimit.truncated`` if ``time_limit`` is given."""
        infos = [
            self._info(r, k) for r, k in zip(self.n_read.tolist(), self.collisions.tolist(), strict=True)
        ]
        if time_limit is not None:
            for info, limit in zip(infos, time_limit.tolist(), strict=True):
                info["TimeLimit.truncated"] = limit
        return infos

    def info(self, i: int) -> dict[str, Any]:
        """The info dict of store ``i``."""
        return self._info(int(self.n_read[i]), int(self.collisions[i]))

    def snapshot(self, i: int) -> StoreSnapshot:
        """Read-only copy of store ``i``'s privileged state."""
        c = self.config
        R, T = c.n_racks, c.tags_per_rack
        return StoreSnapshot(
            config=c,
            rack_xy=_ro(np.stack([self.rack_x[i], self.rack_y[i]], axis=-1)),
            rack_radius=c.rack_radius,
            obstacle_lo=_ro(np.stack([self.box_lox[i], self.box_loy[i]], axis=-1)),
            obstacle_hi=_ro(np.stack([self.box_hix[i], self.box_hiy[i]], axis=-1)),
            shopper_xy=_ro(np.stack([self.shop_x[i], self.shop_y[i]], axis=-1)),
            shopper_radius=c.shopper_radius,
            robot_xy=_ro(np.array([self.x[i], self.y[i]])),
            robot_theta=float(self.theta[i]),
            robot_radius=c.robot_radius,
            tag_xy=_ro(np.stack([self.tag_x[i], self.tag_y[i]], axis=-1).reshape(R, T, 2)),
            tags_read=_ro(self.tags_read[i].reshape(R, T)),
            step=int(self.steps[i]),
            max_steps=c.max_steps,
        )


class _CoverageGrid:
    """Which cells (side ``coverage_cell``) of each store the robot has passed within ``read_range`` of.

    The grid is padded with cells that count as scanned (outside the room), wide enough that every cell
    within ``lidar_range`` of a robot in the room is an index into it.
    """

    def __init__(self, c: StoreConfig, n_envs: int) -> None:
        self.cell, self.read_range, self.reach = c.coverage_cell, c.read_range, c.lidar_range
        self.n_sectors = c.coverage_sectors
        n = int(math.ceil(c.room_size / c.coverage_cell))
        self.pad = int(math.ceil(max(c.lidar_range, c.read_range) / c.coverage_cell)) + 1
        self.side = n + 2 * self.pad
        outside = np.ones((self.side, self.side), dtype=bool)
        outside[self.pad : self.pad + n, self.pad : self.pad + n] = False
        self._blank = outside.reshape(-1)  # a fresh episode's grid: only the cells outside the room scanned
        self.scanned = np.tile(self._blank, (n_envs, 1))
        self._mark_offsets = self._offsets(c.read_range)
        self._view_offsets = self._offsets(c.lidar_range)
        self.far = c.coverage_far
        if self.far:  # every room cell: its flat index and centre, for the ring beyond lidar range
            i, j = (a.reshape(-1) for a in np.meshgrid(np.arange(n), np.arange(n), indexing="ij"))
            self._room_flat = (i + self.pad) * self.side + (j + self.pad)
            self._room_x, self._room_y = (i + 0.5) * self.cell, (j + 0.5) * self.cell

    def _offsets(self, radius: float) -> np.ndarray:
        """Cell offsets (K, 2) from the robot's cell whose centre can lie within ``radius`` of the robot."""
        k = int(math.ceil(radius / self.cell)) + 1
        d = np.stack(np.meshgrid(np.arange(-k, k + 1), np.arange(-k, k + 1), indexing="ij"), -1).reshape(
            -1, 2
        )
        nearest = np.maximum(np.abs(d) - 0.5, 0.0) * self.cell  # closest any point of the robot's cell gets
        return d[np.hypot(nearest[:, 0], nearest[:, 1]) < radius]

    def _cells(self, x: np.ndarray, y: np.ndarray, offsets: np.ndarray) -> tuple[np.ndarray, ...]:
        """Flat grid indices (n, K) of the cells at ``offsets`` and their centres' offsets from each robot."""
        i = np.floor(x / self.cell).astype(np.int64)[:, None] + offsets[None, :, 0]
        j = np.floor(y / self.cell).astype(np.int64)[:, None] + offsets[None, :, 1]
        dx, dy = (i + 0.5) * self.cell - x[:, None], (j + 0.5) * self.cell - y[:, None]
        return (i + self.pad) * self.side + (j + self.pad), dx, dy

    def reset(self, i: int, x: float, y: float) -> None:
        self.scanned[i] = self._blank
        self._mark_rows(np.array([i]), np.array([x]), np.array([y]))

    def mark(self, x: np.ndarray, y: np.ndarray) -> None:
        self._mark_rows(np.arange(len(x)), x, y)

    def _mark_rows(self, rows: np.ndarray, x: np.ndarray, y: np.ndarray) -> None:
        flat, dx, dy = self._cells(x, y, self._mark_offsets)
        hit = dx * dx + dy * dy < self.read_range**2
        self.scanned[np.broadcast_to(rows[:, None], hit.shape)[hit], flat[hit]] = True

    def _sector(self, dx: np.ndarray, dy: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """Sector index of each offset ``(dx, dy)`` (n, K) from robots heading ``theta`` (n,)."""
        S = self.n_sectors
        rel = np.arctan2(dy, dx) - theta[:, None] + np.pi / S  # sector 0 centred on the heading
        return np.floor(np.mod(rel, 2 * np.pi) / (2 * np.pi / S)).astype(np.int64) % S

    def observe(self, sel: Any, x: np.ndarray, y: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """The coverage block (n, rings * S) of the stores ``sel`` at poses ``(x, y, theta)``."""
        S, n, rings = self.n_sectors, len(x), 3 if self.far else 2
        scanned = self.scanned[sel]
        flat, dx, dy = self._cells(x, y, self._view_offsets)
        d2 = dx * dx + dy * dy
        bins = (
            np.arange(n)[:, None] * (rings * S)
            + (d2 >= (self.reach / 2) ** 2) * S
            + self._sector(dx, dy, theta)
        )
        seen = d2 < self.reach**2
        unscanned = ~np.take_along_axis(scanned, flat, axis=1)
        if self.far:
            fx, fy = self._room_x[None, :] - x[:, None], self._room_y[None, :] - y[:, None]
            far_bins = np.arange(n)[:, None] * (rings * S) + 2 * S + self._sector(fx, fy, theta)
            beyond = fx * fx + fy * fy >= self.reach**2
            bins, seen = np.concatenate([bins, far_bins], 1), np.concatenate([seen, beyond], 1)
            unscanned = np.concatenate([unscanned, ~scanned[:, self._room_flat]], 1)
        total = np.bincount(bins[seen], minlength=n * rings * S)
        left = np.bincount(bins[seen & unscanned], minlength=n * rings * S)
        return (left / np.maximum(total, 1)).reshape(n, rings * S)


def _wrap(theta: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (theta + np.pi) % (2 * np.pi) - np.pi

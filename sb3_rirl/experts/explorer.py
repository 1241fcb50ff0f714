"""Observation-consistent store expert ("explorer"): it knows only what the robot has sensed.

The privileged expert (:mod:`sb3_rirl.experts.store`) plans on the true map and tag states. This one is
given nothing but the observations the learner gets, one per step, plus the store's published constants
(:class:`StoreConstants`: room side, rack and robot radii, layout clearance, tags per rack, reader range,
lidar, ``dt`` and the action scale). It never sees a ``StoreSnapshot`` and keeps no reference to an env.

What it reconstructs from the observation history, per (sub-)env:

* **Pose.** With odometry (every registered preset) the observation carries the pose relative to the start
  (x, y in the start frame / room side, sin/cos of the heading change) in float32, i.e. to about 1e-6 m:
  the pose is read, not estimated. Without odometry it dead-reckons: the env's motion model (translate
  ``a0 * v_max * dt`` along the current heading unless the bump flag says the move was blocked, then turn
  ``a1 * phi_max * dt``) applied to the actions, which is exact as long as it knows the executed actions
  (its own, or the ones given to :meth:`ExplorerExpert.replay`).
* **Occupancy.** Every lidar return of class wall, rack or obstacle is a point on a surface; consecutive
  rays that hit the same class less than ``chord_max`` apart are joined (objects are convex and at least
  ``clearance`` apart, so the chord lies inside the object). The points feed a clearance grid in the start
  frame (cell ``cell``), from which path costs follow as in the privileged planner. Shopper returns are
  only used by the collision guard of the step they are seen in.
* **Racks.** Rack returns are clustered (two racks' surfaces are at least ``clearance`` apart) and each
  cluster is fitted with a circle of the known ``rack_radius`` (Gauss-Newton).
* **The room.** Wall returns on one wall are collinear: pairs of consecutive wall returns vote for the
  room's orientation; once known, the walls seen pin the room's extent (its side is a published constant),
  which bounds the planner and the search.
* **Where a rack could still hide.** A cell of the start-frame grid is *cleared* when no rack centre can
  lie in it: a ray passed within ``rack_radius`` of it unobstructed, or a surface point lies within
  ``rack_radius + clearance`` (the layout keeps racks that far from every other object and from the
  walls), or it lies outside the room's rack band. Uncleared cells are the exploration frontier.
* **Reads.** The observation counts new reads per step, not which tag. New reads are credited to the one
  mapped rack within reading range; when several are, the event stays ambiguous until all but one of its
  racks are accounted for (a rack with ``tags_per_rack`` certain reads can produce no new read).

Each step it (1) targets, by path length, the nearest mapped rack that is not finished (a ring of cells
from which every tag of the rack, whatever its phase, is within ``ring_reach``, preferring spots where no
other unfinished rack is in reading range), dwells there until the rack's certain reads reach
``tags_per_rack`` (or, when its reads were ambiguous, until ``stall_done`` steps pass without a new read),
(2) explores, when no mapped rack is unfinished, towards the nearest uncleared cell, moving closer on
each failed attempt, (3) when nothing is left to explore but the episode goes on (some tag it cannot
account for), audits every rack once by dwelling at it, and (4) then stands still. Driving is the
privileged expert's pure pursuit with a collision guard against the mapped points.

``predict`` takes every observation exactly once, in order (SB3's convention: one call per env step);
:meth:`ExplorerExpert.replay` rebuilds a sub-env's state from any observation history, so DAgger labels
can come from the learner's own trajectory.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from sb3_rirl.envs.config import StoreConfig, get_config
from sb3_rirl.envs.world import LIDAR_CLASSES, N_LIDAR_CLASSES, ObservationLayout
from sb3_rirl.experts.base import with_noise
from sb3_rirl.experts.planning import (
    Grid,
    backoff_step,
    dijkstra_to_goal,
    lookahead_point,
    pure_pursuit,
    update_stall,
)

# lidar classes as decoded from the one-hot (0 = no return within range)
WALL = 1 + LIDAR_CLASSES.index("wall")
RACK = 1 + LIDAR_CLASSES.index("rack")
OBSTACLE = 1 + LIDAR_CLASSES.index("obstacle")
SHOPPER = 1 + LIDAR_CLASSES.index("shopper")


@dataclass(frozen=True)
class StoreConstants:
    """The published constants of a store preset: what the explorer may know besides its observations.

    No layout, no tag state, no start pose: these are the numbers documented for an env id
    (``docs/environment.md``) that hold in every episode.
    """

    room_size: float
    rack_radius: float
    robot_radius: float
    shopper_radius: float
    clearance: float
    tags_per_rack: int
    read_range: float
    lidar_range: float
    n_rays: int
    dt: float
    v_max: float
    phi_max: float
    odometry: bool
    coverage_sectors: int = 0
    coverage_far: bool = False

    @property
    def obs_layout(self) -> ObservationLayout:
        """Where each feature lies in this store's flat observation."""
        return ObservationLayout(self.n_rays, self.odometry, self.coverage_sectors, self.coverage_far)

    @classmethod
    def from_config(cls, config: StoreConfig | str) -> StoreConstants:
        """The constants of a :class:`StoreConfig`, a preset name or a registered store id."""
        c = get_config(config)
        return cls(
            room_size=c.room_size,
            rack_radius=c.rack_radius,
            robot_radius=c.robot_radius,
            shopper_radius=c.shopper_radius,
            clearance=c.clearance,
            tags_per_rack=c.tags_per_rack,
            read_range=c.read_range,
            lidar_range=c.lidar_range,
            n_rays=c.n_rays,
            dt=c.dt,
            v_max=c.v_max,
            phi_max=c.phi_max,
            odometry=c.odometry,
            coverage_sectors=c.coverage_sectors,
            coverage_far=c.coverage_far,
        )


@dataclass(frozen=True)
class ExplorerParams:
    """Tuning of the explorer (lengths in metres)."""

    cell: float = 0.2  # grid cell side (map, planner and search)
    hard_margin: float = 0.06  # cells closer than robot_radius + hard_margin to a mapped surface are blocked
    preferred_clearance: float = 0.8  # cells with less clearance cost more
    penalty: float = 4.0  # cost per metre rises from 1 to 1 + penalty towards the hard clearance
    point_quantum: float = 0.02  # surface points closer than this are stored once
    chord_max: float = 1.2  # join consecutive same-class returns closer than this (< clearance)
    chord_step: float = 0.1  # spacing of the points on a chord
    ray_step: float = 0.1  # spacing of the samples of a ray's free segment that clear the search grid
    ring_reach: float = 1.6  # dwell where every tag of the rack (any phase) is within this distance
    dwell_slack: float = 0.1  # dwell while within ring_reach - rack_radius + dwell_slack of the centre
    stall_done: int = 15  # dwelling steps without a new read that finish a rack with ambiguous reads
    audit_quiet: int = 10  # dwelling steps without a new read that end the audit of a rack
    explore_radii: tuple[float, ...] = (2.4, 1.2, 0.6)  # goal distance to an uncleared cell, per attempt
    explore_replan: int = 12  # replan an exploration path at least this often (steps)
    rack_replan_shift: float = 0.15  # replan when the target rack's fitted centre moves this far
    fit_arc: float = 0.8  # a rack fit is trusted once its points span this arc (radians) and >= 3 points
    lookahead: float = 0.9  # pure-pursuit lookahead distance
    replan_cross_track: float = 0.8  # replan when this far off the path
    safety_margin: float = 0.04  # extra clearance required of every executed move
    shopper_margin: float = 0.35  # extra distance kept to shopper returns (they move up to 0.25 m a step)
    stall_replan: int = 3  # steps held up before replanning (shopper returns then block the grid)
    stall_backoff: int = 12  # steps held up before backing off
    backoff_steps: int = 4  # length of a back-off manoeuvre
    unreachable_limit: int = 5  # failed plans to a rack before it is given up
    unreachable_wait: int = 10  # steps before a plan to a rack found unreachable is tried again


@dataclass
class _Rack:
    """One mapped rack: its surface points, fitted centre and read accounting."""

    pts: np.ndarray  # (M, 2) rack returns (map frame)
    dirs: np.ndarray  # (M, 2) ray direction of each return
    centre: np.ndarray  # (2,)
    good: bool = False  # the fit is trusted (>= 3 points over fit_arc)
    reads: int = 0  # new reads certainly from this rack
    done: bool = False
    certain: bool = False  # done because reads == tags_per_rack (no new read can come from it)
    inferred: bool = False  # done after stall_done quiet dwelling steps (ambiguous reads)
    audited: bool = False
    unreachable: int = 0  # failed plans to its ring
    retry_at: int = 0  # step from which a plan to it is tried again


@dataclass
class _Plan:
    """What the controller is doing."""

    mode: str = "none"  # "rack", "explore", "audit", "idle" or "none"
    target: int | None = None  # rack index (rack and audit modes)
    target_centre: np.ndarray | None = None
    explore_cell: int | None = None  # the uncleared cell the exploration path serves
    path: np.ndarray | None = None
    progress: int = 0
    planned_at: int = 0
    need_plan: bool = True
    block_shoppers: bool = False
    quiet: int = 0  # dwelling steps without a new read
    stall: int = 0
    backoff: int = 0
    n_backoffs: int = 0


@dataclass
class _Room:
    """What is known of the room in the start frame: orientation and the wall coordinates along it."""

    theta: float | None = None  # room orientation (mod pi/2) in the map frame
    votes: list[float] = field(default_factory=list)
    lo: list[float] = field(default_factory=lambda: [-math.inf, -math.inf])  # u, v of the low walls
    hi: list[float] = field(default_factory=lambda: [math.inf, math.inf])  # u, v of the high walls
    pinned: list[bool] = field(default_factory=lambda: [False, False])


def _window(radius_cells: int) -> tuple[np.ndarray, np.ndarray]:
    """Row and column offsets of a square window of half-side ``radius_cells``."""
    r = np.arange(-radius_cells, radius_cells + 1)
    dr, dc = np.meshgrid(r, r, indexing="ij")
    return dr.ravel(), dc.ravel()


class ExplorerController:
    """The explorer for one store: :meth:`step` maps the next observation to an action in ``[-1, 1]^2``.

    All geometry lives in the *map frame*: the start frame (origin at the start position, x along the start
    heading) shifted by ``offset`` so that the grid ``[0, n * cell]^2`` covers every point of the room.
    """

    def __init__(self, constants: StoreConstants, params: ExplorerParams | None = None) -> None:
        self.c = c = constants
        self.p = p = params or ExplorerParams()
        self.obs_layout = c.obs_layout
        h = p.cell
        half = int(math.ceil((c.room_size * math.sqrt(2.0) + 1.0) / h))
        self.n = 2 * half
        self.offset = half * h
        self.centres = (np.arange(self.n) + 0.5) * h
        ang = 2.0 * np.pi * np.arange(c.n_rays) / c.n_rays
        self._base_cos, self._base_sin = np.cos(ang), np.sin(ang)
        self.hard = c.robot_radius + p.hard_margin
        self.pref = max(p.preferred_clearance, self.hard + h)
        self.cap = self.pref + h  # clearances are tracked up to this distance
        half_diag = h / math.sqrt(2.0)
        # a rack centre lies >= rack_radius + clearance from every other surface and from the walls
        self.hit_clear = c.rack_radius + c.clearance - half_diag - 1e-3
        # a rack centred within rack_radius of a free ray segment would have stopped the ray
        self.ray_clear = c.rack_radius - half_diag - 1e-3
        self._win_cap = _window(int(math.ceil(self.cap / h)))
        self._win_hit = _window(int(math.ceil(self.hit_clear / h)) + 1)
        self._win_ray = _window(int(math.ceil(self.ray_clear / h)) + 1)
        self._chord_t = np.arange(p.chord_step, p.chord_max, p.chord_step) / p.chord_max
        self._explore_w = tuple(max(int(round(radius / h)), 0) for radius in p.explore_radii)
        self.reset()

    # ------------------------------------------------------------------ episode state
    def reset(self) -> None:
        """Forget the episode: map, racks, reads and plan."""
        n2 = self.n * self.n
        self.t = 0
        self.pose: tuple[float, float, float] | None = None
        self.last_action = np.zeros(2)
        self.clr_pts = np.full(n2, self.cap, dtype=np.float32)
        self.cleared = np.zeros(n2, dtype=bool)
        self.attempts = np.zeros(n2, dtype=np.uint8)
        self.pts = np.zeros((256, 2))
        self.n_pts = 0
        self._pt_keys: set[int] = set()
        self._hit_keys: set[int] = set()
        self.wall_pts = np.zeros((256, 2))
        self.n_wall = 0
        self._wall_keys: set[int] = set()
        self.inside: list[np.ndarray] = []  # robot positions (map frame), one per 0.5 m: inside the room
        self.room = _Room()
        self._room_clear: np.ndarray | None = None
        self._region: np.ndarray | None = None
        self._start_disc: np.ndarray | None = None
        self._cand = np.zeros(n2, dtype=bool)
        self._room_dirty = True
        self.racks: list[_Rack] = []
        self.events: list[tuple[set[int], int]] = []  # ambiguous new-read events: (candidate racks, count)
        self.orphan_reads = 0  # new reads with no mapped rack in range
        self.plan = _Plan()
        self.phase = "search"  # "search", then "audit" when nothing is left to explore, then "idle"
        self._shoppers = np.zeros((0, 2))
        self._new_block = False
        self._last_scan_pose: tuple[float, float, float] | None = None
        self._grid: Grid | None = None
        self._grid_dirty = True
        self._new_reads = 0
        self._bump = False

    # ------------------------------------------------------------------ the step
    def step(self, obs: np.ndarray, executed: np.ndarray | None = None) -> np.ndarray:
        """Integrate the next observation and return the action for it.

        ``executed``: the action the env executed before this observation (only needed without odometry,
        and only if it differs from this controller's own last action).
        """
        obs = np.asarray(obs, dtype=np.float64).reshape(-1)
        if obs.size != self.obs_layout.size:
            raise ValueError(
                f"observation of size {obs.size}, the store's observations have {self.obs_layout.size}"
            )
        if executed is not None:
            self.last_action = np.clip(np.asarray(executed, dtype=np.float64).reshape(2), -1.0, 1.0)
        self._integrate(obs)
        action = self._decide()
        self.last_action = action.astype(np.float64)
        self.t += 1
        return action

    def _read_pose(self, obs: np.ndarray) -> tuple[float, float, float]:
        c, lay = self.c, self.obs_layout
        if lay.odometry_block is not None:
            o = lay.odometry_block.start
            return (
                float(obs[o]) * c.room_size + self.offset,
                float(obs[o + 1]) * c.room_size + self.offset,
                math.atan2(float(obs[o + 2]), float(obs[o + 3])),
            )
        if self.pose is None:
            return self.offset, self.offset, 0.0
        x, y, th = self.pose  # dead reckoning with the env's motion model
        a0, a1 = (float(a) for a in np.clip(self.last_action, -1.0, 1.0))
        if not self._bump:
            step = a0 * c.v_max * c.dt
            x, y = x + step * math.cos(th), y + step * math.sin(th)
        th = math.atan2(math.sin(th + a1 * c.phi_max * c.dt), math.cos(th + a1 * c.phi_max * c.dt))
        return x, y, th

    def _integrate(self, obs: np.ndarray) -> None:
        c, p, lay = self.c, self.p, self.obs_layout
        K = c.n_rays
        self._bump = bool(obs[lay.bump] > 0.5)
        x, y, th = self.pose = self._read_pose(obs)
        dist = obs[lay.lidar_distance] * c.lidar_range
        onehot = obs[lay.lidar_class].reshape(K, N_LIDAR_CLASSES)
        cls = np.where(onehot.max(axis=1) > 0.5, onehot.argmax(axis=1) + 1, 0)
        ct, st = math.cos(th), math.sin(th)
        dx = ct * self._base_cos - st * self._base_sin
        dy = st * self._base_cos + ct * self._base_sin
        ex, ey = x + dist * dx, y + dist * dy
        static = (cls == WALL) | (cls == RACK) | (cls == OBSTACLE)
        # surface points: the returns and the chords between consecutive returns of one object
        nxt = np.roll(np.arange(K), -1)
        gap = np.hypot(ex[nxt] - ex, ey[nxt] - ey)
        join = static & (cls == cls[nxt]) & (gap < p.chord_max) & (gap > p.point_quantum)
        hits = np.stack([ex[static], ey[static]], axis=1)
        chords = [hits]
        if join.any():
            k = np.flatnonzero(join)
            m = np.maximum(np.ceil(gap[k] / p.chord_step).astype(int), 1)
            frac = self._chord_t[None, :] * (p.chord_max / (m[:, None] * p.chord_step))
            frac = np.where(frac < 1.0, frac, np.nan)
            cx = ex[k, None] + frac * (ex[nxt[k], None] - ex[k, None])
            cy = ey[k, None] + frac * (ey[nxt[k], None] - ey[k, None])
            keep = np.isfinite(cx)
            chords.append(np.stack([cx[keep], cy[keep]], axis=1))
        new_pts = self._add_points(np.concatenate(chords))
        if self._bump:  # the last move was blocked: something is just ahead along the heading it was made on
            a0, a1 = float(self.last_action[0]), float(self.last_action[1])
            if lay.odometry_block is not None:
                a1 = float(obs[lay.odometry_block.start + 5])
            before = th - a1 * c.phi_max * c.dt
            reach = math.copysign(c.robot_radius + 0.01, a0)
            blocker = np.array([[x + reach * math.cos(before), y + reach * math.sin(before)]])
            new_pts = np.concatenate([new_pts, self._add_points(blocker)])
            self.plan.need_plan = True
        if len(new_pts):
            self._grid_dirty = True
            self._check_path(new_pts)
        # search-grid clearing: new surface returns, then the free segments of the rays (when the scan moved)
        self._clear_by_hits(hits)
        moved = self._last_scan_pose is None or (
            math.hypot(x - self._last_scan_pose[0], y - self._last_scan_pose[1]) > 0.01
            or abs(math.remainder(th - self._last_scan_pose[2], 2 * math.pi)) > 0.01
        )
        if moved:
            self._clear_by_rays(x, y, dx, dy, dist)
            self._last_scan_pose = (x, y, th)
        # racks
        rack = cls == RACK
        if rack.any():
            self._add_rack_hits(
                np.stack([ex[rack], ey[rack]], axis=1), np.stack([dx[rack], dy[rack]], axis=1)
            )
        # room
        wall = cls == WALL
        if not self.inside or math.hypot(x - self.inside[-1][0], y - self.inside[-1][1]) > 0.5:
            self.inside.append(np.array([x, y]))
            self._room_dirty = True
        if wall.any():
            self._add_wall_hits(ex, ey, wall, nxt)
        shop = cls == SHOPPER
        self._shoppers = np.stack([ex[shop], ey[shop]], axis=1)
        # reads
        T = c.tags_per_rack
        self._new_reads = int(round(float(obs[lay.rfid_new]) * T))
        if self._new_reads:
            self._attribute(self._new_reads, x, y)

    # ------------------------------------------------------------------ map
    def _keys(self, pts: np.ndarray) -> np.ndarray:
        q = np.floor(pts / self.p.point_quantum).astype(np.int64)
        return q[:, 0] * 1_000_003 + q[:, 1]

    def _add_points(self, pts: np.ndarray) -> np.ndarray:
        """Store the surface points not stored yet, update the clearance grid; returns the new points."""
        if len(pts) == 0:
            return pts
        keys = self._keys(pts).tolist()
        fresh = []
        for i, k in enumerate(keys):
            if k not in self._pt_keys:
                self._pt_keys.add(k)
                fresh.append(i)
        if not fresh:
            return pts[:0]
        new = pts[fresh]
        while self.n_pts + len(new) > len(self.pts):
            self.pts = np.concatenate([self.pts, np.zeros_like(self.pts)])
        self.pts[self.n_pts : self.n_pts + len(new)] = new
        self.n_pts += len(new)
        idx, d = self._window_cells(new, self._win_cap)
        np.minimum.at(self.clr_pts, idx, d.astype(np.float32))
        return new

    def _window_cells(
        self, pts: np.ndarray, window: tuple[np.ndarray, np.ndarray]
    ) -> tuple[np.ndarray, np.ndarray]:
        """Flat cell indices (P * W,) of the window around each point and the centre distances to it."""
        h, n = self.p.cell, self.n
        col = np.clip((pts[:, 0] / h).astype(np.int64), 0, n - 1)
        row = np.clip((pts[:, 1] / h).astype(np.int64), 0, n - 1)
        dr, dc = window
        rr = np.clip(row[:, None] + dr[None, :], 0, n - 1)
        cc = np.clip(col[:, None] + dc[None, :], 0, n - 1)
        d = np.hypot(self.centres[cc] - pts[:, 0:1], self.centres[rr] - pts[:, 1:2])
        return (rr * n + cc).ravel(), d.ravel()

    def _clear_by_hits(self, hits: np.ndarray) -> None:
        if len(hits) == 0:
            return
        keys = self._keys(hits).tolist()
        fresh = [i for i, k in enumerate(keys) if k not in self._hit_keys]
        if not fresh:
            return
        self._hit_keys.update(keys[i] for i in fresh)
        idx, d = self._window_cells(hits[fresh], self._win_hit)
        self.cleared[idx[d <= self.hit_clear]] = True

    def _clear_by_rays(self, x: float, y: float, dx: np.ndarray, dy: np.ndarray, dist: np.ndarray) -> None:
        step = self.p.ray_step
        s = np.arange(0.0, self.c.lidar_range, step)
        free = s[None, :] < (dist[:, None] - 0.01)
        px = (x + s[None, :] * dx[:, None])[free]
        py = (y + s[None, :] * dy[:, None])[free]
        if len(px) == 0:
            return
        idx, d = self._window_cells(np.stack([px, py], axis=1), self._win_ray)
        self.cleared[idx[d <= self.ray_clear]] = True

    def _check_path(self, new_pts: np.ndarray) -> None:
        """Replan when a new surface point comes closer than the hard clearance to the path ahead."""
        s = self.plan
        if s.path is None:
            return
        ahead = s.path[s.progress + 1 : s.progress + 40]
        if len(ahead) == 0:
            return
        d = np.hypot(ahead[:, None, 0] - new_pts[None, :, 0], ahead[:, None, 1] - new_pts[None, :, 1])
        if (d < self.hard).any():
            s.need_plan = True

    # ------------------------------------------------------------------ racks
    def _add_rack_hits(self, pts: np.ndarray, dirs: np.ndarray) -> None:
        r = self.c.rack_radius
        # a first return's centre guess (return + r * ray direction) is within r * sqrt(2) of the centre, so
        # returns of one rack lie within r + r * sqrt(2) of it, and another rack's beyond (clearance >= 1.5 m)
        join = r * (1.0 + math.sqrt(2.0)) + 0.02
        touched: set[int] = set()
        for pt, d in zip(pts, dirs, strict=True):
            j = -1
            if self.racks:
                centres = np.array([rk.centre for rk in self.racks])
                dist = np.hypot(centres[:, 0] - pt[0], centres[:, 1] - pt[1])
                j = int(np.argmin(dist))
                if dist[j] > join:
                    j = -1
            if j < 0:
                self.racks.append(_Rack(pts=pt[None].copy(), dirs=d[None].copy(), centre=pt + r * d))
                touched.add(len(self.racks) - 1)
                continue
            rk = self.racks[j]
            if np.min(np.hypot(rk.pts[:, 0] - pt[0], rk.pts[:, 1] - pt[1])) < self.p.point_quantum:
                continue
            rk.pts = np.concatenate([rk.pts, pt[None]])
            rk.dirs = np.concatenate([rk.dirs, d[None]])
            touched.add(j)
        for j in touched:
            self._fit(self.racks[j])
        if touched:
            self._grid_dirty = True

    def _fit(self, rk: _Rack) -> None:
        """Least-squares centre of a circle of radius rack_radius through the rack's returns."""
        r = self.c.rack_radius
        P = rk.pts
        if len(P) == 1:
            rk.centre = P[0] + r * rk.dirs[0]
            rk.good = False
            return
        c = (P + r * rk.dirs).mean(axis=0) if not rk.good else rk.centre.copy()
        for _ in range(12):
            d = P - c
            dist = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)
            res = dist - r
            J = -d / dist[:, None]
            A = J.T @ J
            if abs(np.linalg.det(A)) < 1e-12:
                break
            delta = -np.linalg.solve(A, J.T @ res)
            c = c + delta
            if float(np.hypot(*delta)) < 1e-9:
                break
        if np.mean(np.sum((c - P) * rk.dirs, axis=1)) < 0:  # the mirror solution (centre on the robot's side)
            c = (P + r * rk.dirs).mean(axis=0)
        rk.centre = c
        ang = np.sort(np.arctan2(P[:, 1] - c[1], P[:, 0] - c[0]))
        gaps = np.diff(np.concatenate([ang, ang[:1] + 2 * np.pi]))
        span = 2 * np.pi - float(gaps.max())
        rk.good = len(P) >= 3 and span >= self.p.fit_arc

    def _attribute(self, n_new: int, x: float, y: float) -> None:
        """Credit ``n_new`` new reads to the mapped racks that can have produced them."""
        c = self.c
        reach = c.read_range + c.rack_radius
        cands = set()
        for j, rk in enumerate(self.racks):
            if rk.certain:
                continue
            err = 0.05 if rk.good else c.rack_radius * math.sqrt(2.0)
            if math.hypot(rk.centre[0] - x, rk.centre[1] - y) < reach + err:
                cands.add(j)
        if not cands:
            self.orphan_reads += n_new
            return
        self.events.append((cands, n_new))
        self._resolve()

    def _resolve(self) -> None:
        """Credit the ambiguous events whose other candidates are accounted for (cascading)."""
        T = self.c.tags_per_rack
        changed = True
        while changed:
            changed = False
            pending = []
            for cands, n in self.events:
                cands = {j for j in cands if not self.racks[j].certain}
                if len(cands) == 1:
                    j = next(iter(cands))
                    rk = self.racks[j]
                    rk.reads = min(T, rk.reads + n)
                    if rk.reads >= T:
                        rk.certain = rk.done = True
                        changed = True
                elif cands:
                    pending.append((cands, n))
            self.events = pending

    # ------------------------------------------------------------------ room
    def _add_wall_hits(self, ex: np.ndarray, ey: np.ndarray, wall: np.ndarray, nxt: np.ndarray) -> None:
        pts = np.stack([ex[wall], ey[wall]], axis=1)
        keys = self._keys(pts).tolist()
        fresh = [i for i, k in enumerate(keys) if k not in self._wall_keys]
        if not fresh:
            return
        self._wall_keys.update(keys[i] for i in fresh)
        new = pts[fresh]
        while self.n_wall + len(new) > len(self.wall_pts):
            self.wall_pts = np.concatenate([self.wall_pts, np.zeros_like(self.wall_pts)])
        self.wall_pts[self.n_wall : self.n_wall + len(new)] = new
        self.n_wall += len(new)
        self._room_dirty = True
        room = self.room
        if room.theta is None:
            # consecutive wall returns on one wall give its direction exactly (modulo pi/2)
            k = np.flatnonzero(wall & wall[nxt])
            gx, gy = ex[nxt[k]] - ex[k], ey[nxt[k]] - ey[k]
            ok = np.hypot(gx, gy) > 0.2
            room.votes.extend(np.mod(np.arctan2(gy[ok], gx[ok]), np.pi / 2).tolist())
            if len(room.votes) >= 2:
                self._orientation()

    def _orientation(self) -> None:
        """Fix the room orientation once a direction voted for is confirmed by 3 collinear wall returns.

        A line meets the boundary of a square in at most two points unless it runs along a side, so three
        distinct wall returns on one line lie on one wall: their line gives the orientation.
        """
        room = self.room
        v = np.array(room.votes)
        diff = np.abs(np.mod(v[:, None] - v[None, :] + np.pi / 4, np.pi / 2) - np.pi / 4)
        order = np.argsort(-(diff < 1e-3).sum(axis=1))
        wall = self.wall_pts[: self.n_wall]
        tried: list[float] = []
        for best in order[:8].tolist():
            members = v[diff[best] < 1e-3]
            theta = float(np.mod(np.angle(np.mean(np.exp(4j * members))) / 4.0, np.pi / 2))
            if any(abs(math.remainder(theta - t, np.pi / 2)) < 1e-3 for t in tried):
                continue
            tried.append(theta)
            ct, st = math.cos(theta), math.sin(theta)
            for u, w in (
                (wall[:, 0] * ct + wall[:, 1] * st, -wall[:, 0] * st + wall[:, 1] * ct),
                (-wall[:, 0] * st + wall[:, 1] * ct, wall[:, 0] * ct + wall[:, 1] * st),
            ):
                group = _collinear(u, w)
                if group is not None:  # refine: the principal direction of the points on that wall
                    q = wall[group] - wall[group].mean(axis=0)
                    _, _, vt = np.linalg.svd(q, full_matrices=False)
                    room.theta = float(np.mod(math.atan2(vt[0, 1], vt[0, 0]), np.pi / 2))
                    self._room_dirty = True
                    return

    def _uv(self, pts: np.ndarray) -> np.ndarray:
        th = self.room.theta
        assert th is not None
        ct, st = math.cos(th), math.sin(th)
        return np.stack([pts[:, 0] * ct + pts[:, 1] * st, -pts[:, 0] * st + pts[:, 1] * ct], axis=1)

    def _update_room(self) -> None:
        """Wall coordinates along the room axes: pinned by a wall seen, else bounded by what is inside."""
        self._room_dirty = False
        room = self.room
        if room.theta is None or self.n_wall == 0:
            return
        L = self.c.room_size
        wall = self._uv(self.wall_pts[: self.n_wall])
        inside = self._uv(np.array(self.inside))
        changed = False
        for a in (0, 1):
            if room.pinned[a] and not (room.lo[a] < inside[:, a].min() and inside[:, a].max() < room.hi[a]):
                room.pinned[a] = False  # the robot stood outside it: never trust that wall again blindly
                room.lo[a], room.hi[a] = -math.inf, math.inf
                changed = True
            if room.pinned[a]:
                continue
            u, v = wall[:, a], wall[:, 1 - a]
            lo = hi = None
            # returns spread along one line across the axis, on the far side of the robot: a wall seen
            near = u <= u.min() + 0.005
            if u.min() < inside[:, a].min() and np.ptp(v[near]) >= 0.3:
                lo = float(u.min())
                hi = lo + L
            else:
                near = u >= u.max() - 0.005
                if u.max() > inside[:, a].max() and np.ptp(v[near]) >= 0.3:
                    hi = float(u.max())
                    lo = hi - L
            if lo is not None and hi is not None:
                room.lo[a], room.hi[a], room.pinned[a] = lo, hi, True
                changed = True
                continue
            # not pinned: the room holds every wall return and every robot position
            everything = np.concatenate([u, inside[:, a]])
            lo, hi = float(everything.max()) - L, float(everything.min()) + L
            if abs(lo - room.lo[a]) > 0.01 or abs(hi - room.hi[a]) > 0.01:
                room.lo[a], room.hi[a] = lo, hi
                changed = True
        if changed or self._room_clear is None:
            self._room_layers()

    def _room_layers(self) -> None:
        """The room's clearance over the grid and the band where rack centres can lie."""
        room, n = self.room, self.n
        gx, gy = np.meshgrid(self.centres, self.centres)  # (row = y, col = x)
        uv = self._uv(np.stack([gx.ravel(), gy.ravel()], axis=1))
        clear = np.full(n * n, np.inf)
        band = self.c.rack_radius + self.c.clearance
        region = np.ones(n * n, dtype=bool)
        for a in (0, 1):
            clear = np.minimum(clear, np.minimum(uv[:, a] - room.lo[a], room.hi[a] - uv[:, a]))
            region &= (uv[:, a] >= room.lo[a] + band) & (uv[:, a] <= room.hi[a] - band)
        self._room_clear = clear.astype(np.float32)
        self._region = region
        self._grid_dirty = True

    def room_known(self) -> bool:
        """Whether orientation and both extents of the room have been pinned from wall returns."""
        return self.room.theta is not None and all(self.room.pinned)

    # ------------------------------------------------------------------ planning
    def _clearance_grid(self) -> np.ndarray:
        clr = self.clr_pts.copy()
        r, h = self.c.rack_radius, self.p.cell
        win = _window(int(math.ceil((self.cap + r) / h)))
        good = [rk.centre for rk in self.racks if rk.good]
        if good:
            idx, d = self._window_cells(np.array(good), win)
            np.minimum.at(clr, idx, (d - r).astype(np.float32))
        if self._room_clear is not None:
            clr = np.minimum(clr, self._room_clear)
        return clr

    def _ensure_grid(self) -> Grid:
        if self._room_dirty:
            self._update_room()
        if self._grid is not None and not self._grid_dirty:
            return self._grid
        clr = self._clearance_grid()
        n = self.n
        closeness = np.clip((self.pref - clr) / (self.pref - self.hard), 0.0, 1.0)
        cost = (1.0 + self.p.penalty * closeness.astype(np.float64) ** 2).reshape(n, n)
        cost[clr.reshape(n, n) < self.hard] = np.inf
        cost[0, :] = cost[-1, :] = cost[:, 0] = cost[:, -1] = np.inf
        flat = cost.ravel()
        self._grid = Grid(
            cell=self.p.cell,
            nx=n,
            ny=n,
            clearance=clr.reshape(n, n),
            cost=flat.tolist(),
            free=np.isfinite(flat),
        )
        self._grid_dirty = False
        return self._grid

    def _ring_cells(self, grid: Grid, j: int, others: list[int]) -> np.ndarray:
        """Free cells around rack ``j`` from which all its tags are within ring_reach (exclusive ones first)."""
        c, p = self.c, self.p
        centre = self.racks[j].centre
        outer = p.ring_reach - c.rack_radius
        cells = grid.cells_near(float(centre[0]), float(centre[1]), outer)
        if len(cells) == 0 or not others:
            return cells
        pts = grid.centres(cells)
        oc = np.array([self.racks[k].centre for k in others])
        d = np.hypot(pts[:, None, 0] - oc[None, :, 0], pts[:, None, 1] - oc[None, :, 1])
        exclusive = (d > c.read_range + c.rack_radius + 0.05).all(axis=1)
        return cells[exclusive] if exclusive.any() else cells

    def _candidates(self) -> np.ndarray:
        """Flat bool mask of the cells where an unmapped rack centre could still lie (and may be sought)."""
        cand = ~self.cleared & (self.attempts < len(self.p.explore_radii))
        if self._region is not None:
            return cand & self._region
        if (
            self._start_disc is None
        ):  # orientation unknown: the room lies within room_size * sqrt(2) of the start
            g = self.centres - self.offset
            gx, gy = np.meshgrid(g, g)
            self._start_disc = (
                np.hypot(gx, gy) <= self.c.room_size * math.sqrt(2.0) - self.c.clearance
            ).ravel()
        return cand & self._start_disc

    def _explore_goal(self, grid: Grid) -> np.ndarray:
        """Goal mask (flat bool): free cells within the attempt's radius (Chebyshev) of a candidate cell."""
        n = self.n
        cand = self._cand = self._candidates()
        goal = np.zeros(n * n, dtype=bool)
        for k, w in enumerate(self._explore_w):
            level = (cand & (self.attempts == k)).reshape(n, n)
            if not level.any():
                continue
            ii = np.zeros((n + 1, n + 1), dtype=np.int32)
            ii[1:, 1:] = np.cumsum(np.cumsum(level, axis=0, dtype=np.int32), axis=1)
            lo = np.clip(np.arange(n) - w, 0, n)
            hi = np.clip(np.arange(n) + w + 1, 0, n)
            box = ii[hi][:, hi] - ii[lo][:, hi] - ii[hi][:, lo] + ii[lo][:, lo]
            goal |= box.ravel() > 0
        return goal & grid.free

    def _near_candidates(self, row: int, col: int) -> tuple[np.ndarray, np.ndarray]:
        """Candidate cells whose attempt radius (Chebyshev, in cells) reaches cell ``(row, col)``, and distances."""
        n = self.n
        w = max(self._explore_w)
        r0, r1, c0, c1 = max(row - w, 0), min(row + w + 1, n), max(col - w, 0), min(col + w + 1, n)
        rows, cols = np.mgrid[r0:r1, c0:c1]
        idx = (rows * n + cols).ravel()
        cheb = np.maximum(np.abs(rows - row), np.abs(cols - col)).ravel()
        att = self.attempts[idx]
        limit = np.array(self._explore_w + (-1,))[np.minimum(att, len(self._explore_w))]
        ok = self._cand[idx] & (cheb <= limit)
        return idx[ok], np.hypot(rows.ravel() - row, cols.ravel() - col)[ok]

    def _plan(self) -> None:
        s, p = self.plan, self.p
        s.need_plan = False
        s.planned_at = self.t
        grid = self._ensure_grid()
        x, y, _ = self.pose or (0.0, 0.0, 0.0)
        source = grid.index(x, y)
        blocked = self._shopper_cells(grid) if s.block_shoppers else None
        s.block_shoppers = False
        s.path, s.target, s.explore_cell = None, None, None
        if self.phase == "audit" and self._open_racks(search=True):
            self.phase = "search"  # a rack mapped during the audit
        # 1. the nearest unfinished mapped rack (in the audit: the nearest rack not audited yet)
        auditing = self.phase == "audit"
        open_racks = self._open_racks(search=not auditing)
        if open_racks:
            goal = bytearray(grid.nx * grid.ny)
            owner: dict[int, int] = {}
            unfinished = [j for j, rk in enumerate(self.racks) if not rk.certain]
            for j in open_racks:
                for cell in self._ring_cells(grid, j, [k for k in unfinished if k != j]).tolist():
                    goal[cell] = 1
                    owner.setdefault(cell, j)
            path = self._search(grid, source, goal, blocked)
            if path is not None:
                s.mode = "audit" if auditing else "rack"
                s.target = owner[path[-1]]
                s.target_centre = self.racks[s.target].centre.copy()
                self._set_path(grid, path)
                return
            for j in open_racks:  # no ring reachable now: retry later, give up after unreachable_limit tries
                rk = self.racks[j]
                rk.unreachable += 1
                rk.retry_at = self.t + p.unreachable_wait
                if rk.unreachable >= p.unreachable_limit:
                    rk.done = rk.audited = True
        if self.phase == "search":
            # 2. explore towards the nearest cell where a rack could still be
            mask = self._explore_goal(grid)
            path = None
            if mask.any():
                path = self._search(grid, source, bytearray(mask.astype(np.uint8).tobytes()), blocked)
            if path is not None:
                s.mode = "explore"
                near, dist = self._near_candidates(*divmod(path[-1], self.n))
                s.explore_cell = int(near[np.argmin(dist)]) if len(near) else None
                self._set_path(grid, path)
                return
            if not any(rk.retry_at > self.t and not rk.done for rk in self.racks):
                # 3. nothing left to explore, yet the episode goes on: audit every rack once
                self.phase = "audit"
                s.mode, s.need_plan = "none", bool(self.racks)
                return
        if self.phase == "audit" and not open_racks:
            self.phase = "idle"
        s.mode = "idle" if self.phase == "idle" else "none"

    def _open_racks(self, search: bool) -> list[int]:
        """Racks to visit now: unfinished ones (search) or not yet audited ones (audit), not waiting for a retry."""
        return [
            j
            for j, rk in enumerate(self.racks)
            if (not rk.done if search else not rk.audited) and rk.retry_at <= self.t
        ]

    def _search(self, grid: Grid, source: int, goal: bytearray, blocked: set[int] | None) -> list[int] | None:
        path = dijkstra_to_goal(grid, source, goal, blocked)
        if path is None and blocked:
            path = dijkstra_to_goal(grid, source, goal)
        return path

    def _set_path(self, grid: Grid, path: list[int]) -> None:
        s = self.plan
        x, y, _ = self.pose or (0.0, 0.0, 0.0)
        pts = grid.centres(np.asarray(path))
        pts[0] = (x, y)
        s.path = pts
        s.progress = 0
        s.quiet = 0

    def _shopper_cells(self, grid: Grid) -> set[int]:
        radius = self.c.shopper_radius * 2 + self.c.robot_radius + 0.25
        cells: set[int] = set()
        for sx, sy in self._shoppers.tolist():
            cells.update(grid.cells_near(sx, sy, radius).tolist())
        return cells

    # ------------------------------------------------------------------ deciding
    def _decide(self) -> np.ndarray:
        s, p = self.plan, self.p
        x, y, _ = self.pose or (0.0, 0.0, 0.0)
        if s.mode in ("rack", "audit") and s.target is not None:
            rk = self.racks[s.target]
            finished = rk.audited if s.mode == "audit" else rk.done
            shift = 0.0 if s.target_centre is None else float(np.hypot(*(rk.centre - s.target_centre)))
            if finished or shift > p.rack_replan_shift:
                s.need_plan = True
            if s.mode == "audit" and self._open_racks(search=True):
                s.need_plan = True
        elif s.mode == "explore":
            if self._open_racks(search=True):
                s.need_plan = True  # a rack was mapped (or is due for a retry): racks come first
            elif (
                s.explore_cell is None
                or self.cleared[s.explore_cell]
                or self.t - s.planned_at >= p.explore_replan
            ):
                s.need_plan = True
        elif s.mode == "idle":
            if not self._open_racks(search=True):
                return np.zeros(2, dtype=np.float32)
            self.phase, s.need_plan = "search", True
        if s.backoff > 0:
            return self._backoff()
        if s.mode in ("rack", "audit") and not s.need_plan:
            dwell = self._dwell()
            if dwell is not None:
                return dwell
        for _ in range(4):  # a plan can end at once (the target turns out done, a failed exploration spot)
            if not (s.need_plan or s.path is None) or s.mode == "idle":
                break
            self._plan()
            if s.mode in ("rack", "audit"):
                dwell = self._dwell()
                if dwell is not None:
                    return dwell
            elif s.mode == "explore" and s.path is not None and len(s.path) <= 1:
                self._explore_failed()
                s.need_plan = True
        if s.path is None or s.mode not in ("rack", "audit", "explore"):
            return np.zeros(2, dtype=np.float32)
        if s.mode == "explore" and s.progress >= len(s.path) - 2:
            end = s.path[-1]
            if math.hypot(end[0] - x, end[1] - y) < 0.5 * p.cell:
                self._explore_failed()  # at the spot and its cell is still not cleared
                s.need_plan = True
                return np.zeros(2, dtype=np.float32)
        return self._follow()

    def _explore_failed(self) -> None:
        """At an exploration spot and its cell is still uncleared: approach the cells served from here closer."""
        x, y, _ = self.pose or (0.0, 0.0, 0.0)
        h = self.p.cell
        self._cand = self._candidates()
        near, _ = self._near_candidates(int(y / h), int(x / h))
        self.attempts[near] += 1
        cell = self.plan.explore_cell
        if cell is not None and cell not in set(near.tolist()) and self._cand[cell]:
            self.attempts[cell] += 1

    def _dwell(self) -> np.ndarray | None:
        """Stand still while the target rack's tags are all within reach; finish it when its reads say so."""
        s, c, p = self.plan, self.c, self.p
        assert s.target is not None
        rk = self.racks[s.target]
        x, y, _ = self.pose or (0.0, 0.0, 0.0)
        rho = math.hypot(rk.centre[0] - x, rk.centre[1] - y)
        if rho > p.ring_reach - c.rack_radius + p.dwell_slack:
            if s.path is not None and s.progress >= len(s.path) - 1:
                s.need_plan = True  # at the path end but out of reach (the fit moved)
            return None
        s.stall = 0
        s.quiet = 0 if self._new_reads else s.quiet + 1
        if s.mode == "audit":
            if s.quiet >= p.audit_quiet:
                rk.audited = True
                s.need_plan = True
                return None
        elif s.quiet >= (p.stall_done if rk.good else 2 * p.stall_done):
            rk.done = rk.inferred = True
            s.need_plan = True
            return None
        return np.zeros(2, dtype=np.float32)

    # ------------------------------------------------------------------ driving
    def _follow(self) -> np.ndarray:
        s, c, p = self.plan, self.c, self.p
        x, y, th = self.pose or (0.0, 0.0, 0.0)
        assert s.path is not None
        target, s.progress, cross = lookahead_point(s.path, s.progress, x, y, p.lookahead)
        if cross > p.replan_cross_track:
            s.need_plan = True
        end = s.path[-1]
        remaining = math.hypot(end[0] - x, end[1] - y)
        a0, a1 = pure_pursuit(x, y, th, target, remaining, c.v_max, c.phi_max, c.dt)
        return self._guard(a0, a1)

    def _backoff(self) -> np.ndarray:
        return self._guard(*backoff_step(self.plan), count_stall=False)

    def _guard(self, a0: float, a1: float, count_stall: bool = True) -> np.ndarray:
        """Scale the speed down until the move keeps clear of everything mapped (rotation is always safe)."""
        s, p = self.plan, self.p
        wanted = abs(a0) > 1e-3
        if wanted:
            scales = np.array([1.0, 0.5, 0.25])
            safe = self._moves_safe(a0 * scales)
            a0 = float(a0 * scales[int(np.argmax(safe))]) if safe.any() else 0.0
        update_stall(s, p, wanted, a0 == 0.0 or self._bump, count_stall)
        return np.array([a0, a1], dtype=np.float32)

    def _moves_safe(self, a0s: np.ndarray) -> np.ndarray:
        """Per forward command, whether its end position keeps clear (or gets no closer to what is near)."""
        c, p = self.c, self.p
        x, y, th = self.pose or (0.0, 0.0, 0.0)
        step = a0s * c.v_max * c.dt
        qx = np.concatenate([[x], x + step * math.cos(th)])
        qy = np.concatenate([[y], y + step * math.sin(th)])
        clr = self._clearance_at(qx, qy)
        need = c.robot_radius + p.safety_margin
        return ~((clr[1:] < need) & (clr[1:] < clr[0]))

    def _clearance_at(self, qx: np.ndarray, qy: np.ndarray) -> np.ndarray:
        """Distance from each query point to the nearest mapped surface (points, fitted racks, room, shoppers)."""
        c, p = self.c, self.p
        x, y, _ = self.pose or (0.0, 0.0, 0.0)
        out = np.full(len(qx), np.inf)
        pts = self.pts[: self.n_pts]
        near = (np.abs(pts[:, 0] - x) < 1.5) & (np.abs(pts[:, 1] - y) < 1.5)
        if near.any():
            q = pts[near]
            out = np.minimum(
                out, np.hypot(qx[:, None] - q[None, :, 0], qy[:, None] - q[None, :, 1]).min(axis=1)
            )
        for rk in self.racks:
            if rk.good and abs(rk.centre[0] - x) < 2.5 and abs(rk.centre[1] - y) < 2.5:
                out = np.minimum(out, np.hypot(qx - rk.centre[0], qy - rk.centre[1]) - c.rack_radius)
        room = self.room
        if room.theta is not None:
            uv = self._uv(np.stack([qx, qy], axis=1))
            for a in (0, 1):
                out = np.minimum(out, np.minimum(uv[:, a] - room.lo[a], room.hi[a] - uv[:, a]))
        if len(self._shoppers):
            sh = self._shoppers
            d = np.hypot(qx[:, None] - sh[None, :, 0], qy[:, None] - sh[None, :, 1]).min(axis=1)
            out = np.minimum(out, d - p.shopper_margin)
        return out


class ExplorerExpert:
    """SB3-style ``predict`` over one :class:`ExplorerController` per (sub-)env, from observations only.

    :param config: the store's :class:`StoreConfig`, preset name or registered id: only its published
        constants (:class:`StoreConstants`) are kept.
    :param n_envs: number of sub-envs (one controller, i.e. one map, each).
    :param seed: seed of the action-noise generator (the controllers are deterministic).
    :param noise: standard deviation of Gaussian noise added to every action (then clipped to [-1, 1]), as
        for the scripted expert; applied whatever ``deterministic`` says (``intended_actions``: the last
        ``predict``'s actions before it).
    :param params: controller tuning.
    :param batched: always return ``(n_envs, 2)`` (a VecEnv); ``None``: decided by the observation's shape.
    """

    def __init__(
        self,
        config: StoreConfig | str,
        n_envs: int = 1,
        seed: int | None = None,
        noise: float = 0.0,
        params: ExplorerParams | None = None,
        batched: bool | None = None,
    ) -> None:
        if not (isinstance(noise, (int, float)) and math.isfinite(noise) and noise >= 0):
            raise ValueError(f"noise must be a finite number >= 0, got {noise!r}")
        if not isinstance(n_envs, int) or n_envs < 1:
            raise ValueError(f"n_envs must be a positive integer, got {n_envs!r}")
        self.constants = StoreConstants.from_config(config)
        self.params = params or ExplorerParams()
        self.n_envs = n_envs
        self.noise = float(noise)
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.batched = batched
        self.obs_size = self.constants.obs_layout.size
        self.controllers = [ExplorerController(self.constants, self.params) for _ in range(n_envs)]
        self.intended_actions: np.ndarray | None = None

    def reset(self) -> None:
        """Forget every episode in progress (the noise generator keeps its stream)."""
        for controller in self.controllers:
            controller.reset()

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """Integrate the observation (one call per env step) and return the actions; ``state`` passes through.

        ``episode_start[i]`` resets controller ``i`` before its observation is integrated. Without it, a new
        episode is recognised by its first observation (odometry at the start pose right after the robot was
        elsewhere); VecEnv users should pass SB3's ``episode_start`` (the previous step's ``dones``).
        """
        obs = np.asarray(observation, dtype=np.float64)
        batched = self._is_batched(obs)
        rows = obs.reshape(self.n_envs, self.obs_size)
        starts = np.zeros(self.n_envs, dtype=bool)
        if episode_start is not None:
            starts = np.asarray(episode_start, dtype=bool).reshape(-1)
            if starts.size != self.n_envs:
                raise ValueError(f"episode_start has {starts.size} entries for {self.n_envs} env(s)")
        actions = np.zeros((self.n_envs, 2), dtype=np.float32)
        for i, (controller, row) in enumerate(zip(self.controllers, rows, strict=True)):
            if starts[i] or _looks_like_a_new_episode(controller, row):
                controller.reset()
            actions[i] = controller.step(row)
        intended, actions = with_noise(actions, self.noise, self.rng)
        self.intended_actions = intended if batched else intended[0]
        for controller, action in zip(self.controllers, actions, strict=True):
            controller.last_action = action.astype(np.float64)  # what the env will execute
        return (actions if batched else actions[0]), state

    def replay(
        self,
        observations: Sequence[np.ndarray] | np.ndarray,
        env_index: int = 0,
        actions: Sequence[np.ndarray] | np.ndarray | None = None,
    ) -> np.ndarray:
        """Rebuild sub-env ``env_index``'s map and plan from an episode's observations; its next action.

        ``observations[0]`` is the episode's first observation (after ``reset``) and ``observations[-1]``
        the current one; the controller is reset and fed them in order, exactly as ``predict`` would have
        been, so the returned (noise-free) action is the one this expert takes now, whoever produced the
        history. ``actions[t]`` (optional, ``len(observations) - 1`` of them) are the actions executed after
        ``observations[t]``: only needed without odometry, where the pose is dead-reckoned from them.
        """
        if not 0 <= env_index < self.n_envs:
            raise ValueError(f"env_index {env_index} out of range for {self.n_envs} env(s)")
        obs = np.asarray(observations, dtype=np.float64).reshape(-1, self.obs_size)
        if len(obs) == 0:
            raise ValueError("replay needs at least one observation")
        acts = None if actions is None else np.asarray(actions, dtype=np.float64).reshape(-1, 2)
        if acts is not None and len(acts) < len(obs) - 1:
            raise ValueError(
                f"replay got {len(acts)} actions for {len(obs)} observations (needs {len(obs) - 1})"
            )
        controller = self.controllers[env_index]
        controller.reset()
        action = np.zeros(2, dtype=np.float32)
        for t, row in enumerate(obs):
            action = controller.step(row, executed=None if acts is None or t == 0 else acts[t - 1])
        return action

    def _is_batched(self, obs: np.ndarray) -> bool:
        if obs.ndim == 2 and obs.shape == (self.n_envs, self.obs_size):
            if self.batched is False and self.n_envs != 1:
                raise ValueError("a batched observation for an unbatched expert")
            return True
        if obs.ndim == 1 and obs.shape[0] == self.obs_size and self.n_envs == 1:
            return bool(self.batched)
        raise ValueError(
            f"observation of shape {obs.shape} does not match {self.n_envs} env(s) with observations of "
            f"shape ({self.obs_size},)"
        )


def _looks_like_a_new_episode(controller: ExplorerController, obs: np.ndarray) -> bool:
    """Odometry at exactly the start pose, at rest, after the robot was elsewhere (or saw another scan)."""
    lay = controller.obs_layout
    if controller.t == 0 or lay.odometry_block is None or controller.pose is None:
        return False
    o = lay.odometry_block
    if not np.array_equal(obs[o], [0.0, 0.0, 0.0, 1.0, 0.0, 0.0]):
        return False
    x, y, th = controller.pose
    if abs(x - controller.offset) > 1e-9 or abs(y - controller.offset) > 1e-9 or abs(th) > 1e-9:
        return True
    return False


def _collinear(u: np.ndarray, w: np.ndarray, tol: float = 2e-4, spread: float = 0.5) -> np.ndarray | None:
    """Indices of the largest group of >= 3 points sharing a ``u`` (within ``tol``) over ``spread`` along ``w``."""
    if len(u) < 3:
        return None
    order = np.argsort(u)
    us = u[order]
    ends = np.searchsorted(us, us + tol, side="right")
    counts = ends - np.arange(len(us))
    best: np.ndarray | None = None
    for i in np.flatnonzero(counts >= 3).tolist():
        group = order[i : ends[i]]
        if np.ptp(w[group]) >= spread and (best is None or len(group) > len(best)):
            best = group
    return best


def _store_config(env: gym.Env | VecEnv) -> StoreConfig:
    """The store config of a store env or VecEnv (only its published constants are used)."""
    if isinstance(env, VecEnv):
        config = env.get_attr("config", indices=[0])[0]
    else:
        config = getattr(env.unwrapped, "config", None)
    if not isinstance(config, StoreConfig):
        raise TypeError(
            f"{type(env).__name__} is not an RFID store env (no StoreConfig): the explorer needs one"
        )
    return config


def make_explorer_expert(
    env: gym.Env | VecEnv,
    seed: int | None = None,
    noise: float = 0.0,
    params: ExplorerParams | None = None,
) -> ExplorerExpert:
    """Expert factory registered as ``explorer`` for the store ids.

    Reads the env's published constants and number of sub-envs once, and keeps no reference to the env.
    """
    is_vec = isinstance(env, VecEnv)
    n_envs = env.num_envs if isinstance(env, VecEnv) else 1
    return ExplorerExpert(
        _store_config(env), n_envs=n_envs, seed=seed, noise=noise, params=params, batched=is_vec
    )


__all__ = ["ExplorerController", "ExplorerExpert", "ExplorerParams", "StoreConstants", "make_explorer_expert"]

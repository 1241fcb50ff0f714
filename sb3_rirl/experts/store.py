"""Scripted (privileged) expert for the RFID store environments.

The expert reads the store's privileged state (``StoreSnapshot``: layout, robot pose, tag state) and plays a
"primitive strategy" in the paper's sense: good, not optimal. Each step it

1. picks, by path length on a clearance-weighted occupancy grid (Dijkstra), the nearest free cell from which
   all unread tags of some rack are within ``all_fraction * read_range`` (or, for a rack with no such cell,
   one unread tag within ``near_fraction * read_range``); that rack becomes the target;
2. follows the path with pure pursuit, never commanding a move that would overlap a wall, rack, obstacle or
   shopper (it slows down or waits instead);
3. dwells, standing still, while the target's unread tags are within that reach; if nothing is read for
   ``dwell_limit`` steps it bans that spot and picks another;
4. replans when the target is finished, when it strays from the path, or when it has been held up for a few
   steps (shoppers are then added to the grid); after longer stalls it backs off.

The static grid is built once per layout; a plan is one early-stopping Dijkstra search, so the cost per step
stays flat on the 50 m presets.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, cast

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from sb3_rirl.experts.base import ScriptedExpert
from sb3_rirl.experts.planning import (
    Grid,
    backoff_step,
    dijkstra_to_goal,
    lookahead_point,
    pure_pursuit,
    static_clearance,
    update_stall,
)

Snapshot = Any  # sb3_rirl.envs.StoreSnapshot (kept untyped here so importing the expert stays light)


@dataclass(frozen=True)
class StoreExpertParams:
    """Tuning of the scripted expert (lengths in metres)."""

    cell: float = 0.2  # grid cell side
    hard_margin: float = 0.06  # cells closer than robot_radius + hard_margin to a surface are blocked
    preferred_clearance: float = 0.8  # cells with less clearance cost more (paths keep off obstacles)
    all_fraction: float = 0.75  # goal cells have all unread tags of a rack within all_fraction * read_range
    near_fraction: float = 0.6  # fallback: one unread tag within near_fraction * read_range
    dwell_slack: float = 0.15  # dwell while the goal condition holds with this much slack
    dwell_limit: int = 20  # steps without a new read before the dwell spot is banned
    ban_radius: float = 0.5  # goal cells this close to a banned spot are skipped
    lookahead: float = 0.9  # pure-pursuit lookahead distance
    replan_cross_track: float = 0.8  # replan when this far off the path
    safety_margin: float = 0.02  # extra clearance required of every executed move
    shopper_margin: float = 0.12  # extra distance kept to shoppers' current and predicted positions
    shopper_block_margin: float = 0.25  # inflation of shoppers when they are added to the grid
    stall_replan: int = 3  # steps held up before replanning around shoppers
    stall_backoff: int = 12  # steps held up before backing off
    backoff_steps: int = 4  # length of a back-off manoeuvre


@dataclass
class _EpisodeState:
    """What one controller remembers within an episode."""

    last_step: int = -1
    last_xy: np.ndarray | None = None
    last_shoppers: np.ndarray | None = None
    last_speed: float = 0.0
    target: int | None = None
    near_mode: bool = False  # the target's goal asks for one unread tag in reach, not all of them
    reach: float = 0.0  # the target's goal distance
    path: np.ndarray | None = None
    progress: int = 0
    need_plan: bool = True
    block_shoppers: bool = False
    target_unread: int = -1
    dwell_without_read: int = 0
    stall: int = 0
    bumped: bool = False
    backoff: int = 0
    n_backoffs: int = 0
    banned: dict[int, list[np.ndarray]] = field(default_factory=dict)


class StoreController:
    """Expert controller for one store; :meth:`act` maps a snapshot to an action in ``[-1, 1]^2``."""

    def __init__(self, params: StoreExpertParams | None = None) -> None:
        self.params = params or StoreExpertParams()
        self._grid: Grid | None = None
        self._layout_key: bytes | None = None
        self.state = _EpisodeState()

    def reset(self) -> None:
        """Forget the current episode (the static grid is kept and reused if the layout repeats)."""
        self.state = _EpisodeState()

    # -- the step -------------------------------------------------------------------------------------
    def act(self, snap: Snapshot) -> np.ndarray:
        """The action for the store state ``snap`` (detects a new episode by the step counter)."""
        s = self.state
        if snap.step < s.last_step or (s.last_xy is not None and self._layout_changed(snap)):
            self.reset()
            s = self.state
        self._ensure_grid(snap)
        action = self._decide(snap)
        s.last_step = int(snap.step)
        s.last_xy = np.array(snap.robot_xy, dtype=np.float64)
        s.last_shoppers = np.array(snap.shopper_xy, dtype=np.float64)
        s.last_speed = float(action[0])
        return action

    def _decide(self, snap: Snapshot) -> np.ndarray:
        s = self.state
        unread = ~np.asarray(snap.tags_read)
        if not unread.any():
            return np.zeros(2, dtype=np.float32)
        x, y = float(snap.robot_xy[0]), float(snap.robot_xy[1])
        moved = s.last_xy is None or math.hypot(x - s.last_xy[0], y - s.last_xy[1]) > 1e-9
        s.bumped = abs(s.last_speed) > 1e-3 and not moved  # the last move was blocked
        if s.target is not None and not unread[s.target].any():
            s.need_plan = True
        if s.backoff > 0:
            return self._backoff(snap)
        if s.target is not None and not s.need_plan:
            dwell = self._dwell(snap, unread)
            if dwell is not None:
                return dwell
        if s.need_plan or s.path is None:
            self._plan(snap, unread)
            if s.path is None:
                return np.zeros(2, dtype=np.float32)
            dwell = self._dwell(snap, unread)
            if dwell is not None:
                return dwell
        return self._follow(snap)

    # -- dwelling ---------------------------------------------------------------------------------------
    def _reach(self, snap: Snapshot, near: bool) -> float:
        fraction = self.params.near_fraction if near else self.params.all_fraction
        return fraction * snap.config.read_range

    @staticmethod
    def _in_reach(points: np.ndarray, tags: np.ndarray, reach: float, near: bool) -> np.ndarray:
        """Which ``points (P, 2)`` have all (``near``: at least one) of ``tags (K, 2)`` within ``reach``."""
        d = np.hypot(points[:, None, 0] - tags[None, :, 0], points[:, None, 1] - tags[None, :, 1])
        return (d.min(axis=1) if near else d.max(axis=1)) <= reach

    def _dwell(self, snap: Snapshot, unread: np.ndarray) -> np.ndarray | None:
        """Stand still while the target's unread tags are in reach; ``None`` when not dwelling."""
        s, p = self.state, self.params
        assert s.target is not None, "_dwell runs only with a target (set together with the path)"
        tags = np.asarray(snap.tag_xy[s.target])[unread[s.target]]
        robot = np.asarray(snap.robot_xy, dtype=np.float64)[None]
        if not self._in_reach(robot, tags, s.reach + p.dwell_slack, s.near_mode)[0]:
            if s.path is not None and s.progress >= len(s.path) - 1:
                s.need_plan = True  # at the path end but the remaining tags are out of reach
            return None
        n_unread = int(unread[s.target].sum())
        s.dwell_without_read = s.dwell_without_read + 1 if n_unread == s.target_unread else 0
        s.target_unread = n_unread
        s.stall = 0
        if s.dwell_without_read > p.dwell_limit:
            s.banned.setdefault(s.target, []).append(np.array(snap.robot_xy, dtype=np.float64))
            s.dwell_without_read = 0
            s.need_plan = True
            return None
        return np.zeros(2, dtype=np.float32)

    # -- planning ---------------------------------------------------------------------------------------
    def _plan(self, snap: Snapshot, unread: np.ndarray) -> None:
        s = self.state
        grid = self._grid
        assert grid is not None
        source = grid.index(float(snap.robot_xy[0]), float(snap.robot_xy[1]))
        blocked = self._shopper_cells(snap) if s.block_shoppers else None
        path = None
        for relaxed in (False, True):
            goal, owner = self._goal_cells(snap, unread, relaxed)
            path = dijkstra_to_goal(grid, source, goal, blocked)
            if path is None and blocked:
                path = dijkstra_to_goal(grid, source, goal)
            if path is not None:
                break
        s.need_plan = False
        s.block_shoppers = False
        if path is None:  # nothing reachable (e.g. boxed in): wait and try again next step
            s.path, s.target = None, None
            return
        s.target, s.near_mode, s.reach = owner[path[-1]]
        s.target_unread = int(unread[s.target].sum())
        s.dwell_without_read = 0
        s.path = grid.centres(np.asarray(path))
        s.path[0] = snap.robot_xy
        s.progress = 0

    def _goal_cells(
        self, snap: Snapshot, unread: np.ndarray, relaxed: bool
    ) -> tuple[bytearray, dict[int, tuple[int, bool, float]]]:
        """Goal cells (a bytearray mask) and, per cell, ``(rack, near_mode, reach)`` of the rack it serves.

        ``relaxed`` (the fallback when nothing is reachable) ignores banned spots and asks for one unread tag
        within 0.95 * read_range.
        """
        grid = self._grid
        assert grid is not None
        goal = bytearray(grid.nx * grid.ny)
        owner: dict[int, tuple[int, bool, float]] = {}
        tag_xy = np.asarray(snap.tag_xy)
        for rack in np.flatnonzero(unread.any(axis=1)).tolist():
            tags = tag_xy[rack][unread[rack]]
            centre = snap.rack_xy[rack]
            spread = float(np.hypot(tags[:, 0] - centre[0], tags[:, 1] - centre[1]).max())
            far = 0.95 * snap.config.read_range
            cells = grid.cells_near(float(centre[0]), float(centre[1]), spread + far)
            pts = grid.centres(cells)
            if not relaxed:
                for spot in self.state.banned.get(rack, []):
                    keep = np.hypot(pts[:, 0] - spot[0], pts[:, 1] - spot[1]) > self.params.ban_radius
                    cells, pts = cells[keep], pts[keep]
            if relaxed:
                modes = [(True, far)]
            else:
                modes = [(False, self._reach(snap, False)), (True, self._reach(snap, True))]
            for near, reach in modes:
                keep = self._in_reach(pts, tags, reach, near)
                if keep.any():
                    break
            for c in cells[keep].tolist():
                if not goal[c]:
                    goal[c] = 1
                    owner[c] = (rack, near, reach)
        return goal, owner

    def _shopper_cells(self, snap: Snapshot) -> set[int]:
        grid = self._grid
        assert grid is not None
        radius = snap.shopper_radius + snap.robot_radius + self.params.shopper_block_margin
        cells: set[int] = set()
        for sx, sy in np.asarray(snap.shopper_xy).tolist():
            cells.update(grid.cells_near(sx, sy, radius).tolist())
        return cells

    # -- driving ----------------------------------------------------------------------------------------
    def _follow(self, snap: Snapshot) -> np.ndarray:
        s, p = self.state, self.params
        cfg = snap.config
        x, y, theta = float(snap.robot_xy[0]), float(snap.robot_xy[1]), float(snap.robot_theta)
        assert s.path is not None
        target, s.progress, cross_track = lookahead_point(s.path, s.progress, x, y, p.lookahead)
        if cross_track > p.replan_cross_track:
            self._plan(snap, ~np.asarray(snap.tags_read))
            if s.path is None:
                return np.zeros(2, dtype=np.float32)
            target, s.progress, _ = lookahead_point(s.path, s.progress, x, y, p.lookahead)
        end = s.path[-1]
        remaining = math.hypot(end[0] - x, end[1] - y)
        a0, a1 = pure_pursuit(x, y, theta, target, remaining, cfg.v_max, cfg.phi_max, cfg.dt)
        return self._guard(snap, a0, a1)

    def _backoff(self, snap: Snapshot) -> np.ndarray:
        """Reverse slowly, turning (alternating sides between back-offs), then replan."""
        return self._guard(snap, *backoff_step(self.state), count_stall=False)

    def _guard(self, snap: Snapshot, a0: float, a1: float, count_stall: bool = True) -> np.ndarray:
        """Scale the speed down until the move is collision-free (rotation is always safe)."""
        s, p = self.state, self.params
        wanted = abs(a0) > 1e-3
        for scale in (1.0, 0.5, 0.25, 0.0):
            if scale == 0.0 or self._move_is_safe(snap, a0 * scale, a1):
                a0 *= scale
                break
        update_stall(s, p, wanted, a0 == 0.0 or s.bumped, count_stall)
        return np.array([a0, a1], dtype=np.float32)

    def _move_is_safe(self, snap: Snapshot, a0: float, a1: float) -> bool:
        """Whether the move ``(a0, a1)`` keeps the robot clear (or brings it no closer to what it nears)."""
        p = self.params
        cfg = snap.config
        x, y = float(snap.robot_xy[0]), float(snap.robot_xy[1])
        heading = float(snap.robot_theta)  # the env translates along the current heading, then rotates
        step = a0 * cfg.v_max * cfg.dt
        nx, ny = x + step * math.cos(heading), y + step * math.sin(heading)
        r = snap.robot_radius
        pts_x, pts_y = np.array([x, nx]), np.array([y, ny])
        c_now, c_new = static_clearance(
            pts_x, pts_y, cfg.room_size, snap.rack_xy, snap.rack_radius, snap.obstacle_lo, snap.obstacle_hi
        )
        if c_new < r + p.safety_margin and c_new < c_now:
            return False
        shoppers = np.asarray(snap.shopper_xy, dtype=np.float64)
        if len(shoppers):
            last = self.state.last_shoppers
            velocity = shoppers - last if last is not None and last.shape == shoppers.shape else 0.0
            ahead = np.concatenate([shoppers, shoppers + velocity])
            gap = r + snap.shopper_radius + p.shopper_margin
            d_now = np.hypot(ahead[:, 0] - x, ahead[:, 1] - y)
            d_new = np.hypot(ahead[:, 0] - nx, ahead[:, 1] - ny)
            if np.any((d_new < gap) & (d_new < d_now)):
                return False
        return True

    # -- layout -----------------------------------------------------------------------------------------
    @staticmethod
    def _key(snap: Snapshot) -> bytes:
        arrays = (snap.rack_xy, snap.obstacle_lo, snap.obstacle_hi)
        return (
            b"".join(np.ascontiguousarray(a, dtype=np.float64).tobytes() for a in arrays)
            + repr((snap.config.room_size, snap.rack_radius, snap.robot_radius)).encode()
        )

    def _layout_changed(self, snap: Snapshot) -> bool:
        return self._key(snap) != self._layout_key

    def _ensure_grid(self, snap: Snapshot) -> None:
        key = self._key(snap)
        if self._grid is not None and key == self._layout_key:
            return
        p = self.params
        hard = snap.robot_radius + p.hard_margin
        self._grid = Grid.build(
            snap.config.room_size,
            np.asarray(snap.rack_xy, dtype=np.float64),
            float(snap.rack_radius),
            np.asarray(snap.obstacle_lo, dtype=np.float64).reshape(-1, 2),
            np.asarray(snap.obstacle_hi, dtype=np.float64).reshape(-1, 2),
            cell=p.cell,
            hard_clearance=hard,
            preferred_clearance=max(p.preferred_clearance, hard + p.cell),
        )
        self._layout_key = key


class StoreExpert(ScriptedExpert):
    """SB3-style ``predict`` for a single store env or a VecEnv of store envs, reading their snapshots.

    :param env: a store ``gymnasium.Env`` (any wrappers) or a ``VecEnv`` of them (``StoreVecEnv``,
        ``DummyVecEnv``, ``SubprocVecEnv``, optionally under VecEnv wrappers).
    :param seed: seed of the action-noise generator (the controller itself is deterministic).
    :param noise: standard deviation of Gaussian action noise (see :class:`ScriptedExpert`).
    :param params: controller tuning.
    """

    def __init__(
        self,
        env: gym.Env | VecEnv,
        seed: int | None = None,
        noise: float = 0.0,
        params: StoreExpertParams | None = None,
    ) -> None:
        super().__init__(env, lambda: StoreController(params), seed, noise)
        self._snapshots = _snapshot_reader(env)

    def _privileged(self) -> list[Snapshot]:
        return self._snapshots()


class _SnapshotEnv(Protocol):
    def snapshot(self) -> Snapshot: ...


def _snapshot_reader(env: gym.Env | VecEnv) -> Callable[[], list[Snapshot]]:
    """A function returning the current snapshot of every (sub-)env of ``env``."""
    if isinstance(env, VecEnv):
        # StoreVecEnv answers env_method("snapshot") itself; DummyVecEnv / SubprocVecEnv reach StoreEnv's
        # method through the gymnasium wrappers; VecEnv wrappers forward env_method.
        return lambda: env.env_method("snapshot")
    base = env.unwrapped
    if not callable(getattr(base, "snapshot", None)):
        raise TypeError(f"{type(base).__name__} has no snapshot(): the store expert needs an RFID store env")
    # checked just above (gymnasium annotates ``unwrapped`` as a plain ``Env``)
    store = cast(_SnapshotEnv, base)
    return lambda: [store.snapshot()]


def make_store_expert(
    env: gym.Env | VecEnv,
    seed: int | None = None,
    noise: float = 0.0,
    params: StoreExpertParams | None = None,
) -> StoreExpert:
    """Expert factory registered for the store ids: ``make_store_expert(env, seed, noise).predict(obs)``."""
    return StoreExpert(env, seed=seed, noise=noise, params=params)


__all__ = ["StoreController", "StoreExpert", "StoreExpertParams", "make_store_expert"]

"""Geometry and path planning for the scripted store expert (numpy + heapq, no extra dependencies).

The world is the square ``[0, L]^2`` with walls on its border, disc racks and axis-aligned box obstacles.
:class:`Grid` rasterises the static clearance (distance from a cell centre to the nearest surface) and
turns it into per-cell traversal costs; :func:`dijkstra_to_goal` finds the cheapest 8-connected path from
the robot's cell to the nearest cell of a goal set; :func:`pure_pursuit` turns a path into unicycle actions.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

_SQRT2 = math.sqrt(2.0)


def static_clearance(
    x: np.ndarray,
    y: np.ndarray,
    room_size: float,
    rack_xy: np.ndarray,
    rack_radius: float,
    obstacle_lo: np.ndarray,
    obstacle_hi: np.ndarray,
) -> np.ndarray:
    """Distance from each point ``(x, y)`` to the nearest wall, rack or box surface (0 inside a box).

    A disc of radius ``r`` centred at a point overlaps something iff the clearance there is below ``r``.
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    clearance = np.minimum(np.minimum(x, room_size - x), np.minimum(y, room_size - y))
    if len(rack_xy):
        d = np.hypot(x[..., None] - rack_xy[:, 0], y[..., None] - rack_xy[:, 1]) - rack_radius
        clearance = np.minimum(clearance, d.min(axis=-1))
    if len(obstacle_lo):
        dx = np.maximum(np.maximum(obstacle_lo[:, 0] - x[..., None], x[..., None] - obstacle_hi[:, 0]), 0.0)
        dy = np.maximum(np.maximum(obstacle_lo[:, 1] - y[..., None], y[..., None] - obstacle_hi[:, 1]), 0.0)
        clearance = np.minimum(clearance, np.hypot(dx, dy).min(axis=-1))
    return clearance


@dataclass
class Grid:
    """Occupancy/cost grid over ``[0, L]^2``; cell ``(row, col)`` has centre ``((col+.5)h, (row+.5)h)``.

    ``cost[i]`` (flat index ``i = row * nx + col``) is the traversal cost per metre of the cell: ``inf``
    where the robot cannot stand (clearance below ``hard_clearance``), rising from 1 to ``1 + penalty`` as
    the clearance falls from ``preferred_clearance`` to ``hard_clearance`` so paths keep off obstacles.
    """

    cell: float
    nx: int
    ny: int
    clearance: np.ndarray  # (ny, nx) static clearance at the cell centres
    cost: list[float]  # flat, inf = blocked (a Python list: fast scalar access in the search loop)
    free: np.ndarray  # flat bool, the cells with a finite cost

    @classmethod
    def build(
        cls,
        room_size: float,
        rack_xy: np.ndarray,
        rack_radius: float,
        obstacle_lo: np.ndarray,
        obstacle_hi: np.ndarray,
        cell: float,
        hard_clearance: float,
        preferred_clearance: float,
        penalty: float = 4.0,
    ) -> Grid:
        """Rasterise a layout (see :func:`static_clearance`) into a cost grid."""
        if cell <= 0 or room_size <= 2 * cell:
            raise ValueError(f"grid cell {cell} does not fit a room of side {room_size}")
        if not 0 < hard_clearance < preferred_clearance:
            raise ValueError(
                f"need 0 < hard_clearance < preferred_clearance, got {hard_clearance}, {preferred_clearance}"
            )
        n = int(math.ceil(room_size / cell))
        centres = (np.arange(n) + 0.5) * cell
        xx, yy = np.meshgrid(centres, centres)  # (ny, nx), rows are y
        clearance = static_clearance(xx, yy, room_size, rack_xy, rack_radius, obstacle_lo, obstacle_hi)
        closeness = np.clip((preferred_clearance - clearance) / (preferred_clearance - hard_clearance), 0, 1)
        cost = 1.0 + penalty * closeness**2
        cost[clearance < hard_clearance] = np.inf
        # The border ring is always blocked, so neighbour indices never leave the grid.
        cost[0, :] = cost[-1, :] = cost[:, 0] = cost[:, -1] = np.inf
        flat = cost.ravel()
        return cls(cell=cell, nx=n, ny=n, clearance=clearance, cost=flat.tolist(), free=np.isfinite(flat))

    def index(self, x: float, y: float) -> int:
        """Flat index of the cell containing ``(x, y)`` (clamped to the grid)."""
        col = min(max(int(x / self.cell), 0), self.nx - 1)
        row = min(max(int(y / self.cell), 0), self.ny - 1)
        return row * self.nx + col

    def centres(self, indices: np.ndarray) -> np.ndarray:
        """``(K, 2)`` world coordinates of the centres of flat cell ``indices``."""
        indices = np.asarray(indices, dtype=np.int64)
        return np.stack([(indices % self.nx + 0.5) * self.cell, (indices // self.nx + 0.5) * self.cell], -1)

    def cells_near(self, x: float, y: float, radius: float) -> np.ndarray:
        """Flat indices of the traversable cells whose centre lies within ``radius`` of ``(x, y)``."""
        c0, c1 = max(int((x - radius) / self.cell), 0), min(int((x + radius) / self.cell) + 1, self.nx)
        r0, r1 = max(int((y - radius) / self.cell), 0), min(int((y + radius) / self.cell) + 1, self.ny)
        if c0 >= c1 or r0 >= r1:
            return np.zeros(0, dtype=np.int64)
        rows, cols = np.mgrid[r0:r1, c0:c1]
        idx = (rows * self.nx + cols).ravel()
        pts = self.centres(idx)
        keep = np.hypot(pts[:, 0] - x, pts[:, 1] - y) <= radius
        idx = idx[keep]
        return idx[self.free[idx]]


def dijkstra_to_goal(
    grid: Grid,
    source: int,
    goal: bytearray | set[int],
    blocked: set[int] | None = None,
    limit: float = math.inf,
) -> list[int] | None:
    """Cheapest 8-connected path (flat cell indices, source first) to the nearest cell in ``goal``.

    Edge cost is the step length times the mean cost of its two cells. The source may itself be blocked
    (the robot can stand closer to an obstacle than the planner allows). ``blocked`` cells (e.g. around
    moving shoppers) are treated as obstacles. Returns ``None`` if no goal cell is reachable within
    ``limit`` metres of cost.
    """
    cost = grid.cost
    nx = grid.nx
    h = grid.cell
    offsets = (
        (1, h),
        (-1, h),
        (nx, h),
        (-nx, h),
        (nx + 1, h * _SQRT2),
        (nx - 1, h * _SQRT2),
        (-nx + 1, h * _SQRT2),
        (-nx - 1, h * _SQRT2),
    )
    n = len(cost)
    if not 0 <= source < n:
        raise ValueError(f"source cell {source} outside a grid of {n} cells")
    blocked = blocked or set()
    dist: dict[int, float] = {source: 0.0}
    prev: dict[int, int] = {}
    heap: list[tuple[float, int]] = [(0.0, source)]
    inf = math.inf
    source_cost = cost[source] if math.isfinite(cost[source]) else 10.0
    is_goal = goal.__getitem__ if isinstance(goal, bytearray) else goal.__contains__
    while heap:
        d, i = heapq.heappop(heap)
        if d > dist.get(i, inf):
            continue
        if is_goal(i):
            path = [i]
            while i in prev:
                i = prev[i]
                path.append(i)
            return path[::-1]
        if d > limit:
            return None
        # A blocked source is escaped at a high but finite cost.
        ci = cost[i] if i != source else source_cost
        for off, length in offsets:
            j = i + off
            if not 0 <= j < n:
                continue
            cj = cost[j]
            if cj == inf or j in blocked:
                continue
            nd = d + length * 0.5 * (ci + cj)
            if nd < dist.get(j, inf):
                dist[j] = nd
                prev[j] = i
                heapq.heappush(heap, (nd, j))
    return None


def wrap_angle(angle: float) -> float:
    """``angle`` wrapped to ``(-pi, pi]``."""
    return math.atan2(math.sin(angle), math.cos(angle))


def lookahead_point(
    path: np.ndarray, progress: int, x: float, y: float, lookahead: float, window: int = 12
) -> tuple[np.ndarray, int, float]:
    """Pure-pursuit target on a polyline ``path (K, 2)``.

    Advances ``progress`` to the path point nearest ``(x, y)`` among the next ``window`` points and returns
    ``(target, progress, cross_track)``: the first later point at least ``lookahead`` from the robot (or
    the path end), the new progress index, and the distance from the robot to the nearest point.
    """
    end = min(len(path), progress + window)
    d = np.hypot(path[progress:end, 0] - x, path[progress:end, 1] - y)
    nearest = progress + int(np.argmin(d))
    cross_track = float(d.min())
    far = np.hypot(path[nearest:, 0] - x, path[nearest:, 1] - y) >= lookahead
    target = nearest + int(np.argmax(far)) if far.any() else len(path) - 1
    return path[target], nearest, cross_track


def pure_pursuit(
    x: float,
    y: float,
    theta: float,
    target: np.ndarray,
    remaining: float,
    max_speed: float,
    max_turn_rate: float,
    dt: float,
    full_speed_angle: float = 0.3,
    turn_in_place: float = 0.9,
) -> tuple[float, float]:
    """Normalised unicycle action ``(a0, a1)`` in ``[-1, 1]^2`` steering towards ``target``.

    Turns as far as one step allows towards the target. Drives at full speed while the heading error is
    below ``full_speed_angle``, slowing linearly to a stop (turn in place) at ``turn_in_place`` radians, and
    never further than ``remaining`` metres in one step.
    """
    alpha = wrap_angle(math.atan2(target[1] - y, target[0] - x) - theta)
    a1 = float(np.clip(alpha / (max_turn_rate * dt), -1.0, 1.0))
    fraction = float(np.clip((turn_in_place - abs(alpha)) / (turn_in_place - full_speed_angle), 0.0, 1.0))
    speed = min(max_speed * fraction, remaining / dt)
    return float(np.clip(speed / max_speed, 0.0, 1.0)), a1


def update_stall(state: Any, params: Any, wanted: bool, stopped: bool, count_stall: bool = True) -> None:
    """The stall logic of the path followers: count the steps a wanted move is blocked (``stopped``: no
    forward motion or a bump), back off after ``params.stall_backoff`` of them, replan every
    ``params.stall_replan`` (also around shoppers)."""
    if count_stall and wanted:
        state.stall = state.stall + 1 if stopped else 0
    if state.stall >= params.stall_backoff:
        state.stall = 0
        state.backoff = params.backoff_steps
        state.n_backoffs += 1
    elif state.stall >= params.stall_replan and state.stall % params.stall_replan == 0:
        state.need_plan = True
        state.block_shoppers = True


def backoff_step(state: Any) -> tuple[float, float]:
    """One step of a back-off (started by :func:`update_stall`): reverse slowly, turning to alternating
    sides between back-offs; when it ends, replan around shoppers. Returns ``(speed, steering)``."""
    state.backoff -= 1
    if state.backoff == 0:
        state.need_plan = True
        state.block_shoppers = True
    return -0.5, 0.6 if state.n_backoffs % 2 else -0.6

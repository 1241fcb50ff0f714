"""Store layouts: random generation with clearance and reachability checks, or explicit hand-built ones.

A :class:`Layout` is everything that is fixed at the start of an episode: racks, obstacles, the shoppers'
start positions, the robot's start pose and the tag positions. :func:`generate_layout` draws one from a
``numpy.random.Generator`` (bounded attempts, ``ValueError`` naming the config when impossible);
:func:`make_layout` builds one from explicit positions (for tests and experiments) and pass it to
``env.reset(options={"layout": layout})``.

Tags: the ``tags_per_rack`` tags of a rack sit evenly spaced on the rack's circumference (radius
``rack_radius``), rotated by a random phase per rack.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sb3_rirl.envs.config import StoreConfig

_CANDIDATES = 64  # positions tried at once for one object
_BATCHES = 4  # candidate batches per object before the attempt is abandoned
_RING = 16  # probe points around a rack for the readability check


@dataclass(frozen=True)
class Layout:
    """The static part of one episode's store (arrays in metres, world frame, room ``[0, L]^2``)."""

    rack_xy: np.ndarray  # (R, 2)
    obstacle_lo: np.ndarray  # (M, 2)
    obstacle_hi: np.ndarray  # (M, 2)
    shopper_xy: np.ndarray  # (S, 2)
    robot_xy: np.ndarray  # (2,)
    robot_theta: float
    tag_xy: np.ndarray  # (R, T, 2)


def place_tags(config: StoreConfig, rack_xy: np.ndarray, phase: np.ndarray) -> np.ndarray:
    """Tag positions (R, T, 2): ``T`` tags evenly on each rack's circumference, rotated by ``phase`` (R,)."""
    t = config.tags_per_rack
    ang = phase[:, None] + 2.0 * np.pi * np.arange(t)[None, :] / t
    r = config.rack_radius
    return np.stack([rack_xy[:, 0:1] + r * np.cos(ang), rack_xy[:, 1:2] + r * np.sin(ang)], axis=-1)


def make_layout(
    config: StoreConfig,
    rack_xy: np.ndarray,
    robot_xy: np.ndarray,
    robot_theta: float = 0.0,
    obstacle_lo: np.ndarray | None = None,
    obstacle_hi: np.ndarray | None = None,
    shopper_xy: np.ndarray | None = None,
    tag_phase: np.ndarray | None = None,
) -> Layout:
    """A hand-built layout (validated against ``config``); tags placed by :func:`place_tags` (phase 0 default)."""
    rack_xy = np.asarray(rack_xy, dtype=np.float64).reshape(-1, 2)
    lo = np.zeros((0, 2)) if obstacle_lo is None else np.asarray(obstacle_lo, dtype=np.float64).reshape(-1, 2)
    hi = np.zeros((0, 2)) if obstacle_hi is None else np.asarray(obstacle_hi, dtype=np.float64).reshape(-1, 2)
    shoppers = (
        np.zeros((0, 2)) if shopper_xy is None else np.asarray(shopper_xy, dtype=np.float64).reshape(-1, 2)
    )
    phase = np.zeros(len(rack_xy)) if tag_phase is None else np.asarray(tag_phase, dtype=np.float64)
    layout = Layout(
        rack_xy=rack_xy,
        obstacle_lo=lo,
        obstacle_hi=hi,
        shopper_xy=shoppers,
        robot_xy=np.asarray(robot_xy, dtype=np.float64).reshape(2),
        robot_theta=float(robot_theta),
        tag_xy=place_tags(config, rack_xy, phase),
    )
    validate_layout(config, layout)
    return layout


def validate_layout(config: StoreConfig, layout: Layout) -> None:
    """Raise ``ValueError`` if ``layout`` does not match ``config``'s counts or has overlapping objects."""
    c = config
    expected = {
        "rack_xy": (c.n_racks, 2),
        "obstacle_lo": (c.n_obstacles, 2),
        "obstacle_hi": (c.n_obstacles, 2),
        "shopper_xy": (c.n_shoppers, 2),
        "robot_xy": (2,),
        "tag_xy": (c.n_racks, c.tags_per_rack, 2),
    }
    for name, shape in expected.items():
        got = np.shape(getattr(layout, name))
        if got != shape:
            raise ValueError(f"layout.{name} has shape {got}, expected {shape} for config {c.name!r}")
    if np.any(layout.obstacle_hi <= layout.obstacle_lo):
        raise ValueError("layout.obstacle_hi must be > obstacle_lo in both coordinates")
    L = c.room_size
    rob = layout.robot_xy
    robot_gap = _gaps_to_static(c, layout, rob[None, :], c.robot_radius)[0]
    if robot_gap < 0:
        raise ValueError(f"layout.robot_xy {rob.tolist()} overlaps a wall, rack or obstacle")
    if np.any(layout.rack_xy - c.rack_radius < 0) or np.any(layout.rack_xy + c.rack_radius > L):
        raise ValueError("layout.rack_xy: a rack lies outside the room")
    if np.any(layout.obstacle_lo < 0) or np.any(layout.obstacle_hi > L):
        raise ValueError("layout.obstacle_lo/hi: an obstacle lies outside the room")
    if c.n_obstacles and np.any(
        _box_point_distance(layout.obstacle_lo, layout.obstacle_hi, layout.rack_xy) < c.rack_radius
    ):
        raise ValueError("layout.rack_xy: a rack overlaps an obstacle")
    if _overlap_each_other(layout.rack_xy, c.rack_radius):
        raise ValueError("layout.rack_xy: two racks overlap")
    if c.n_shoppers:
        gaps = _gaps_to_static(c, layout, layout.shopper_xy, c.shopper_radius)
        d_rob = np.hypot(*(layout.shopper_xy - rob).T) - c.shopper_radius - c.robot_radius
        if np.any(gaps < 0) or np.any(d_rob < 0):
            raise ValueError("layout.shopper_xy: a shopper overlaps a wall, rack, obstacle or the robot")
        if _overlap_each_other(layout.shopper_xy, c.shopper_radius):
            raise ValueError("layout.shopper_xy: two shoppers overlap")


def _overlap_each_other(p: np.ndarray, radius: float) -> bool:
    """Whether any two discs of ``radius`` at ``p`` (P, 2) overlap."""
    d = np.sqrt(((p[:, None] - p[None]) ** 2).sum(-1))
    return bool(np.any(d[~np.eye(len(p), dtype=bool)] < 2 * radius))


def _box_point_distance(lo: np.ndarray, hi: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Distance (P, M) from points (P, 2) to boxes (M, 2)."""
    e = np.maximum(np.maximum(lo[None] - p[:, None], p[:, None] - hi[None]), 0.0)
    return np.sqrt((e * e).sum(-1))


def _gaps_to_static(config: StoreConfig, layout: Layout, p: np.ndarray, radius: float) -> np.ndarray:
    """Smallest surface gap (P,) of discs at ``p`` (P, 2) to walls, racks and obstacles."""
    L = config.room_size
    gap = np.minimum(p.min(axis=1), (L - p).min(axis=1)) - radius
    if len(layout.rack_xy):
        d = np.sqrt(((p[:, None] - layout.rack_xy[None]) ** 2).sum(-1)) - radius - config.rack_radius
        gap = np.minimum(gap, d.min(axis=1))
    if len(layout.obstacle_lo):
        d = _box_point_distance(layout.obstacle_lo, layout.obstacle_hi, p) - radius
        gap = np.minimum(gap, d.min(axis=1))
    return gap


def _box_box_distance(lo: np.ndarray, hi: np.ndarray, lo2: np.ndarray, hi2: np.ndarray) -> np.ndarray:
    """Euclidean distance (P, M) between boxes (P, 2) and boxes (M, 2)."""
    e = np.maximum(np.maximum(lo2[None] - hi[:, None], lo[:, None] - hi2[None]), 0.0)
    return np.sqrt((e * e).sum(-1))


def _first_valid(ok: np.ndarray) -> int | None:
    idx = np.flatnonzero(ok)
    return int(idx[0]) if len(idx) else None


def _try_layout(config: StoreConfig, rng: np.random.Generator) -> Layout | None:
    """One attempt at sequential rejection sampling; ``None`` if some object found no valid spot."""
    c = config
    L, clear = c.room_size, c.clearance
    lo_list: list[np.ndarray] = []
    hi_list: list[np.ndarray] = []
    for _ in range(c.n_obstacles):
        placed = False
        for _ in range(_BATCHES):
            side = rng.uniform(c.obstacle_min_side, c.obstacle_max_side, size=(_CANDIDATES, 2))
            lo = clear + rng.random((_CANDIDATES, 2)) * (L - 2 * clear - side)
            hi = lo + side
            ok = np.ones(_CANDIDATES, dtype=bool)
            if lo_list:
                ok &= (_box_box_distance(lo, hi, np.array(lo_list), np.array(hi_list)) >= clear).all(axis=1)
            k = _first_valid(ok)
            if k is not None:
                lo_list.append(lo[k])
                hi_list.append(hi[k])
                placed = True
                break
        if not placed:
            return None
    obs_lo = np.array(lo_list).reshape(-1, 2)
    obs_hi = np.array(hi_list).reshape(-1, 2)

    racks: list[np.ndarray] = []
    r = c.rack_radius
    for _ in range(c.n_racks):
        placed = False
        for _ in range(_BATCHES):
            p = (clear + r) + rng.random((_CANDIDATES, 2)) * (L - 2 * (clear + r))
            ok = np.ones(_CANDIDATES, dtype=bool)
            if len(obs_lo):
                ok &= (_box_point_distance(obs_lo, obs_hi, p) - r >= clear).all(axis=1)
            if racks:
                d = np.sqrt(((p[:, None] - np.array(racks)[None]) ** 2).sum(-1)) - 2 * r
                ok &= (d >= clear).all(axis=1)
            k = _first_valid(ok)
            if k is not None:
                racks.append(p[k])
                placed = True
                break
        if not placed:
            return None
    rack_xy = np.array(racks).reshape(-1, 2)
    partial = Layout(rack_xy, obs_lo, obs_hi, np.zeros((0, 2)), np.zeros(2), 0.0, np.zeros((0, 0, 2)))

    def free_spot(radius: float, others: list[tuple[np.ndarray, float]]) -> np.ndarray | None:
        """A spot with ``start_clearance`` to the static objects and to the discs ``others``."""
        for _ in range(_BATCHES):
            p = radius + rng.random((_CANDIDATES, 2)) * (L - 2 * radius)
            ok = _gaps_to_static(c, partial, p, radius) >= c.start_clearance
            for o, o_radius in others:
                ok &= np.hypot(*(p - o).T) - radius - o_radius >= c.start_clearance
            k = _first_valid(ok)
            if k is not None:
                return p[k]
        return None

    robot = free_spot(c.robot_radius, [])
    if robot is None:
        return None
    theta = float(rng.uniform(-np.pi, np.pi))
    discs: list[tuple[np.ndarray, float]] = [(robot, c.robot_radius)]
    shoppers: list[np.ndarray] = []
    for _ in range(c.n_shoppers):
        s = free_spot(c.shopper_radius, discs)
        if s is None:
            return None
        shoppers.append(s)
        discs.append((s, c.shopper_radius))
    phase = rng.uniform(0.0, 2 * np.pi, size=c.n_racks)
    return Layout(
        rack_xy=rack_xy,
        obstacle_lo=obs_lo,
        obstacle_hi=obs_hi,
        shopper_xy=np.array(shoppers).reshape(-1, 2),
        robot_xy=robot,
        robot_theta=theta,
        tag_xy=place_tags(c, rack_xy, phase),
    )


def free_grid(config: StoreConfig, layout: Layout) -> tuple[np.ndarray, np.ndarray]:
    """Cell centres (G,) and the (G, G) mask [ix, iy] of cells where the robot disc fits (shoppers ignored)."""
    c = config
    res = c.grid_resolution
    n = max(int(np.ceil(c.room_size / res)), 1)
    centres = (np.arange(n) + 0.5) * (c.room_size / n)
    free = np.zeros((n, n), dtype=bool)
    margin = c.robot_radius
    inside = (centres >= margin) & (centres <= c.room_size - margin)
    free[np.ix_(inside, inside)] = True
    gx, gy = centres[:, None], centres[None, :]
    for cx, cy in layout.rack_xy:  # loop over objects is fine here: once per reset, on small windows
        rr = c.rack_radius + margin
        wx = np.flatnonzero(np.abs(centres - cx) < rr)
        wy = np.flatnonzero(np.abs(centres - cy) < rr)
        if len(wx) and len(wy):
            blocked = (gx[wx] - cx) ** 2 + (gy[:, wy] - cy) ** 2 < rr * rr
            free[np.ix_(wx, wy)] &= ~blocked
    for lo, hi in zip(layout.obstacle_lo, layout.obstacle_hi, strict=True):
        wx = np.flatnonzero((centres > lo[0] - margin) & (centres < hi[0] + margin))
        wy = np.flatnonzero((centres > lo[1] - margin) & (centres < hi[1] + margin))
        if len(wx) and len(wy):
            ex = np.maximum(np.maximum(lo[0] - gx[wx], gx[wx] - hi[0]), 0.0)
            ey = np.maximum(np.maximum(lo[1] - gy[:, wy], gy[:, wy] - hi[1]), 0.0)
            free[np.ix_(wx, wy)] &= ~(ex * ex + ey * ey < margin * margin)
    return centres, free


def _propagate_runs(reach: np.ndarray, free: np.ndarray) -> np.ndarray:
    """Spread ``reach`` along each row (axis 1) over contiguous runs of free cells."""
    n0, n1 = free.shape
    seg = np.cumsum(~free, axis=1) + (np.arange(n0) * (n1 + 1))[:, None]  # unique run id per row
    hit = np.zeros(n0 * (n1 + 1) + 1, dtype=bool)
    hit[seg[reach]] = True
    return hit[seg] & free


def flood_fill(free: np.ndarray, seed: np.ndarray) -> np.ndarray:
    """Cells 4-connected to ``seed`` through ``free`` (alternating row/column run propagation)."""
    reach = seed & free
    while True:
        new = _propagate_runs(reach, free)
        new = _propagate_runs(new.T, free.T).T
        if np.array_equal(new, reach):
            return reach
        reach = new


def reachable_cells(config: StoreConfig, layout: Layout) -> tuple[np.ndarray, np.ndarray]:
    """Cell centres and the mask of free cells reachable from the robot's start (grid flood fill)."""
    centres, free = free_grid(config, layout)
    rx, ry = layout.robot_xy
    near = ((centres[:, None] - rx) ** 2 + (centres[None, :] - ry) ** 2) <= (
        1.5 * config.grid_resolution
    ) ** 2
    return centres, flood_fill(free, near)


def racks_readable(config: StoreConfig, layout: Layout) -> np.ndarray:
    """Per rack (R,): is some tag within ``read_range`` of a reachable free cell next to the rack?"""
    c = config
    centres, reach = reachable_cells(c, layout)
    n = len(centres)
    ang = 2 * np.pi * np.arange(_RING) / _RING
    ring = c.rack_radius + c.robot_radius + 1.5 * c.grid_resolution
    px = layout.rack_xy[:, 0:1] + ring * np.cos(ang)[None]  # (R, RING)
    py = layout.rack_xy[:, 1:2] + ring * np.sin(ang)[None]
    ix = np.floor(px / (c.room_size / n)).astype(int)
    iy = np.floor(py / (c.room_size / n)).astype(int)
    inside = (ix >= 0) & (ix < n) & (iy >= 0) & (iy < n)
    ok = np.zeros_like(inside)
    ok[inside] = reach[ix[inside], iy[inside]]
    tx, ty = layout.tag_xy[..., 0], layout.tag_xy[..., 1]  # (R, T)
    d = np.sqrt((px[:, :, None] - tx[:, None, :]) ** 2 + (py[:, :, None] - ty[:, None, :]) ** 2).min(axis=2)
    return (ok & (d <= c.read_range)).any(axis=1)


def generate_layout(config: StoreConfig, rng: np.random.Generator) -> Layout:
    """A random layout satisfying clearance and readability, or ``ValueError`` after ``layout_attempts``."""
    unreadable = 0  # attempts that placed everything but left a rack out of reading range
    for _ in range(config.layout_attempts):
        layout = _try_layout(config, rng)
        if layout is not None and racks_readable(config, layout).all():
            return layout
        unreadable += layout is not None
    if unreadable > config.layout_attempts // 2:
        reach = config.robot_radius + 1.5 * config.grid_resolution
        raise ValueError(
            f"could not generate a store layout in {config.layout_attempts} attempts for config {config!r}: "
            "the objects fit, but in "
            f"{unreadable} attempts some rack had no tag within read_range ({config.read_range} m) of the free "
            f"space around it (a robot next to a rack is about {reach:.2f} m from its nearest tag): increase "
            "read_range, or reduce rack_radius / clearance"
        )
    raise ValueError(
        f"could not generate a store layout in {config.layout_attempts} attempts for config {config!r}: "
        "too many racks/obstacles for the room at this clearance (reduce n_racks, n_obstacles, clearance or "
        "obstacle_max_side, or increase room_size)"
    )

"""Vectorised ray casting and overlap tests for B stores at once (numpy, no Python loops).

Conventions: ``B`` stores, ``K`` rays per store, ``C`` circles / ``M`` boxes per store. Ray origins are
``px, py`` of shape (B,), unit directions ``dx, dy`` of shape (B, K). x and y are always kept as separate
arrays (never a trailing length-2 axis), which is several times faster in numpy. Distances are along the
ray from its origin; ``inf`` means no hit.
"""

from __future__ import annotations

import numpy as np

_EPS = 1e-12


def ray_directions(
    cos_theta: np.ndarray, sin_theta: np.ndarray, cos_base: np.ndarray, sin_base: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Unit ray directions (B, K): the base angles (K,) given as cos/sin, rotated by headings given as cos/sin (B,)."""
    c = cos_theta[:, None]
    s = sin_theta[:, None]
    return c * cos_base - s * sin_base, s * cos_base + c * sin_base


def nearest(d2: np.ndarray, max_d2: float) -> np.ndarray | None:
    """Indices (B, k) of the k nearest objects, k = the largest count within ``sqrt(max_d2)`` in any row.

    Used to cull objects that no ray can hit within range; ``None`` when no row has any.
    """
    k = int((d2 <= max_d2).sum(axis=1).max()) if d2.size else 0
    if k == 0:
        return None
    if k >= d2.shape[1]:
        return np.broadcast_to(np.arange(d2.shape[1]), d2.shape)
    return np.argpartition(d2, k - 1, axis=1)[:, :k]


def ray_circles(
    px: np.ndarray,
    py: np.ndarray,
    dx: np.ndarray,
    dy: np.ndarray,
    cx: np.ndarray,
    cy: np.ndarray,
    radius: float | np.ndarray,
) -> np.ndarray:
    """Distance (B, K) to the nearest of the circles ``(cx, cy)`` (B, C) of ``radius`` along each ray.

    Solves ``|m + t d|^2 = r^2`` with ``m = p - c``: ``t = -b - sqrt(b^2 - q)``, ``b = d.m``, ``q = |m|^2 - r^2``.
    Ray origins must lie outside every circle (true for the robot: it never overlaps anything).
    """
    if cx.shape[-1] == 0:
        return np.full(dx.shape, np.inf)
    mx = px[:, None] - cx
    my = py[:, None] - cy
    q = (mx * mx + my * my - np.square(radius))[:, None, :]  # (B, 1, C)
    b = dx[:, :, None] * mx[:, None, :] + dy[:, :, None] * my[:, None, :]  # (B, K, C)
    with np.errstate(invalid="ignore"):
        t = -b - np.sqrt(b * b - q)  # NaN: the line misses; < 0: the circle is behind
    return np.where(t >= 0.0, t, np.inf).min(axis=2)


def inverse(d: np.ndarray) -> np.ndarray:
    """1/d with |d| < 1e-12 replaced by 1e-12 (no 0 * inf = NaN; the sign is irrelevant for a parallel ray)."""
    return 1.0 / np.where(np.abs(d) < _EPS, _EPS, d)


def ray_boxes(
    px: np.ndarray,
    py: np.ndarray,
    ix: np.ndarray,
    iy: np.ndarray,
    lox: np.ndarray,
    loy: np.ndarray,
    hix: np.ndarray,
    hiy: np.ndarray,
) -> np.ndarray:
    """Distance (B, K) to the nearest axis-aligned box ``[lo, hi]`` (B, M) along each ray (slab method).

    ``ix, iy`` (B, K) are the inverse ray directions from :func:`inverse`.
    """
    if lox.shape[-1] == 0:
        return np.full(ix.shape, np.inf)
    ix = ix[:, :, None]
    iy = iy[:, :, None]
    tx1 = (lox - px[:, None])[:, None, :] * ix
    tx2 = (hix - px[:, None])[:, None, :] * ix
    ty1 = (loy - py[:, None])[:, None, :] * iy
    ty2 = (hiy - py[:, None])[:, None, :] * iy
    t_near = np.maximum(np.minimum(tx1, tx2), np.minimum(ty1, ty2))
    t_far = np.minimum(np.maximum(tx1, tx2), np.maximum(ty1, ty2))
    hit = (t_far >= t_near) & (t_far >= 0.0)
    return np.where(hit, np.maximum(t_near, 0.0), np.inf).min(axis=2)


def ray_room(px: np.ndarray, py: np.ndarray, ix: np.ndarray, iy: np.ndarray, size: float) -> np.ndarray:
    """Distance (B, K) from origins inside the square room ``[0, size]^2`` to its walls (``ix, iy`` inverse directions)."""
    x = px[:, None]
    y = py[:, None]
    tx = np.maximum(-x * ix, (size - x) * ix)
    ty = np.maximum(-y * iy, (size - y) * iy)
    return np.minimum(tx, ty)


def point_box_sq_distance(
    x: np.ndarray, y: np.ndarray, lox: np.ndarray, loy: np.ndarray, hix: np.ndarray, hiy: np.ndarray
) -> np.ndarray:
    """Squared distance from points (B, P) to boxes (B, M): shape (B, P, M); 0 inside a box."""
    x = x[:, :, None]
    y = y[:, :, None]
    ex = np.maximum(np.maximum(lox[:, None, :] - x, x - hix[:, None, :]), 0.0)
    ey = np.maximum(np.maximum(loy[:, None, :] - y, y - hiy[:, None, :]), 0.0)
    return ex * ex + ey * ey


def discs_hit_static(
    x: np.ndarray,
    y: np.ndarray,
    radius: float,
    size: float,
    circle_x: np.ndarray,
    circle_y: np.ndarray,
    circle_radius: float,
    lox: np.ndarray,
    loy: np.ndarray,
    hix: np.ndarray,
    hiy: np.ndarray,
) -> np.ndarray:
    """Whether discs at (B, P) of ``radius`` overlap the room walls, the circles (B, C) or the boxes (B, M)."""
    hit = (x < radius) | (x > size - radius) | (y < radius) | (y > size - radius)
    if circle_x.shape[-1]:
        ddx = x[:, :, None] - circle_x[:, None, :]
        ddy = y[:, :, None] - circle_y[:, None, :]
        hit |= (ddx * ddx + ddy * ddy < (radius + circle_radius) ** 2).any(axis=2)
    if lox.shape[-1]:
        hit |= (point_box_sq_distance(x, y, lox, loy, hix, hiy) < radius * radius).any(axis=2)
    return hit


def discs_hit_discs(
    x: np.ndarray,
    y: np.ndarray,
    ox: np.ndarray,
    oy: np.ndarray,
    min_distance: float,
    consider: np.ndarray | None = None,
) -> np.ndarray:
    """Whether discs at (B, P) come closer than ``min_distance`` to any of the discs (B, Q) (centre distance).

    ``consider`` (P, Q) bool: the pairs to test (False = ignore, e.g. a disc against itself).
    """
    if ox.shape[-1] == 0 or x.shape[-1] == 0:
        return np.zeros(x.shape, dtype=bool)
    ddx = x[:, :, None] - ox[:, None, :]
    ddy = y[:, :, None] - oy[:, None, :]
    close = ddx * ddx + ddy * ddy < min_distance * min_distance
    if consider is not None:
        close &= consider
    return close.any(axis=2)

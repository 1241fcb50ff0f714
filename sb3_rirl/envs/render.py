"""Top-down frames of a store (pygame drawing onto an off-screen surface) and the ``human`` window.

``rgb_array`` never opens a display: pygame surfaces and fonts work without a video driver. ``human``
opens a pygame window; with no display available (no ``DISPLAY``/``WAYLAND_DISPLAY``) SDL's ``dummy``
driver is selected first, so it never crashes headless. pygame is imported lazily, on the first frame.
"""

from __future__ import annotations

import os
from collections import deque
from typing import Any

import numpy as np

from sb3_rirl.envs.world import StoreWorld

_BG = (245, 245, 240)
_WALL = (40, 40, 40)
_RACK = (40, 90, 220)
_RACK_DONE = (40, 170, 60)
_OBSTACLE = (140, 140, 140)
_SHOPPER = (245, 150, 30)
_ROBOT = (220, 40, 40)
_RAY = (255, 120, 120)
_RANGE = (220, 40, 40)
_TRAIL = (250, 170, 170)
_TEXT = (20, 20, 20)
_TAG = (20, 20, 20)


RENDER_MODES: tuple[str, ...] = ("human", "rgb_array")
RENDER_FPS = 20  # frames per second of the human window and of recorded videos (5x real time at dt = 0.25 s)


def check_render_mode(render_mode: str | None) -> None:
    """Raise ``ValueError`` unless ``render_mode`` is ``None`` or one of :data:`RENDER_MODES`."""
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise ValueError(f"render_mode must be one of {list(RENDER_MODES)} or None, got {render_mode!r}")


def _pygame() -> Any:
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    import pygame

    return pygame


TRAIL_LENGTH = 5000  # robot positions kept for the trail


class StoreRenderer:
    """Draws store ``i`` of a :class:`StoreWorld`; keeps the robot's trail (reset with :meth:`reset`)."""

    def __init__(self, size: int = 600) -> None:
        self.size = int(size)
        self.trail: deque[tuple[float, float]] = deque(maxlen=TRAIL_LENGTH)
        self._window: Any = None
        self._clock: Any = None
        self._font: Any = None

    def reset(self) -> None:
        self.trail.clear()

    def record(self, world: StoreWorld, i: int) -> None:
        """Remember the current robot position for the trail."""
        self.trail.append((float(world.x[i]), float(world.y[i])))

    def frame(self, world: StoreWorld, i: int) -> np.ndarray:
        """An (H, W, 3) uint8 top-down image of store ``i``."""
        surface = self._draw(world, i)
        pygame = _pygame()
        return np.ascontiguousarray(np.transpose(pygame.surfarray.array3d(surface), (1, 0, 2)))

    def show(self, world: StoreWorld, i: int, fps: int) -> None:
        """Draw store ``i`` into the ``human`` window."""
        pygame = _pygame()
        if self._window is None:
            if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
                os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
            pygame.display.init()
            self._window = pygame.display.set_mode((self.size, self.size + 24))
            pygame.display.set_caption("RFID store")
            self._clock = pygame.time.Clock()
        pygame.event.pump()
        self._window.blit(self._draw(world, i), (0, 0))
        pygame.display.flip()
        self._clock.tick(fps)

    def close(self) -> None:
        if self._window is not None:
            pygame = _pygame()
            pygame.display.quit()
            self._window = None

    def _draw(self, world: StoreWorld, i: int) -> Any:
        pygame = _pygame()
        c = world.config
        n = self.size
        scale = n / c.room_size
        surf = pygame.Surface((n, n + 24))
        surf.fill(_BG)

        def pt(x: float, y: float) -> tuple[int, int]:  # world (y up) -> screen (y down)
            return int(round(x * scale)), int(round(n - y * scale))

        for lx, ly, hx, hy in zip(
            world.box_lox[i], world.box_loy[i], world.box_hix[i], world.box_hiy[i], strict=True
        ):
            x0, y0 = pt(lx, hy)
            pygame.draw.rect(
                surf, _OBSTACLE, pygame.Rect(x0, y0, max(1, (hx - lx) * scale), max(1, (hy - ly) * scale))
            )
        done = world.tags_read[i].reshape(c.n_racks, c.tags_per_rack)
        for k, (rx, ry) in enumerate(zip(world.rack_x[i], world.rack_y[i], strict=True)):
            colour = _RACK_DONE if done[k].all() else _RACK
            pygame.draw.circle(surf, colour, pt(rx, ry), max(2, int(c.rack_radius * scale)))
        unread = ~world.tags_read[i]
        for tx, ty in zip(world.tag_x[i][unread], world.tag_y[i][unread], strict=True):
            pygame.draw.circle(surf, _TAG, pt(tx, ty), 1)
        for sx, sy in zip(world.shop_x[i], world.shop_y[i], strict=True):
            pygame.draw.circle(surf, _SHOPPER, pt(sx, sy), max(2, int(c.shopper_radius * scale)))
        if c.render_trail and len(self.trail) > 1:
            pygame.draw.lines(surf, _TRAIL, False, [pt(x, y) for x, y in self.trail], 1)
        x, y, th = float(world.x[i]), float(world.y[i]), float(world.theta[i])
        if c.render_lidar:
            ang = th + 2 * np.pi * np.arange(c.n_rays) / c.n_rays
            t = world.lidar_t[i]
            for a, d in zip(ang, t, strict=True):
                pygame.draw.line(surf, _RAY, pt(x, y), pt(x + d * np.cos(a), y + d * np.sin(a)), 1)
        pygame.draw.circle(surf, _RANGE, pt(x, y), max(2, int(c.read_range * scale)), 1)
        pygame.draw.circle(surf, _ROBOT, pt(x, y), max(2, int(c.robot_radius * scale)))
        tip = pt(x + 2 * c.robot_radius * np.cos(th), y + 2 * c.robot_radius * np.sin(th))
        pygame.draw.line(surf, _WALL, pt(x, y), tip, 2)
        pygame.draw.rect(surf, _WALL, pygame.Rect(0, 0, n, n), 2)
        if self._font is None:
            pygame.font.init()
            self._font = pygame.font.Font(None, 20)
        text = (
            f"step {int(world.steps[i])}/{c.max_steps}   tags {int(world.n_read[i])}/{world.n_tags}   "
            f"collisions {int(world.collisions[i])}"
        )
        surf.blit(self._font.render(text, True, _TEXT), (4, n + 4))
        return surf

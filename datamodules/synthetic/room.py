"""The room shell: a rectangular or L-shaped floor plan, its walls with door and window openings,
and the occupancy bookkeeping that furniture placement queries (aligned frame: floor at z = 0,
walls parallel to the x and y axes, the plan inside [0, W] x [0, D])."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

Rect = tuple[float, float, float, float]  # x0, y0, x1, y1


def _overlap(a: Rect, b: Rect) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def footprint(cx: float, cy: float, w: float, d: float, yaw: float) -> Rect:
    """AABB of a w x d footprint turned by a multiple of 90 degrees."""
    if abs(np.sin(yaw)) > 0.5:
        w, d = d, w
    return (cx - w / 2, cy - d / 2, cx + w / 2, cy + d / 2)


@dataclass
class Wall:
    p0: np.ndarray
    p1: np.ndarray
    normal: np.ndarray  # unit, pointing into the room
    openings: list[tuple[float, float, float, float, str]] = field(default_factory=list)  # t0 t1 z0 z1 kind

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.p1 - self.p0))

    @property
    def direction(self) -> np.ndarray:
        return (self.p1 - self.p0) / self.length

    @property
    def yaw(self) -> float:
        """Yaw of an object whose front (+y) faces into the room from this wall."""
        return float(np.arctan2(-self.normal[0], self.normal[1]))

    def point(self, t: float, off: float = 0.0) -> np.ndarray:
        return self.p0 + self.direction * t + self.normal * off

    def blocked(self, t0: float, t1: float, height: float) -> bool:
        """Would an object over [t0, t1] of this height block a door, or a window below its sill?"""
        for a, b, z0, _, kind in self.openings:
            if t0 < b + 0.1 and a - 0.1 < t1 and (kind == "door" or height > z0 - 0.05):
                return True
        return False


class Room:
    def __init__(self, width: float, depth: float, height: float, notch: Rect | None = None) -> None:
        self.W, self.D, self.H = width, depth, height
        self.notch = notch
        self.occupied: list[Rect] = []
        self.cutouts: list[tuple[float, ...]] = []  # AABBs removing wall points (openings)
        if notch is None:
            poly = [(0, 0), (width, 0), (width, depth), (0, depth)]
            self.floor_rects: list[Rect] = [(0, 0, width, depth)]
        else:
            poly, self.floor_rects = _l_shape(width, depth, notch)
        poly = np.asarray(poly, float)
        x, y = poly[:, 0], poly[:, 1]
        if np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) < 0:  # make counter-clockwise
            poly = poly[::-1]
        self.walls = []
        for a, b in zip(poly, np.roll(poly, -1, axis=0)):
            d = (b - a) / np.linalg.norm(b - a)
            self.walls.append(Wall(a.copy(), b.copy(), np.array([-d[1], d[0]])))

    @property
    def area(self) -> float:
        return float(sum((r[2] - r[0]) * (r[3] - r[1]) for r in self.floor_rects))

    def inside(self, r: Rect, margin: float = 0.0) -> bool:
        if r[0] < margin or r[1] < margin or r[2] > self.W - margin or r[3] > self.D - margin:
            return False
        return self.notch is None or not _overlap(r, self.notch)

    def free(self, r: Rect, region: Rect | None = None) -> bool:
        if not self.inside(r) or any(_overlap(r, o) for o in self.occupied):
            return False
        return region is None or (r[0] >= region[0] and r[1] >= region[1] and r[2] <= region[2]
                                  and r[3] <= region[3])

    def occupy(self, r: Rect) -> None:
        self.occupied.append(r)

    def wall_spot(self, rng: np.random.Generator, w: float, d: float, h: float, *,
                  region: Rect | None = None, gap: float = 0.01, corner: bool = False, tries: int = 40,
                  walls: list[int] | None = None, reserve: float = 0.0):
        """Place a w x d footprint with its back against a wall; returns (cx, cy, yaw) or None.

        ``reserve`` keeps that much free floor in front of the object (chairs, access)."""
        spans = []  # (wall, t_lo, t_hi): the stretch of each wall usable for the centre
        for i in walls if walls is not None else range(len(self.walls)):
            lo, hi = _span_in(self.walls[i], region)
            lo, hi = lo + w / 2 + 0.02, hi - w / 2 - 0.02
            if hi > lo:
                spans.append((self.walls[i], lo, hi))
        if not spans:
            return None
        lengths = np.array([hi - lo + 0.05 for _, lo, hi in spans])
        for _ in range(tries):
            wall, lo, hi = spans[rng.choice(len(spans), p=lengths / lengths.sum())]
            if corner:
                t = lo if rng.random() < 0.5 else hi
            else:
                t = rng.uniform(lo, hi)
            if wall.blocked(t - w / 2, t + w / 2, h):
                continue
            c = wall.point(t, gap + d / 2)
            r = footprint(c[0], c[1], w, d, wall.yaw)
            probe = footprint(*wall.point(t, gap + (d + reserve) / 2), w, d + reserve, wall.yaw)
            if self.free(probe, region) and self.free(r, region):
                self.occupy(probe)
                return float(c[0]), float(c[1]), wall.yaw
        return None

    def free_spot(self, rng: np.random.Generator, w: float, d: float, *, region: Rect | None = None,
                  tries: int = 40, yaws=(0.0, np.pi / 2, np.pi, -np.pi / 2), margin: float = 0.0):
        """A free spot anywhere inside (``margin`` of clearance around it); (cx, cy, yaw) or None."""
        x0, y0, x1, y1 = region if region is not None else (0, 0, self.W, self.D)
        for _ in range(tries):
            yaw = float(yaws[rng.integers(len(yaws))])
            ww, dd = (d, w) if abs(np.sin(yaw)) > 0.5 else (w, d)
            lo_x, hi_x = x0 + ww / 2 + margin, x1 - ww / 2 - margin
            lo_y, hi_y = y0 + dd / 2 + margin, y1 - dd / 2 - margin
            if lo_x > hi_x or lo_y > hi_y:
                return None
            cx, cy = rng.uniform(lo_x, hi_x), rng.uniform(lo_y, hi_y)
            r = (cx - ww / 2 - margin, cy - dd / 2 - margin, cx + ww / 2 + margin, cy + dd / 2 + margin)
            if self.free(r, None if region is None else (x0, y0, x1, y1)):
                self.occupy(r)
                return float(cx), float(cy), yaw
        return None

    def opening_spot(self, rng: np.random.Generator, width: float, *, walls: list[int] | None = None,
                     tries: int = 30):
        """(wall index, t0) for a door or window of this width that overlaps no other opening."""
        cand = [i for i in (walls if walls is not None else range(len(self.walls)))
                if self.walls[i].length > width + 0.3]
        for _ in range(tries if cand else 0):
            i = cand[rng.integers(len(cand))]
            wall = self.walls[i]
            t0 = rng.uniform(0.12, wall.length - width - 0.12)
            if not any(t0 < b + 0.25 and a - 0.25 < t0 + width for a, b, *_ in wall.openings):
                return i, t0
        return None


def _span_in(wall: Wall, region: Rect | None) -> tuple[float, float]:
    """The part [t_lo, t_hi] of a wall that borders ``region`` (all of it without a region)."""
    if region is None:
        return 0.0, wall.length
    x0, y0, x1, y1 = region
    p, q = wall.p0, wall.p1
    if abs(p[1] - q[1]) < 1e-9:  # along x
        if not y0 - 1e-6 <= p[1] <= y1 + 1e-6:
            return 0.0, -1.0
        a, b, start, sign = x0, x1, p[0], np.sign(q[0] - p[0])
    else:
        if not x0 - 1e-6 <= p[0] <= x1 + 1e-6:
            return 0.0, -1.0
        a, b, start, sign = y0, y1, p[1], np.sign(q[1] - p[1])
    ta, tb = sorted(((a - start) * sign, (b - start) * sign))
    return max(ta, 0.0), min(tb, wall.length)


def _l_shape(w: float, d: float, notch: Rect):
    x0, y0, x1, y1 = notch  # the notch touches one corner of [0, w] x [0, d]
    right, top = x1 >= w - 1e-9, y1 >= d - 1e-9
    # Polygon walked for a top-right notch, then mirrored into place.
    nx, ny = x1 - x0, y1 - y0
    poly = [(0, 0), (w, 0), (w, d - ny), (w - nx, d - ny), (w - nx, d), (0, d)]
    rects = [(0, 0, w, d - ny), (0, d - ny, w - nx, d)]
    if not right:
        poly = [(w - x, y) for x, y in poly]
        rects = [(w - r[2], r[1], w - r[0], r[3]) for r in rects]
    if not top:
        poly = [(x, d - y) for x, y in poly]
        rects = [(r[0], d - r[3], r[2], d - r[1]) for r in rects]
    return poly, rects

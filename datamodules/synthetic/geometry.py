"""Surface primitives (rectangles, cylinder mantles, disks) and their vectorised point sampling.

Everything a synthetic room contains is a list of primitives with an NYU40 label, an object id,
a base colour and a role (object, wall, floor, ceiling). Sampling draws all points of a scan in
one pass: a multinomial over the primitives' weighted areas, then one closed-form map per kind.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

QUAD, TUBE, DISK = 0, 1, 2
OBJECT, WALL, FLOOR, CEILING = 0, 1, 2, 3  # role: sensor artefacts treat room surfaces differently


@dataclass
class Primitives:
    ptype: np.ndarray  # (P,) QUAD | TUBE | DISK
    geom: np.ndarray  # (P, 9): quad o,u,v; tube cx,cy,z0,r,h; disk cx,cy,z,r
    label: np.ndarray  # (P,) NYU40
    obj: np.ndarray  # (P,) object id
    colour: np.ndarray  # (P, 3) in [0, 1]
    role: np.ndarray  # (P,)
    group: np.ndarray  # (P,) wall index for walls, -1 otherwise
    weight: np.ndarray  # (P,) relative point density
    wave: np.ndarray  # (P, 2) amplitude, frequency of a fold along u (curtains)

    def area(self) -> np.ndarray:
        g = self.geom
        a = np.linalg.norm(np.cross(g[:, 3:6], g[:, 6:9]), axis=1)
        a = np.where(self.ptype == TUBE, 2 * np.pi * g[:, 3] * g[:, 4], a)
        return np.where(self.ptype == DISK, np.pi * g[:, 3] ** 2, a)


class Surfaces:
    """Accumulates primitives; :meth:`finish` turns them into arrays."""

    def __init__(self) -> None:
        self._rows: list[tuple] = []
        self._next_obj = 1
        self.muted = False  # while set, additions are dropped (an item absent from this visit)
        self.solids: list[tuple[float, ...]] = []  # AABBs (x0,y0,z0,x1,y1,z1) that hide room surfaces

    def new_obj(self) -> int:
        self._next_obj += 1
        return self._next_obj - 1

    def _add(self, ptype, geom, label, obj, colour, role, group, weight, wave) -> None:
        if self.muted:
            return
        g = np.zeros(9)
        g[:len(geom)] = geom
        self._rows.append((ptype, g, label, obj, np.asarray(colour, float), role, group, weight, wave))

    def quad(self, o, u, v, label, colour, obj, *, role=OBJECT, group=-1, weight=1.0,
             wave=(0.0, 0.0)) -> None:
        self._add(QUAD, np.concatenate([o, u, v]), label, obj, colour, role, group, weight, wave)

    def tube(self, cx, cy, z0, z1, r, label, colour, obj, *, top=True, weight=1.0) -> None:
        self._add(TUBE, (cx, cy, z0, r, z1 - z0), label, obj, colour, OBJECT, -1, weight, (0, 0))
        if top:
            self._add(DISK, (cx, cy, z1, r), label, obj, colour, OBJECT, -1, weight, (0, 0))

    def box(self, cx, cy, z0, sx, sy, sz, yaw, label, colour, obj, *, skip=("bottom",), solid=False,
            weight=1.0) -> None:
        """Box of size sx (local x), sy (local y, +y = front), sz standing on z0, turned by yaw."""
        c, s = np.cos(yaw), np.sin(yaw)
        x = np.array([c, s, 0.0]) * sx
        y = np.array([-s, c, 0.0]) * sy
        z = np.array([0.0, 0.0, sz])
        b = np.array([cx, cy, z0]) - x / 2 - y / 2
        faces = {"top": (b + z, x, y), "bottom": (b, x, y), "back": (b, x, z), "front": (b + y, x, z),
                 "left": (b, y, z), "right": (b + x, y, z)}
        for name, (o, u, v) in faces.items():
            if name not in skip:
                self.quad(o, u, v, label, colour, obj, weight=weight)
        if solid and not self.muted:
            corners = np.array([b, b + x, b + y, b + x + y])[:, :2]
            lo, hi = corners.min(0), corners.max(0)
            self.solids.append((lo[0], lo[1], z0, hi[0], hi[1], z0 + sz))

    def finish(self) -> Primitives:
        cols = list(zip(*self._rows))
        return Primitives(
            ptype=np.array(cols[0], np.int8), geom=np.stack(cols[1]), label=np.array(cols[2], np.uint16),
            obj=np.array(cols[3], np.int32), colour=np.stack(cols[4]), role=np.array(cols[5], np.int8),
            group=np.array(cols[6], np.int32), weight=np.array(cols[7], float),
            wave=np.array(cols[8], float).reshape(-1, 2))


@dataclass
class Points:
    xyz: np.ndarray  # (n, 3)
    prim: np.ndarray  # (n,) primitive index
    normal: np.ndarray  # (n, 3)
    s: np.ndarray  # (n,) first surface parameter in [0, 1] (along a wall for walls)
    t: np.ndarray  # (n,) second surface parameter in [0, 1] (height for walls)


def sample(p: Primitives, weights: np.ndarray, n: int, rng: np.random.Generator) -> Points:
    """``n`` points, distributed over the primitives in proportion to ``weights``."""
    counts = rng.multinomial(n, weights / weights.sum())
    idx = np.repeat(np.arange(len(weights)), counts)
    s, t = rng.random(n), rng.random(n)
    g = p.geom[idx]
    kind = p.ptype[idx]
    xyz = g[:, 0:3] + s[:, None] * g[:, 3:6] + t[:, None] * g[:, 6:9]
    face = np.cross(p.geom[:, 3:6], p.geom[:, 6:9])
    face /= np.maximum(np.linalg.norm(face, axis=1, keepdims=True), 1e-12)
    normal = face[idx]

    round_ = kind != QUAD
    if round_.any():
        gr, sr, tr = g[round_], s[round_], t[round_]
        theta = 2 * np.pi * sr
        cos, sin = np.cos(theta), np.sin(theta)
        tube = kind[round_] == TUBE
        rad = np.where(tube, gr[:, 3], gr[:, 3] * np.sqrt(tr))
        z = np.where(tube, gr[:, 2] + tr * gr[:, 4], gr[:, 2])
        xyz[round_] = np.stack([gr[:, 0] + rad * cos, gr[:, 1] + rad * sin, z], axis=1)
        normal[round_] = np.where(tube[:, None], np.stack([cos, sin, np.zeros_like(cos)], 1), [0.0, 0.0, 1.0])

    amp, freq = p.wave[idx, 0], p.wave[idx, 1]
    folded = amp > 0
    if folded.any():
        xyz[folded] += normal[folded] * (amp[folded] * np.sin(2 * np.pi * freq[folded] * s[folded]))[:, None]
    return Points(xyz=xyz, prim=idx, normal=normal, s=s, t=t)

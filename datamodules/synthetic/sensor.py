"""One visit of the RGB-D scanner: which surfaces it saw, how densely, with what noise, colour
and pose. Everything drawn here comes from the scan's own random stream, so re-scans of a
space differ in exactly these respects."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .furniture import Ctx
from .geometry import CEILING, OBJECT, WALL, sample

MIN_POINTS, MAX_POINTS = 20_000, 150_000  # per scan at scale 1 (ScanNet: ~150k on average, paper)


@dataclass
class Capture:
    xyz: np.ndarray  # float64 (n, 3), aligned frame
    rgb: np.ndarray  # uint8 (n, 3)
    label: np.ndarray  # uint16 (n,), NYU40
    pose: np.ndarray  # (4, 4) aligned -> raw


def _inside(xyz: np.ndarray, box, pad: float = 0.0) -> np.ndarray:
    x0, y0, z0, x1, y1, z1 = box
    return ((xyz[:, 0] >= x0 - pad) & (xyz[:, 0] <= x1 + pad) & (xyz[:, 1] >= y0 - pad)
            & (xyz[:, 1] <= y1 + pad) & (xyz[:, 2] >= z0 - pad) & (xyz[:, 2] <= z1 + pad))


def _in_boxes(xyz: np.ndarray, among: np.ndarray, boxes, pad: float = 0.0) -> np.ndarray:
    """Which points (of those flagged in ``among``) lie in any of the boxes."""
    idx = np.flatnonzero(among)
    sub, hit = xyz[idx], np.zeros(len(idx), bool)
    for box in boxes:
        hit |= _inside(sub, box, pad)
    out = np.zeros(len(xyz), bool)
    out[idx[hit]] = True
    return out


def _in_balls(xyz: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    out = np.zeros(len(xyz), bool)
    for c, r in zip(centres, radii):
        near = np.flatnonzero(np.abs(xyz[:, 0] - c[0]) < r)  # one cheap pass, then the exact test
        d2 = ((xyz[near] - c) ** 2).sum(axis=1)
        out[near[d2 < r * r]] = True
    return out


def _field(rng: np.random.Generator, xyz: np.ndarray, waves: int = 3, wavelength=(1.5, 6.0)) -> np.ndarray:
    """A smooth random field in [-1, 1] (sum of a few plane waves)."""
    k = rng.normal(size=(3, waves)) * np.array([[1.0], [1.0], [0.4]])
    k *= 2 * np.pi / (np.linalg.norm(k, axis=0) + 1e-9) / rng.uniform(*wavelength, waves)
    return np.cos(xyz @ k + rng.uniform(0, 2 * np.pi, waves)).mean(axis=1)


def capture(ctx: Ctx, rng: np.random.Generator, scale: float = 1.0) -> Capture:
    """One visit. ``rng`` draws what the visit is (effort, coverage, holes, lighting, pose), a
    stream seeded from it draws the points, so ``scale`` changes the density of the same scan."""
    room = ctx.room
    prims = ctx.s.finish()
    prng = np.random.default_rng(rng.integers(2**63))
    area = prims.area() * prims.weight
    role = prims.role

    # Scanning effort differs per surface; the ceiling is mostly out of the sensor's view.
    weights = area * rng.lognormal(0.0, 0.2, len(area))
    weights[role == CEILING] *= 0.0 if rng.random() < 0.7 else rng.uniform(0.05, 0.3)
    density = rng.uniform(700, 1400)  # points per m^2 before thinning
    target = np.clip(density * area[role != CEILING].sum(), MIN_POINTS, MAX_POINTS) * scale
    n = max(200, int(target / 0.7))  # thinning below keeps about 70 %
    pts = sample(prims, weights, n, prng)
    xyz, prim = pts.xyz, pts.prim
    prole = role[prim]
    keep = np.ones(n, bool)

    # Openings, and room surfaces hidden behind or under solid furniture.
    walls = prole == WALL
    keep &= ~_in_boxes(xyz, walls, room.cutouts)
    keep &= ~_in_boxes(xyz, prole != OBJECT, ctx.s.solids, 0.03)

    # Walls: scanned up to a height that varies per wall; whole stretches of some walls missing.
    group = np.maximum(prims.group[prim], 0)
    n_walls = int(prims.group.max()) + 1
    top = room.H * np.where(rng.random(n_walls) < 0.6, rng.uniform(0.55, 0.95, n_walls), 1.0)
    gap0 = rng.uniform(0, 1, n_walls)
    gap_len = np.where(rng.random(n_walls) < 0.3, rng.uniform(0.1, 0.6, n_walls), 0.0)
    in_gap = (pts.s >= gap0[group]) & (pts.s <= gap0[group] + gap_len[group])
    keep &= ~(walls & ((xyz[:, 2] > top[group]) | in_gap))
    ceiling = np.flatnonzero(prole == CEILING)
    keep[ceiling[_field(rng, xyz[ceiling]) < 0]] = False

    # Holes (unseen or reflective patches), partial coverage, uneven density.
    k = rng.poisson(2 + room.area / 6)
    keep &= ~_in_balls(xyz, sample(prims, weights, k, rng).xyz, rng.uniform(0.1, 0.6, k))
    theta = rng.uniform(0, 2 * np.pi)
    lost = rng.uniform(0.3, 0.65) if ctx.fragment else rng.uniform(0.03, 0.25) * (rng.random() < 0.5)
    if lost > 0:
        proj = xyz[:, :2] @ np.array([np.cos(theta), np.sin(theta)])
        keep &= proj < np.quantile(proj, 1 - lost)
    keep &= prng.random(n) < np.clip(0.65 + 0.35 * _field(rng, xyz, 4, (1.0, 5.0)), 0.15, 1.0)
    if not keep.any():
        keep[0] = True
    xyz, prim, normal = xyz[keep], prim[keep], pts.normal[keep]
    n = len(xyz)

    # Labels: unannotated objects and regions, as in ScanNet (NYU40 0).
    label = prims.label[prim].copy()
    objs = np.unique(prims.obj)
    unlabelled = objs[rng.random(len(objs)) < 0.04]
    label[np.isin(prims.obj[prim], unlabelled) & (prims.role[prim] == OBJECT)] = 0
    k = rng.poisson(2)
    label[_in_balls(xyz, sample(prims, weights, k, rng).xyz, rng.uniform(0.2, 0.8, k))] = 0

    # Colour: base colour, shading by surface orientation, uneven illumination, white balance.
    shade = 0.6 + 0.4 * np.abs(normal @ ctx.light)
    illum = rng.uniform(0.9, 1.1) * (1 + 0.1 * _field(rng, xyz, 2, (2.0, 8.0)))
    balance = 1 + rng.normal(0, 0.03, 3)
    rgb = prims.colour[prim] * (shade * illum)[:, None] * balance + prng.normal(0, 0.025, (n, 3))
    rgb = np.clip(rgb * 255 + 0.5, 0, 255).astype(np.uint8)

    # Depth noise with a heavy tail, and a few stray points.
    sigma = rng.uniform(0.002, 0.01)
    xyz = xyz + prng.normal(0, sigma, (n, 3)) * np.where(prng.random(n) < 0.03, 4.0, 1.0)[:, None]
    stray = prng.random(n) < 0.001
    if stray.any():
        xyz[stray] = prng.uniform(xyz.min(0), xyz.max(0), (int(stray.sum()), 3))
        label[stray] = 0

    # The sensor's frame: a random yaw about z and a random offset.
    yaw = rng.uniform(0, 2 * np.pi)
    c, s = np.cos(yaw), np.sin(yaw)
    pose = np.eye(4)
    pose[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    pose[:3, 3] = [rng.uniform(-3, 6), rng.uniform(-3, 6), rng.uniform(-0.3, 1.5)]
    return Capture(xyz=xyz, rgb=rgb, label=label.astype(np.uint16), pose=pose)

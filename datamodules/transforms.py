"""Augmentations as small seeded callables over one scene (docs/facts.md section 8).

A scene is a dict with ``xyz`` (N, 3) float32, ``rgb`` (N, 3) uint8 and ``sem`` (N,) int64;
every transform takes ``(scene, rng)`` with a numpy Generator and returns a new dict. Per-point
arrays are filtered together, so labels stay aligned. Colour is never rotated (a defect of the
authors' code rotated it with xyz).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PER_POINT = ("xyz", "rgb", "sem")


def _keep(scene: dict, mask: np.ndarray) -> dict:
    if not mask.any():  # never hand an empty scene downstream: keep one point
        mask = mask.copy()
        mask[0] = True
    out = dict(scene)
    for k in PER_POINT:
        if k in scene:
            out[k] = scene[k][mask]
    return out


def _check(ok: bool, message: str) -> None:
    if not ok:
        raise ValueError(message)


@dataclass
class RandomTranslation:
    """Shift by U(-max_shift, max_shift) metres per axis (z included)."""
    max_shift: float = 0.2

    def __post_init__(self) -> None:
        _check(self.max_shift >= 0, f"translation.max_shift must be >= 0, got {self.max_shift}")

    def __call__(self, scene: dict, rng: np.random.Generator) -> dict:
        shift = rng.uniform(-self.max_shift, self.max_shift, 3).astype(np.float32)
        return {**scene, "xyz": scene["xyz"] + shift}


@dataclass
class RandomRotationZ:
    """Rotate about the vertical (z) axis by U(0, 2 pi); z and colour are untouched."""
    max_angle: float = 2 * np.pi

    def __post_init__(self) -> None:
        _check(self.max_angle >= 0, f"rotation.max_angle must be >= 0, got {self.max_angle}")

    def __call__(self, scene: dict, rng: np.random.Generator) -> dict:
        a = rng.uniform(0.0, self.max_angle)
        c, s = np.cos(a), np.sin(a)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], dtype=np.float32)
        return {**scene, "xyz": scene["xyz"] @ rot.T}


@dataclass
class RandomScale:
    """Uniform isotropic scale U(low, high) (paper: 0.8 .. 1.25)."""
    low: float = 0.8
    high: float = 1.25

    def __post_init__(self) -> None:
        _check(0 < self.low <= self.high, f"scale needs 0 < low <= high, got low {self.low}, high {self.high}")

    def __call__(self, scene: dict, rng: np.random.Generator) -> dict:
        return {**scene, "xyz": scene["xyz"] * np.float32(rng.uniform(self.low, self.high))}


@dataclass
class Jitter:
    """Gaussian noise on xyz, sigma metres, clipped at +-clip (authors: 0.01, 0.05)."""
    sigma: float = 0.01
    clip: float = 0.05

    def __post_init__(self) -> None:
        _check(self.sigma >= 0 and self.clip >= 0, f"jitter sigma and clip must be >= 0, got {self.sigma}, {self.clip}")

    def __call__(self, scene: dict, rng: np.random.Generator) -> dict:
        noise = np.clip(rng.normal(0.0, self.sigma, scene["xyz"].shape), -self.clip, self.clip)
        return {**scene, "xyz": scene["xyz"] + noise.astype(np.float32)}


@dataclass
class RandomDropout:
    """Remove exactly ``round(ratio * N)`` points, chosen uniformly (paper: 12.5%)."""
    ratio: float = 0.125

    def __post_init__(self) -> None:
        _check(0 <= self.ratio < 1, f"dropout.ratio must be in [0, 1), got {self.ratio}")

    def __call__(self, scene: dict, rng: np.random.Generator) -> dict:
        n = len(scene["xyz"])
        drop = rng.choice(n, size=round(self.ratio * n), replace=False)
        mask = np.ones(n, dtype=bool)
        mask[drop] = False
        return _keep(scene, mask)


@dataclass
class CornerCutout:
    """Cut away one corner of the xy bounding box, over the full height.

    The removed box spans a fraction U(min_frac, max_frac) of the extent in x and in y,
    anchored at one of the four corners chosen at random; applied with probability ``p``.
    """
    min_frac: float = 0.1
    max_frac: float = 0.3
    p: float = 1.0

    def __post_init__(self) -> None:
        _check(0 <= self.min_frac <= self.max_frac < 1,
               f"cutout needs 0 <= min_frac <= max_frac < 1, got {self.min_frac}, {self.max_frac}")
        _check(0 <= self.p <= 1, f"cutout.p must be in [0, 1], got {self.p}")

    def __call__(self, scene: dict, rng: np.random.Generator) -> dict:
        if rng.uniform() >= self.p:
            return scene
        xy = scene["xyz"][:, :2]
        lo, hi = xy.min(0), xy.max(0)
        size = rng.uniform(self.min_frac, self.max_frac, 2) * (hi - lo)
        corner = rng.integers(0, 2, 2).astype(bool)  # per axis: cut at the high (True) or low end
        inside_x = np.where(corner[0], xy[:, 0] > hi[0] - size[0], xy[:, 0] < lo[0] + size[0])
        inside_y = np.where(corner[1], xy[:, 1] > hi[1] - size[1], xy[:, 1] < lo[1] + size[1])
        return _keep(scene, ~(inside_x & inside_y))


@dataclass
class Compose:
    transforms: list

    def __call__(self, scene: dict, rng: np.random.Generator) -> dict:
        for t in self.transforms:
            scene = t(scene, rng)
        return scene


def build_augmentation(cfg: dict | None) -> Compose:
    """From config data: ``{translation: {max_shift: 0.2}, rotation: {}, scale: false, ...}``.

    A key set to ``false``/``null`` (or absent) switches that augmentation off; ``true`` or a dict
    switches it on with defaults or the given arguments. Order is fixed: the geometric ones
    first, then dropout and cutout.
    """
    order = [("rotation", RandomRotationZ), ("scale", RandomScale), ("translation", RandomTranslation),
             ("jitter", Jitter), ("dropout", RandomDropout), ("cutout", CornerCutout)]
    cfg = dict(cfg or {})
    unknown = set(cfg) - {name for name, _ in order}
    if unknown:
        raise ValueError(f"unknown augmentation(s): {', '.join(sorted(unknown))}")
    ts = []
    for name, cls in order:
        v = cfg.get(name)
        if v is None or v is False:
            continue
        args = dict(v) if isinstance(v, dict) else {}
        for k, x in args.items():  # values given on the command line arrive as text
            if isinstance(x, str):
                try:
                    args[k] = float(x)
                except ValueError:
                    raise ValueError(f"augmentation {name}.{k} must be a number, got {x!r}") from None
        try:
            ts.append(cls(**args))
        except TypeError as e:  # an argument the augmentation does not have
            raise ValueError(f"augmentation {name}: {e}") from None
    return Compose(ts)

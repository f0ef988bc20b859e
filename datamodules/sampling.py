"""Point subsets: farthest point sampling (FPS) orders.

``prepare`` stores one FPS order per scan (the first 16384 points); every point count of the
sparsity study is a prefix of that one order, so the subsets are nested and need no FPS at
training time.
"""
from __future__ import annotations

import numpy as np
import torch

try:  # exact bucket-based FPS (KD-tree); ~0.2 s for 16384 of 150k points on one core
    import torch_quickfps as _quickfps
except ImportError:  # pragma: no cover - depends on the environment
    _quickfps = None


def _check(xyz: np.ndarray, k: int, start: int) -> tuple[np.ndarray, int]:
    xyz = np.asarray(xyz)
    if xyz.ndim != 2 or xyz.shape[1] != 3 or len(xyz) == 0:
        raise ValueError(f"fps: expected a non-empty (N, 3) array, got shape {xyz.shape}")
    if not 0 <= start < len(xyz):
        raise ValueError(f"fps: start index {start} outside 0..{len(xyz) - 1}")
    if k < 1:
        raise ValueError(f"fps: k must be positive, got {k}")
    if not np.isfinite(xyz).all():
        raise ValueError("fps: non-finite coordinates")
    return xyz, min(int(k), len(xyz))


def _fill_exhausted(order: np.ndarray, n: int) -> np.ndarray:
    """Replace repeated indices by the lowest unselected ones.

    Once every distinct position is chosen, all remaining distances are 0 and quickfps repeats
    an index; FPS is then indifferent, and taking unselected indices in increasing order is
    what the reference's first-argmax does, so the result stays a permutation prefix.
    """
    _, first = np.unique(order, return_index=True)
    if len(first) == len(order):
        return order
    seen = np.zeros(len(order), dtype=bool)
    seen[first] = True
    m = int(np.argmin(seen))  # first repeat: everything after it is filler
    chosen = np.zeros(n, dtype=bool)
    chosen[order[:m]] = True
    rest = np.flatnonzero(~chosen)[: len(order) - m]
    return np.concatenate([order[:m], rest]).astype(np.int64)


def fps_order_torch(xyz: np.ndarray, k: int, start: int = 0) -> np.ndarray:
    """Pure-torch FPS, the fallback without torch_quickfps: O(N k), ~0.4 ms per pick at 150k points.

    Float32 like quickfps; coordinates are kept as three planes, since reducing over the
    length-3 axis of an (N, 3) tensor is several times slower than three fused vector ops.
    """
    xyz, k = _check(xyz, k, start)
    x, y, z = torch.from_numpy(np.ascontiguousarray(xyz.T, dtype=np.float32))
    dist = torch.full((len(x),), float("inf"))
    d, t = torch.empty_like(dist), torch.empty_like(dist)
    order = torch.empty(k, dtype=torch.int64)
    cur = int(start)
    for i in range(k):
        order[i] = cur
        torch.sub(x, x[cur], out=d).mul_(d)
        d.addcmul_(torch.sub(y, y[cur], out=t), t)
        d.addcmul_(torch.sub(z, z[cur], out=t), t)
        torch.minimum(dist, d, out=dist)
        dist[cur] = -1.0  # chosen points stay below every candidate
        cur = int(torch.argmax(dist))
    return order.numpy()


def fps_order(xyz: np.ndarray, k: int, start: int = 0) -> np.ndarray:
    """Indices (int64, length ``min(k, N)``, all distinct) of ``xyz`` in farthest-point order.

    The first index is ``start``; each next one maximises the distance to those chosen so far.
    """
    xyz, k = _check(xyz, k, start)
    if _quickfps is None:
        return fps_order_torch(xyz, k, start)
    pts = torch.from_numpy(np.ascontiguousarray(xyz, dtype=np.float32))
    # The KD-tree height changes speed only, never the order. Measured on room surfaces: best
    # at 2^h ~ N / 1000 (h 7 at 150k points: 0.08 s, vs 0.14 s with quickfps' default).
    h = min(9, max(5, round(np.log2(len(xyz))) - 10))
    order = _quickfps.sample_idx(pts, k, h=h, start_idx=int(start)).numpy().astype(np.int64, copy=False)
    return _fill_exhausted(order, len(xyz))


def fps_order_reference(xyz: np.ndarray, k: int, start: int = 0) -> np.ndarray:
    """Brute-force float64 FPS in numpy, for tests; ties go to the lowest index."""
    xyz, k = _check(xyz, k, start)
    pts = np.asarray(xyz, dtype=np.float64)
    dist = np.full(len(pts), np.inf)
    order = np.empty(k, dtype=np.int64)
    cur = int(start)
    for i in range(k):
        order[i] = cur
        np.minimum(dist, ((pts - pts[cur]) ** 2).sum(1), out=dist)
        dist[cur] = -1.0
        cur = int(np.argmax(dist))
    return order

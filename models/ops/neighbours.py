"""Neighbour search: k nearest neighbours and ball query, batched and memory-bounded.

Brute force builds a (clouds x queries x points) distance block, so every op works through the
batch in blocks of at most ``max_bytes`` (whole clouds when they fit, query rows of one cloud
when one cloud does not): a 16 x 4096 x 4096 float32 matrix alone would be 1 GiB. Indices and
distances carry no gradient (neighbourhoods are piecewise constant in the inputs).
"""
from __future__ import annotations

from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import torch
from torch import Tensor

from models.ops.precision import full_precision

MAX_BLOCK_BYTES = 256 * 2**20

try:
    from scipy.spatial import cKDTree
except ImportError:  # optional: brute force is the fallback
    cKDTree = None

# k-d trees beat brute force on CPU only in low dimension (perf/points.py measures the cross-over).
KDTREE_MAX_DIM = 8


@full_precision
def pairwise_sqdist(a: Tensor, b: Tensor, exact: bool = False) -> Tensor:
    """Squared Euclidean distances (B, M, C) x (B, N, C) -> (B, M, N).

    ``exact`` differences the coordinates (no cancellation: right to the last bit near a radius
    threshold even far from the origin); otherwise |a|^2 - 2 a.b + |b|^2 as one batched matmul,
    the fast choice for high-dimensional features.
    """
    if exact:
        return torch.cdist(a, b, compute_mode="donot_use_mm_for_euclid_dist").square_()
    d = torch.baddbmm(a.square().sum(-1, keepdim=True), a, b.transpose(1, 2), alpha=-2)
    return d.add_(b.square().sum(-1).unsqueeze(1)).clamp_min_(0)


def _blocks(b: int, m: int, n: int, bytes_per_pair: int, max_bytes: int) -> Iterator[tuple[slice, slice]]:
    per_cloud = m * n * bytes_per_pair
    if per_cloud <= max_bytes:
        step = max(1, max_bytes // per_cloud)
        for s in range(0, b, step):
            yield slice(s, s + step), slice(0, m)
        return
    rows = max(1, max_bytes // (n * bytes_per_pair))
    for s in range(b):
        for t in range(0, m, rows):
            yield slice(s, s + 1), slice(t, t + rows)


def _knn_kdtree(query: Tensor, ref: Tensor, k: int) -> tuple[Tensor, Tensor]:
    q = query.detach().cpu().double().numpy()
    r = ref.detach().cpu().double().numpy()
    dist = np.empty(q.shape[:2] + (k,), dtype=np.float64)
    idx = np.empty(q.shape[:2] + (k,), dtype=np.int64)
    threads = max(1, torch.get_num_threads())

    def one(i: int, workers: int) -> None:
        # Unbalanced, non-compact trees build faster and query no slower on scanned surfaces
        # (perf/points.py); the result is the same exact kNN.
        tree = cKDTree(r[i], balanced_tree=False, compact_nodes=False)
        d, j = tree.query(q[i], k, workers=workers)
        dist[i], idx[i] = np.asarray(d).reshape(-1, k), np.asarray(j).reshape(-1, k)

    if len(q) >= threads > 1:  # one cloud per thread: tree builds run side by side too (no GIL)
        with ThreadPoolExecutor(threads) as pool:
            list(pool.map(lambda i: one(i, 1), range(len(q))))
    else:
        for i in range(len(q)):
            one(i, threads)
    return (torch.from_numpy(dist).square_().to(device=query.device, dtype=query.dtype),
            torch.from_numpy(idx).to(query.device))


@full_precision
def knn(x: Tensor, k: int, query: Tensor | None = None, backend: str = "auto", exact: bool = False,
        max_bytes: int = MAX_BLOCK_BYTES) -> tuple[Tensor, Tensor]:
    """The k nearest points of ``x`` (B, N, C) to each query (B, M, C; default: ``x`` itself).

    Returns (sqdist, idx), both (B, M, k), nearest first; a query that is one of the points finds
    itself first. ``backend``: ``torch`` (brute force, any device, any C), ``kdtree`` (scipy,
    exact distances) or ``auto`` (kdtree on CPU for C <= KDTREE_MAX_DIM). ``exact`` makes the
    torch path difference coordinates instead of using a matmul.
    """
    query = x if query is None else query
    b, n, c = x.shape
    m = query.shape[1]
    if not 0 < k <= n:
        raise ValueError(f"cannot find {k} neighbours among {n} points")
    if backend == "auto":
        use_tree = cKDTree is not None and x.device.type == "cpu" and c <= KDTREE_MAX_DIM
        backend = "kdtree" if use_tree else "torch"
    if backend == "kdtree":
        if cKDTree is None:
            raise RuntimeError("scipy is not installed")
        return _knn_kdtree(query, x, k)
    if backend != "torch":
        raise ValueError(f"unknown kNN backend {backend!r} (auto, torch, kdtree)")
    dist = torch.empty(b, m, k, dtype=x.dtype, device=x.device)
    idx = torch.empty(b, m, k, dtype=torch.long, device=x.device)
    with torch.no_grad():
        for bs, ms in _blocks(b, m, n, 2 * x.element_size(), max_bytes):
            q, r = query[bs, ms].detach(), x[bs].detach()
            if exact:
                dist[bs, ms], idx[bs, ms] = pairwise_sqdist(q, r, exact=True).topk(k, largest=False)
                continue
            # ranking a row needs only |b|^2 - 2 a.b, one matmul of [a, 1] with [-2 b, |b|^2]
            # (no extra pass over the block); |a|^2 is added to the k winners alone
            ones = torch.ones_like(q[..., :1])
            rank = torch.bmm(torch.cat([q, ones], -1),
                             torch.cat([-2 * r, r.square().sum(-1, keepdim=True)], -1).transpose(1, 2))
            top, idx[bs, ms] = rank.topk(k, largest=False)
            dist[bs, ms] = top.add_(q.square().sum(-1, keepdim=True)).clamp_min_(0)
    return dist, idx


@full_precision
def multi_scale_ball_query(centres: Tensor, xyz: Tensor, radii: Sequence[float], nsamples: Sequence[int],
                           max_bytes: int = MAX_BLOCK_BYTES) -> list[Tensor]:
    """:func:`ball_query` for several (radius, nsample) pairs sharing one distance computation."""
    if len(radii) != len(nsamples):
        raise ValueError("one nsample per radius")
    b, m, _ = centres.shape
    n = xyz.shape[1]
    outs = [torch.empty(b, m, s, dtype=torch.long, device=xyz.device) for s in nsamples]
    count_type = torch.int16 if n < 2**15 else torch.int32  # half the bytes of the running count
    with torch.no_grad():
        # distances (4 bytes) + mask (1) + running count (2 or 4) per pair
        for bs, ms in _blocks(b, m, n, 12, max_bytes):
            dist = torch.cdist(centres[bs, ms].detach(), xyz[bs].detach(),
                               compute_mode="donot_use_mm_for_euclid_dist")
            nearest = None
            for out, r, s in zip(outs, radii, nsamples):
                count = (dist < r).cumsum(-1, dtype=count_type)
                # the j-th point inside the ball is the first index where the running count reaches j
                want = torch.arange(1, s + 1, dtype=count_type, device=xyz.device)
                idx = torch.searchsorted(count, want.expand(*count.shape[:-1], s).contiguous())
                idx = torch.where(idx < n, idx, idx[..., :1])  # fewer than s inside: repeat the first
                empty = idx[..., 0] == n
                if bool(empty.any()):  # no point inside: fall back to the nearest point
                    nearest = dist.argmin(-1) if nearest is None else nearest
                    idx = torch.where(empty.unsqueeze(-1), nearest.unsqueeze(-1), idx)
                out[bs, ms] = idx
    return outs


def ball_query(centres: Tensor, xyz: Tensor, radius: float, nsample: int,
               max_bytes: int = MAX_BLOCK_BYTES) -> Tensor:
    """PointNet++ grouping: for each centre (B, M, 3), the first ``nsample`` points of ``xyz``
    (B, N, 3) in index order with distance < radius, as (B, M, nsample) int64.

    Balls with fewer points repeat their first one (the CUDA original's rule), so max pooling
    over the samples is unaffected; an empty ball (a centre that is not one of the points)
    takes its nearest point. Distances are exact differences, not a matmul, so points near
    the boundary are classified right far from the origin too.
    """
    return multi_scale_ball_query(centres, xyz, [radius], [nsample], max_bytes)[0]

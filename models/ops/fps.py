"""Farthest point sampling.

Two implementations of one definition: start at ``start_idx``, then repeatedly take the point
whose squared distance to the nearest chosen point is largest. The pure-torch loop breaks ties
by the lowest index (``argmax``) and runs on any device; on CPU ``torch_quickfps`` (bucketed,
exact) is ~50x faster at 150k points. Both return the same order on clouds without exact
distance ties; once every distinct position is chosen (duplicated points) both repeat indices,
but which duplicate they repeat differs.
"""
from __future__ import annotations

import torch
from torch import Tensor

from models.ops.precision import full_precision

try:
    import torch_quickfps as _quickfps
except ImportError:  # optional: the pure-torch loop is the fallback everywhere
    _quickfps = None


def farthest_point_sample_torch(xyz: Tensor, k: int, start_idx: int = 0) -> Tensor:
    """(B, N, C) -> (B, k) int64 indices. One vectorised step per sample, none per point."""
    b, n, c = xyz.shape
    rows = torch.arange(b, device=xyz.device)
    coords = xyz.transpose(1, 2).contiguous()  # (B, C, N): a reduction over C=3 is slow, C adds are not
    out = torch.empty(b, k, dtype=torch.long, device=xyz.device)
    nearest = torch.full((b, n), float("inf"), dtype=xyz.dtype, device=xyz.device)
    far = torch.full((b,), start_idx, dtype=torch.long, device=xyz.device)
    for i in range(k):
        out[:, i] = far
        centre = coords[rows, :, far].unsqueeze(-1)  # (B, C, 1)
        d = (coords[:, 0] - centre[:, 0]).square_()
        for j in range(1, c):  # the coordinates, summed in order like a plain sum over them
            diff = coords[:, j] - centre[:, j]
            d.addcmul_(diff, diff)
        torch.minimum(nearest, d, out=nearest)
        far = nearest.argmax(1)
    return out


@full_precision
def farthest_point_sample(xyz: Tensor, k: int, start_idx: int = 0, backend: str = "auto") -> Tensor:
    """Farthest point sampling of ``k`` points per cloud.

    Args:
        xyz: (B, N, C) or (N, C) coordinates.
        k: samples per cloud, at most N.
        start_idx: the first sample (deterministic; shuffle the input for a random start).
        backend: ``torch``, ``quickfps`` (CPU tensors) or ``auto`` (quickfps on CPU when installed).

    Returns:
        (B, k) or (k,) int64 indices in sampling order.
    """
    squeeze = xyz.dim() == 2
    if squeeze:
        xyz = xyz.unsqueeze(0)
    n = xyz.shape[1]
    if not 0 < k <= n:
        raise ValueError(f"cannot sample {k} of {n} points")
    if not 0 <= start_idx < n:
        raise ValueError(f"start_idx {start_idx} outside 0..{n - 1}")
    if backend == "auto":
        backend = "quickfps" if _quickfps is not None and xyz.device.type == "cpu" else "torch"
    with torch.no_grad():
        if backend == "quickfps":
            if _quickfps is None:
                raise RuntimeError("torch_quickfps is not installed")
            idx = _quickfps.sample_idx(xyz.detach().contiguous(), k, start_idx=start_idx).long()
        elif backend == "torch":
            idx = farthest_point_sample_torch(xyz.detach(), k, start_idx)
        else:
            raise ValueError(f"unknown FPS backend {backend!r} (auto, torch, quickfps)")
    return idx[0] if squeeze else idx

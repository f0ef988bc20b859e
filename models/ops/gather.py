"""Gather per-point rows by index, batched.

A single ``index_select`` on the flattened batch: its backward is one ``index_add_``, faster on
CPU than the ``index_put_`` behind advanced indexing, and no (B x N x ...) expansion is built.
"""
from __future__ import annotations

import torch
from torch import Tensor


def gather(x: Tensor, idx: Tensor) -> Tensor:
    """x (B, N, C), idx (B, *S) int64 in [0, N) -> (B, *S, C) with out[b, s] = x[b, idx[b, s]]."""
    b, n, c = x.shape
    if idx.shape[0] != b:
        raise ValueError(f"batch sizes differ: x {b}, idx {idx.shape[0]}")
    offset = (torch.arange(b, device=idx.device) * n).view(b, *([1] * (idx.dim() - 1)))
    flat = x.reshape(b * n, c).index_select(0, (idx + offset).reshape(-1))
    return flat.view(*idx.shape, c)

"""Gather -> matmul -> scatter over a kernel map, and the pooling reductions.

One Python loop runs over kernel offsets (at most k**3 = 125); everything per site is one
tensor op. The autograd function keeps only the input features and the map for backward
and gathers again there, instead of autograd storing one gathered copy of the input per
offset (27 copies for a 3x3x3 kernel).
"""
from __future__ import annotations

import torch
from torch import Tensor
from torch.autograd.function import once_differentiable

from models.sparse.coords import KernelMap


class _GatherMatmulScatter(torch.autograd.Function):
    @staticmethod
    def forward(ctx, feats: Tensor, weight: Tensor, kmap: KernelMap) -> Tensor:
        ctx.kmap = kmap
        ctx.save_for_backward(feats, weight)
        out = feats.new_zeros(kmap.n_out, weight.shape[2])
        ins, outs = kmap.pairs()
        for k in range(kmap.volume):
            if k == kmap.identity:
                out.add_(feats @ weight[k])
            elif kmap.counts[k]:
                out.index_add_(0, outs[k], feats.index_select(0, ins[k]) @ weight[k])
        return out

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_out: Tensor):
        feats, weight = ctx.saved_tensors
        kmap: KernelMap = ctx.kmap
        need_feats, need_weight = ctx.needs_input_grad[:2]
        grad_out = grad_out.contiguous()
        grad_feats = torch.zeros_like(feats) if need_feats else None
        grad_weight = torch.zeros_like(weight) if need_weight else None
        ins, outs = kmap.pairs()
        for k in range(kmap.volume):
            if k == kmap.identity:
                if need_feats:
                    grad_feats.add_(grad_out @ weight[k].T)
                if need_weight:
                    torch.mm(feats.T, grad_out, out=grad_weight[k])
            elif kmap.counts[k]:
                g = grad_out.index_select(0, outs[k])
                if need_feats:
                    grad_feats.index_add_(0, ins[k], g @ weight[k].T)
                if need_weight:
                    torch.mm(feats.index_select(0, ins[k]).T, g, out=grad_weight[k])
        return grad_feats, grad_weight, None


def sparse_conv(feats: Tensor, weight: Tensor, kmap: KernelMap) -> Tensor:
    """out[o] = sum over pairs (i, o) of offset k of feats[i] @ weight[k]; weight (K, C_in, C_out)."""
    if weight.shape[0] != kmap.volume:
        raise ValueError(f"weight has {weight.shape[0]} offsets, the kernel map {kmap.volume}")
    from models.sparse import backend  # late: the backend module imports this one

    if backend.use_spconv(feats):
        return backend.spconv_conv(feats, weight, kmap)
    return _GatherMatmulScatter.apply(feats, weight, kmap)


def sparse_max_pool(feats: Tensor, kmap: KernelMap) -> Tensor:
    """Max over each output's inputs (every output site has at least one by construction)."""
    ins, outs = kmap.in_idx, kmap.out_idx
    src = feats.index_select(0, ins)
    out = feats.new_full((kmap.n_out, feats.shape[1]), float("-inf"))
    return out.scatter_reduce(0, outs[:, None].expand_as(src), src, reduce="amax", include_self=False)


def sparse_avg_pool(feats: Tensor, kmap: KernelMap) -> Tensor:
    """Mean over each output's active inputs (empty sites do not count, as in MinkowskiEngine)."""
    out = feats.new_zeros(kmap.n_out, feats.shape[1]).index_add(0, kmap.out_idx, feats.index_select(0, kmap.in_idx))
    n = torch.bincount(kmap.out_idx, minlength=kmap.n_out).clamp_(min=1).to(feats.dtype)
    return out / n[:, None]


def global_avg_pool(feats: Tensor, batch_index: Tensor, batch_size: int) -> Tensor:
    out = feats.new_zeros(batch_size, feats.shape[1]).index_add(0, batch_index, feats)
    n = torch.bincount(batch_index, minlength=batch_size).clamp_(min=1).to(feats.dtype)
    return out / n[:, None]


def global_max_pool(feats: Tensor, batch_index: Tensor, batch_size: int) -> Tensor:
    """Per-sample max; a sample without sites gets zeros rather than -inf."""
    out = feats.new_zeros(batch_size, feats.shape[1])
    return out.scatter_reduce(0, batch_index[:, None].expand_as(feats), feats, reduce="amax", include_self=False)

"""Gather -> matmul -> scatter over a kernel map, and the pooling reductions.

One Python loop runs over kernel offsets (at most k**3 = 125); everything per site is one
tensor op. The autograd functions keep only the input features and the map for backward
and gather again there, instead of autograd storing one gathered copy of the input per
offset (27 copies for a 3x3x3 kernel).

Schedules of the same sum:
- per offset (the default): gather the offset's input rows, one matmul with W[k], index_add
  into the output rows; the centre of a submanifold kernel is a plain matmul. It multiplies
  exactly the existing pairs. Under bfloat16 autocast, convs with 16 or more input channels
  multiply in bfloat16 and sum in float32 (1.9x on the multi-task net's convs, forward and
  backward, one thread); the narrower stems stay float32.
- im2col, for a single input channel (the xyz-only stem, conv0 of an xyz-only U-Net): one
  (N_out, K) matrix of each output's inputs (zero where a neighbour is missing) and one
  matmul, because K rank-1 products and K scatters of C_out-wide rows cost more than one
  flat gather of K scalars per output (2x faster on the stem of a 5 cm room batch; with 3
  channels the row gather made it 2x slower instead, so colour stays per offset). A strided
  map built through the coarse blocks gathers whole blocks instead (one row of s**3 inputs
  per neighbouring coarse site), which needs no (K, N_out) index table at all: the k5 s2
  stem reads 27 blocks of 8 rather than 125 single voxels. Both multiply zeros where voxels
  are empty, so their FLOPs overstate the work; :func:`per_offset_only` counts exact FLOPs.

"""
from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import torch
from torch import Tensor
from torch.autograd.function import once_differentiable

from models.sparse.backend import spconv_conv, use_spconv
from models.sparse.coords import KernelMap


def _rows(n: int) -> int:
    """``n`` rounded up to 64, 96, 128, 192, 256, ...: at most half as many rows again, a fifth on average."""
    if n <= 64:
        return 64
    top = 1 << (n - 1).bit_length()
    return top * 3 // 4 if n <= top * 3 // 4 else top


def _padded(kmap: KernelMap) -> tuple[list[Tensor], list[Tensor]]:
    """Per offset, the input and output rows padded to :func:`_rows` with the zero row past the end."""
    if "padded" not in kmap.cache:
        def pad(index: Tensor, n: int, fill: int) -> Tensor:
            return torch.cat([index, index.new_full((_rows(n) - n,), fill)])

        ins, outs = kmap.pairs()
        kmap.cache["padded"] = ([pad(i, n, kmap.n_in) for i, n in zip(ins, kmap.counts)],
                                [pad(o, n, kmap.n_out) for o, n in zip(outs, kmap.counts)])
    return kmap.cache["padded"]


def _low(x: Tensor, dtype: torch.dtype) -> Tensor:
    """``x`` in ``dtype`` with zero rows after it: at least one, and up to :func:`_rows` of its length."""
    out = x.new_zeros(max(_rows(len(x)), len(x) + 1), x.shape[1], dtype=dtype)
    out[:len(x)] = x
    return out


def _mm_into(out: Tensor, a: Tensor, b: Tensor) -> None:
    if out.dtype == a.dtype:
        torch.mm(a, b, out=out)
    else:
        out.copy_(a @ b)


def _same(n: int) -> int:
    return n


class _GatherMatmulScatter(torch.autograd.Function):
    """Per offset: gather the input rows, one matmul with W[k], index_add into the output rows.

    ``dtype`` (bfloat16 under autocast): the products in it, while the sums, the output and the
    gradients stay in float32. oneDNN, which multiplies bfloat16 on a CPU, builds a kernel for
    every new matrix shape (about 1.5 ms each), and every offset of every batch has its own
    number of pairs; so those products run on rows padded with zeros to one of a few sizes
    (:func:`_rows`), whose kernels are built once. float32 (MKL) needs no padding.
    """

    @staticmethod
    def forward(ctx, feats: Tensor, weight: Tensor, kmap: KernelMap, dtype: torch.dtype | None = None) -> Tensor:
        ctx.kmap, ctx.dtypes = kmap, (feats.dtype, weight.dtype)
        sums, n_in = feats.dtype, kmap.n_in
        rows, (gather, _) = (_rows, _padded(kmap)) if dtype else (_same, kmap.pairs())
        x, w = (_low(feats, dtype), weight.to(dtype)) if dtype else (feats, weight)
        ctx.save_for_backward(x, w)
        outs = kmap.pairs()[1]
        if kmap.identity is not None:  # starts the sum without a separate zero fill
            out = (x[:rows(n_in)] @ w[kmap.identity])[:n_in].to(sums)
        else:
            out = feats.new_zeros(kmap.n_out, weight.shape[2])
        for k in range(kmap.volume):
            n = kmap.counts[k]
            if k != kmap.identity and n:
                out.index_add_(0, outs[k], (x.index_select(0, gather[k]) @ w[k])[:n].to(sums))
        return out

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_out: Tensor):
        x, w = ctx.saved_tensors
        kmap: KernelMap = ctx.kmap
        feats_dtype, weight_dtype = ctx.dtypes
        n_in, n_out = kmap.n_in, kmap.n_out
        mixed = x.dtype != feats_dtype
        need_feats, need_weight = ctx.needs_input_grad[:2]
        rows, (gather_in, gather_out) = (_rows, _padded(kmap)) if mixed else (_same, kmap.pairs())
        g = _low(grad_out, x.dtype) if mixed else grad_out.contiguous()
        ins = kmap.pairs()[0]
        grad_feats = grad_weight = None
        if need_feats:
            if kmap.identity is not None:
                grad_feats = (g[:rows(n_out)] @ w[kmap.identity].T)[:n_in].to(feats_dtype)
            else:
                grad_feats = grad_out.new_zeros(n_in, x.shape[1], dtype=feats_dtype)
        if need_weight:
            grad_weight = grad_out.new_empty(w.shape, dtype=weight_dtype)  # every slice is written below
        for k in range(kmap.volume):
            n = kmap.counts[k]
            if k == kmap.identity:
                if need_weight:
                    m = rows(n_in)
                    _mm_into(grad_weight[k], x[:m].T, g[:m])
            elif n:
                gk = g.index_select(0, gather_out[k])
                if need_feats:
                    grad_feats.index_add_(0, ins[k], (gk @ w[k].T)[:n].to(feats_dtype))
                if need_weight:
                    _mm_into(grad_weight[k], x.index_select(0, gather_in[k]).T, gk)
            elif need_weight:
                grad_weight[k].zero_()
        return grad_feats, grad_weight, None, None


_IM2COL = True
# Convs with fewer input channels stay float32 under autocast: a stem's 1-3 x 32 products gain
# nothing from bfloat16, and the casts cost more than they save (the colour stem ran 0.6x).
MIXED_MIN_CHANNELS = 16


@contextmanager
def per_offset_only() -> Iterator[None]:
    """Run every conv per offset, e.g. to count FLOPs of the existing pairs only."""
    global _IM2COL
    saved, _IM2COL = _IM2COL, False
    try:
        yield
    finally:
        _IM2COL = saved


class _Im2colMatmul(torch.autograd.Function):
    """Single input channel: columns (K, N_out) of the inputs, zero where missing."""

    @staticmethod
    def _columns(feats: Tensor, table: Tensor) -> Tensor:
        padded = torch.cat([feats.view(-1), feats.new_zeros(1)])
        return padded.index_select(0, table.view(-1)).view(table.shape)

    @staticmethod
    def forward(ctx, feats: Tensor, weight: Tensor, kmap: KernelMap) -> Tensor:
        ctx.kmap = kmap
        ctx.save_for_backward(feats, weight)
        return _Im2colMatmul._columns(feats, kmap.table).T @ weight[:, 0]

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_out: Tensor):
        feats, weight = ctx.saved_tensors
        table = ctx.kmap.table
        grad_feats = grad_weight = None
        if ctx.needs_input_grad[1]:
            grad_weight = (_Im2colMatmul._columns(feats, table) @ grad_out).view(weight.shape)
        if ctx.needs_input_grad[0]:
            grad_cols = weight[:, 0] @ grad_out.T  # (K, N_out), laid out like the table
            grad_feats = feats.new_zeros(len(feats) + 1).index_add_(0, table.view(-1), grad_cols.reshape(-1))
            grad_feats = grad_feats[:-1, None]
        return grad_feats, grad_weight, None


class _BlockIm2colMatmul(torch.autograd.Function):
    """Single input channel, strided map with blocks: (N_out, J * s**3) columns of whole blocks."""

    @staticmethod
    def _columns(feats: Tensor, kmap: KernelMap) -> Tensor:
        blocks = kmap.blocks
        padded = torch.cat([feats.view(-1), feats.new_zeros(1)])
        per_block = padded.index_select(0, blocks.children.T.reshape(-1)).view(blocks.children.shape[1], -1)
        return per_block.index_select(0, blocks.rows.view(-1)).view(len(blocks.rows), -1)

    @staticmethod
    def _block_weight(weight: Tensor, kmap: KernelMap) -> Tensor:
        width = kmap.blocks.rows.shape[1] * kmap.blocks.children.shape[0]
        return weight.new_zeros(width, weight.shape[2]).index_copy_(0, kmap.blocks.weight_rows, weight[:, 0])

    @staticmethod
    def forward(ctx, feats: Tensor, weight: Tensor, kmap: KernelMap) -> Tensor:
        ctx.kmap = kmap
        ctx.save_for_backward(feats, weight)
        return _BlockIm2colMatmul._columns(feats, kmap) @ _BlockIm2colMatmul._block_weight(weight, kmap)

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_out: Tensor):
        feats, weight = ctx.saved_tensors
        kmap: KernelMap = ctx.kmap
        grad_feats = grad_weight = None
        if ctx.needs_input_grad[1]:
            grad_blocks = _BlockIm2colMatmul._columns(feats, kmap).T @ grad_out
            grad_weight = grad_blocks.index_select(0, kmap.blocks.weight_rows).view(weight.shape)
        if ctx.needs_input_grad[0]:  # the first layer's input never needs it; kept exact anyway
            grad_cols = grad_out @ _BlockIm2colMatmul._block_weight(weight, kmap).T  # (N_out, J * s**3)
            children, rows = kmap.blocks.children, kmap.blocks.rows
            per_block = grad_out.new_zeros(children.shape[1], children.shape[0])
            per_block.index_add_(0, rows.view(-1), grad_cols.view(-1, children.shape[0]))
            grad_feats = feats.new_zeros(len(feats) + 1).index_add_(0, children.T.reshape(-1), per_block.view(-1))
            grad_feats = grad_feats[:-1, None]
        return grad_feats, grad_weight, None


def sparse_conv(feats: Tensor, weight: Tensor, kmap: KernelMap) -> Tensor:
    """out[o] = sum over pairs (i, o) of offset k of feats[i] @ weight[k]; weight (K, C_in, C_out)."""
    if weight.shape[0] != kmap.volume:
        raise ValueError(f"weight has {weight.shape[0]} offsets, the kernel map {kmap.volume}")
    device = feats.device.type
    if torch.is_autocast_enabled(device):
        dtype = torch.get_autocast_dtype(device)
        with torch.autocast(device, enabled=False):
            if use_spconv(feats):  # its fused kernel takes one dtype
                return spconv_conv(feats.to(dtype), weight.to(dtype), kmap)
            if feats.shape[1] >= MIXED_MIN_CHANNELS:
                # Products in bfloat16, sums in float32: a bfloat16 index_add_ is slower than the
                # float32 one on a CPU and rounds every partial sum (docs/architecture.md).
                return _GatherMatmulScatter.apply(feats.float(), weight.float(), kmap, dtype)
            return sparse_conv(feats.float(), weight.float(), kmap)
    if use_spconv(feats):
        return spconv_conv(feats, weight, kmap)
    if _IM2COL and feats.shape[1] == 1 and kmap.volume > 1:
        if kmap.blocks is not None:
            return _BlockIm2colMatmul.apply(feats, weight, kmap)
        return _Im2colMatmul.apply(feats, weight, kmap)
    return _GatherMatmulScatter.apply(feats, weight, kmap)


def sparse_max_pool(feats: Tensor, kmap: KernelMap) -> Tensor:
    """Max over each output's inputs; 0 at an output no input reaches (kernel smaller than stride)."""
    src = feats.index_select(0, kmap.in_idx)
    out = feats.new_zeros(kmap.n_out, feats.shape[1])  # include_self=False: kept only where empty
    return out.scatter_reduce(0, kmap.out_idx[:, None].expand_as(src), src, reduce="amax", include_self=False)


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

"""Gather -> matmul -> scatter over a kernel map, and the pooling reductions.

One Python loop runs over kernel offsets (at most k**3 = 125); everything per site is one
tensor op. The autograd functions keep only the input features and the map for backward
and gather again there, instead of autograd storing one gathered copy of the input per
offset (27 copies for a 3x3x3 kernel).

Schedules of the same sum:
- per offset (the default): gather the offset's input rows, one matmul with W[k], index_add
  into the output rows; the centre of a submanifold kernel is a plain matmul. It multiplies
  exactly the existing pairs.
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


class _GatherMatmulScatter(torch.autograd.Function):
    @staticmethod
    def forward(ctx, feats: Tensor, weight: Tensor, kmap: KernelMap) -> Tensor:
        ctx.kmap = kmap
        ctx.save_for_backward(feats, weight)
        ins, outs = kmap.pairs()
        if kmap.identity is not None:  # starts the sum without a separate zero fill
            out = feats @ weight[kmap.identity]
        else:
            out = feats.new_zeros(kmap.n_out, weight.shape[2])
        for k in range(kmap.volume):
            if k != kmap.identity and kmap.counts[k]:
                out.index_add_(0, outs[k], feats.index_select(0, ins[k]) @ weight[k])
        return out

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_out: Tensor):
        feats, weight = ctx.saved_tensors
        kmap: KernelMap = ctx.kmap
        need_feats, need_weight = ctx.needs_input_grad[:2]
        grad_out = grad_out.contiguous()
        ins, outs = kmap.pairs()
        grad_feats = grad_weight = None
        if need_feats:
            if kmap.identity is not None:
                grad_feats = grad_out @ weight[kmap.identity].T
            else:
                grad_feats = feats.new_zeros(feats.shape)
        if need_weight:
            grad_weight = torch.empty_like(weight)  # every slice is written below
        for k in range(kmap.volume):
            if k == kmap.identity:
                if need_weight:
                    torch.mm(feats.T, grad_out, out=grad_weight[k])
            elif kmap.counts[k]:
                g = grad_out.index_select(0, outs[k])
                if need_feats:
                    grad_feats.index_add_(0, ins[k], g @ weight[k].T)
                if need_weight:
                    torch.mm(feats.index_select(0, ins[k]).T, g, out=grad_weight[k])
            elif need_weight:
                grad_weight[k].zero_()
        return grad_feats, grad_weight, None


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


class _MixedGatherMatmulScatter(torch.autograd.Function):
    """Per offset, products in ``dtype`` (bfloat16), sums, output and gradients in float32.

    oneDNN, which multiplies bfloat16 on a CPU, builds a kernel for every new matrix shape (about
    1.5 ms each), and every offset of every batch has its own number of pairs. So each product
    runs on rows padded with zeros to one of a few sizes (:func:`_rows`), whose kernels are built
    once: at most a third more work instead of a kernel build per product.
    """

    @staticmethod
    def forward(ctx, feats: Tensor, weight: Tensor, kmap: KernelMap, dtype: torch.dtype) -> Tensor:
        ctx.kmap, ctx.dtypes = kmap, (feats.dtype, weight.dtype)
        n_in = kmap.n_in
        low = feats.new_zeros(max(_rows(n_in), n_in + 1), feats.shape[1], dtype=dtype)  # row n_in: zeros
        low[:n_in] = feats
        weight = weight.to(dtype)
        ctx.save_for_backward(low, weight)
        outs, padded_ins = kmap.pairs()[1], _padded(kmap)[0]
        if kmap.identity is not None:
            out = (low[:_rows(n_in)] @ weight[kmap.identity])[:n_in].to(feats.dtype)
        else:
            out = feats.new_zeros(kmap.n_out, weight.shape[2])
        for k in range(kmap.volume):
            n = kmap.counts[k]
            if k != kmap.identity and n:
                rows = low.index_select(0, padded_ins[k])
                out.index_add_(0, outs[k], (rows @ weight[k])[:n].to(feats.dtype))
        return out

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_out: Tensor):
        low, weight = ctx.saved_tensors
        kmap: KernelMap = ctx.kmap
        feats_dtype, weight_dtype = ctx.dtypes
        n_in, n_out = kmap.n_in, kmap.n_out
        need_feats, need_weight = ctx.needs_input_grad[:2]
        grad = grad_out.new_zeros(max(_rows(n_out), n_out + 1), grad_out.shape[1], dtype=low.dtype)
        grad[:n_out] = grad_out
        ins = kmap.pairs()[0]
        padded_ins, padded_outs = _padded(kmap)
        grad_feats = grad_weight = None
        if need_feats:
            if kmap.identity is not None:
                grad_feats = (grad[:_rows(n_out)] @ weight[kmap.identity].T)[:n_in].to(feats_dtype)
            else:
                grad_feats = grad_out.new_zeros(n_in, low.shape[1], dtype=feats_dtype)
        if need_weight:
            grad_weight = grad_out.new_empty(weight.shape, dtype=weight_dtype)  # every slice is written below
        for k in range(kmap.volume):
            n = kmap.counts[k]
            if k == kmap.identity:
                if need_weight:
                    m = _rows(n_in)
                    grad_weight[k] = low[:m].T @ grad[:m]
            elif n:
                g = grad.index_select(0, padded_outs[k])
                if need_feats:
                    grad_feats.index_add_(0, ins[k], (g @ weight[k].T)[:n].to(feats_dtype))
                if need_weight:
                    grad_weight[k] = low.index_select(0, padded_ins[k]).T @ g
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
                return _MixedGatherMatmulScatter.apply(feats.float(), weight.float(), kmap, dtype)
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

"""EdgeConv's BatchNorm + activation + max over neighbours, without the per-edge tensors.

The literal EdgeConv builds pre-activations e_ij = P_j + Q_i for all N x k edges (P, Q: the
factorised per-point products, see models/dgcnn.py), normalises them with batch statistics,
applies LeakyReLU and takes the max over j. BatchNorm is a per-channel affine map a*e + b and
LeakyReLU is increasing, so the max over j of act(a*e_ij + b) is act(a*max_j e_ij + b) when
a >= 0 and act(a*min_j e_ij + b) when a < 0 (sign(a) = sign(gamma)). The batch statistics are
sums over edges, and those reduce to per-point sums:

    sum_ij e_ij   = sum_j deg_j P_j + k sum_i Q_i
    sum_ij e_ij^2 = sum_j deg_j P_j^2 + 2 sum_i Q_i S_i + k sum_i Q_i^2,   S_i = sum_{j in N(i)} P_j

(deg_j: how many neighbourhoods contain j; computed on centred P and Q, so nothing cancels).
Only S and the max need the neighbours, and :func:`neighbour_sum_max` computes both without
keeping any N x k x C tensor for the backward pass. Same function, same gradients and
same running statistics as the literal form (tests/models/test_dgcnn.py compares them).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch.autograd.function import once_differentiable

from models.ops.neighbours import MAX_BLOCK_BYTES

# A CPU gathers a block of neighbours fastest while it stays in cache: 4 MiB blocks ran the
# max's forward and backward 1.6-2.2x faster than 256 MiB ones (C = 64-256, k = 20, 8192 points).
CPU_BLOCK_BYTES = 4 * 2**20


def _flat_neighbours(idx: Tensor, n: int) -> Tensor:
    b = idx.shape[0]
    return (idx + (torch.arange(b, device=idx.device) * n).view(b, 1, 1)).reshape(b * n, -1)


class NeighbourMax(torch.autograd.Function):
    """(rows (M, C), flat (M, k) row indices) -> max_j rows[flat_ij], (M, C).

    The forward gathers the neighbours in cache-sized blocks and keeps, per (point, channel),
    only the row that won; the backward scatters the gradient to those rows. Ties send it to one
    of them, as ``torch.max`` over a dimension does (the literal EdgeConv's ``.max(2)``).
    """

    @staticmethod
    def forward(ctx, rows: Tensor, flat: Tensor, max_bytes: int = MAX_BLOCK_BYTES):
        m, c = rows.shape
        k = flat.shape[1]
        if rows.device.type == "cpu":
            max_bytes = min(max_bytes, CPU_BLOCK_BYTES)
        top = rows.new_empty(m, c)
        first = torch.empty(m, c, dtype=torch.uint8 if k < 256 else torch.int32, device=rows.device)
        # k - j for the j-th neighbour: the max of it over the tied entries names the first of
        # them. amax, eq and this max ran 1.5-3x faster than torch.max(dim) (its indices are a
        # strided reduction; amax's is vectorised).
        rank = torch.arange(k, 0, -1, dtype=first.dtype, device=rows.device).view(1, k, 1)
        step = max(1, max_bytes // (k * c * rows.element_size()))
        for s in range(0, m, step):
            g = rows.index_select(0, flat[s:s + step].reshape(-1)).view(-1, k, c)
            torch.amax(g, 1, out=top[s:s + step])
            torch.amax(torch.eq(g, top[s:s + step].unsqueeze(1)) * rank, 1, out=first[s:s + step])
        arg = (k - first.long()).clamp_(max=k - 1)  # a NaN ties with nothing: take the last
        ctx.save_for_backward(flat.gather(1, arg))
        return top

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_top: Tensor):
        (winner,) = ctx.saved_tensors
        return grad_top.new_zeros(winner.shape).scatter_add_(0, winner, grad_top.contiguous()), None, None


def neighbour_sum_max(p: Tensor, idx: Tensor, max_bytes: int = MAX_BLOCK_BYTES) -> tuple[Tensor, Tensor]:
    """(P (B, N, C), idx (B, N, k)) -> (sum_j P[idx_ij], max_j P[idx_ij]), each (B, N, C).

    The sum is ``embedding_bag`` (a fused gather-sum whose backward is a scatter of the
    gradient); neither keeps an N x k x C tensor. Duplicated points (padding) tie in the max:
    the gradient goes to one copy, and since the copies compute the same features in every
    layer, the weight gradients are those of sharing it (tests/models/test_dgcnn.py).
    """
    b, n, c = p.shape
    flat, rows = _flat_neighbours(idx, n), p.reshape(b * n, c)
    total = F.embedding_bag(flat, rows, mode="sum")
    return total.view(b, n, c), NeighbourMax.apply(rows, flat, max_bytes).view(b, n, c)


def edge_norm_act_max(p: Tensor, q: Tensor, idx: Tensor, norm: nn.BatchNorm1d, act: nn.Module) -> Tensor:
    """max_j act(norm(p[idx_ij] + q_i)) for (B, N, C) p, q and (B, N, k) idx, as (B, N, C).

    ``norm`` is used and updated exactly as ``norm(edges)`` would be (training: batch
    statistics over all B*N*k edges, running averages updated; eval: running statistics).
    """
    if torch.is_autocast_enabled(p.device.type):  # statistics in float32, as autocast runs batch_norm
        p, q = p.float(), q.float()
    b, n, c = p.shape
    k = idx.shape[-1]
    gamma = norm.weight if norm.affine else torch.ones(c, dtype=p.dtype, device=p.device)
    sign = torch.where(gamma.detach() >= 0, 1.0, -1.0).to(p.dtype)
    nbr_sum, nbr_top = neighbour_sum_max(p * sign, idx)
    chosen = nbr_top * sign + q  # the edge whose activation is the max, per channel
    if norm.training or norm.running_mean is None:
        edges = b * n * k
        degree = torch.bincount(_flat_neighbours(idx, n).reshape(-1), minlength=b * n).to(p.dtype)
        degree = degree.view(b, n, 1)
        mean_p = (degree * p).sum((0, 1)) / edges
        mean_q = q.mean((0, 1))
        pc, qc = p - mean_p, q - mean_q
        sc = nbr_sum * sign - k * mean_p  # sum over the neighbourhood of the centred p
        var = ((degree * pc.square()).sum((0, 1)) + 2 * (qc * sc).sum((0, 1))
               + k * qc.square().sum((0, 1))) / edges
        mean = mean_p + mean_q
        if norm.training and norm.running_mean is not None:
            _update_running_stats(norm, mean.detach(), var.detach() * edges / max(edges - 1, 1))
    else:
        mean, var = norm.running_mean, norm.running_var
    y = (chosen - mean) * torch.rsqrt(var + norm.eps) * gamma
    if norm.affine:
        y = y + norm.bias
    return act(y)


@torch.no_grad()
def _update_running_stats(norm: nn.BatchNorm1d, mean: Tensor, unbiased_var: Tensor) -> None:
    norm.num_batches_tracked.add_(1)
    momentum = norm.momentum if norm.momentum is not None else 1.0 / float(norm.num_batches_tracked)
    norm.running_mean.lerp_(mean, momentum)
    norm.running_var.lerp_(unbiased_var, momentum)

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
Only S and the max need the neighbours, and :class:`NeighbourSumMax` computes both in blocks
without keeping any N x k x C tensor for the backward pass. Same function, same gradients and
same running statistics as the literal form (tests/models/test_dgcnn.py compares them).
"""
from __future__ import annotations

import torch
from torch import Tensor, nn

from models.ops.neighbours import MAX_BLOCK_BYTES


def _flat_neighbours(idx: Tensor, n: int) -> Tensor:
    b = idx.shape[0]
    return (idx + (torch.arange(b, device=idx.device) * n).view(b, 1, 1)).reshape(b * n, -1)


class NeighbourSumMax(torch.autograd.Function):
    """(P (B, N, C), idx (B, N, k)) -> (sum_j P[idx_ij], max_j P[idx_ij]), each (B, N, C).

    The backward re-gathers P block by block; ties in the max share its gradient equally
    (like ``amax``), so duplicated points (padding) are handled consistently.
    """

    @staticmethod
    def forward(ctx, p: Tensor, idx: Tensor, max_bytes: int = MAX_BLOCK_BYTES):
        b, n, c = p.shape
        flat, rows = _flat_neighbours(idx, n), p.reshape(b * n, c)
        k = flat.shape[1]
        total, top = torch.empty_like(rows), torch.empty_like(rows)
        step = max(1, max_bytes // (k * c * p.element_size()))
        for s in range(0, b * n, step):
            g = rows.index_select(0, flat[s:s + step].reshape(-1)).view(-1, k, c)
            torch.sum(g, 1, out=total[s:s + step])
            torch.amax(g, 1, out=top[s:s + step])
        ctx.save_for_backward(p, idx, top)
        ctx.max_bytes = max_bytes
        return total.view(b, n, c), top.view(b, n, c)

    @staticmethod
    def backward(ctx, grad_sum: Tensor | None, grad_max: Tensor | None):
        p, idx, top = ctx.saved_tensors
        b, n, c = p.shape
        flat, rows = _flat_neighbours(idx, n), p.reshape(b * n, c)
        k = flat.shape[1]
        zeros = torch.zeros(b * n, 1, c, dtype=p.dtype, device=p.device)
        g_sum = zeros if grad_sum is None else grad_sum.reshape(b * n, 1, c)
        g_max = zeros if grad_max is None else grad_max.reshape(b * n, 1, c)
        grad = torch.zeros_like(rows)
        count_type = torch.uint8 if k < 256 else torch.int32
        step = max(1, ctx.max_bytes // (k * c * p.element_size()))
        for s in range(0, b * n, step):
            cols = flat[s:s + step].reshape(-1)
            m = len(cols) // k
            tie = rows.index_select(0, cols).view(m, k, c) == top[s:s + step].unsqueeze(1)
            # per (point, channel), not per edge; a uint8 count avoids an int64 copy of the mask
            count = tie.view(torch.uint8).sum(1, keepdim=True, dtype=count_type)
            share = g_max[s:s + step] / count
            edge = torch.where(tie, share + g_sum[s:s + step], g_sum[s:s + step])
            grad.index_add_(0, cols, edge.view(-1, c))
        return grad.view(b, n, c), None, None


def neighbour_sum_max(p: Tensor, idx: Tensor, max_bytes: int = MAX_BLOCK_BYTES) -> tuple[Tensor, Tensor]:
    return NeighbourSumMax.apply(p, idx, max_bytes)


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

"""Max pooling over one dimension (points, or the samples of a ball), with a lean backward.

``x.max(dim)`` computes indices through a slow strided arg-reduction on CPU (150 ms for a
16 x 888 x 1024 tensor on one core, ``amax`` 10 ms); ``amax``'s own backward is slower still.
Here the forward is ``amax`` and the backward rebuilds the positions of the maxima with one
comparison against the saved input: 16 x 888 x 1024 forward + backward in ~50 ms instead of
~160 ms. Ties (duplicated points, as padding makes) share the gradient equally, so the
gradient of the weights equals the literal max's, which gives it to one copy of the same row.
"""
from __future__ import annotations

import torch
from torch import Tensor


class MaxPool(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x: Tensor, dim: int) -> Tensor:
        top = x.amax(dim)
        ctx.save_for_backward(x, top)
        ctx.dim = dim
        return top

    @staticmethod
    def backward(ctx, grad: Tensor):
        x, top = ctx.saved_tensors
        dim = ctx.dim
        at_max = x == top.unsqueeze(dim)
        count_type = torch.int16 if x.shape[dim] < 2**15 else torch.int32
        count = at_max.sum(dim, keepdim=True, dtype=count_type)
        return torch.where(at_max, grad.unsqueeze(dim) / count, 0.0), None


def max_pool(x: Tensor, dim: int) -> Tensor:
    """``x.amax(dim)`` (values of ``x.max(dim)``); the gradient goes to the maxima, split over ties."""
    dim = dim % x.ndim
    if not x.requires_grad:
        return x.amax(dim)
    return MaxPool.apply(x, dim)

"""Shared (per-point) MLPs on channels-last tensors.

A 1x1 Conv1d/Conv2d over points is a matmul of every point's feature row with the weight; here
it is one ``nn.Linear`` over all rows at once (B*N or B*M*K of them) followed by BatchNorm over
the same rows. Same parameters and statistics as the conv form, but no NCHW permutes and a
single large GEMM. The bias is dropped because the BatchNorm after it cancels it.
"""
from __future__ import annotations

import itertools
from collections.abc import Sequence

from torch import Tensor, nn


def activation(name: str) -> nn.Module:
    if name == "relu":
        return nn.ReLU(inplace=True)
    if name == "leaky_relu":
        return nn.LeakyReLU(0.2, inplace=True)
    raise ValueError(f"unknown activation {name!r} (relu, leaky_relu)")


class PointLinear(nn.Module):
    """Linear (no bias) -> BatchNorm over all leading dims -> activation, on (..., in_dim)."""

    def __init__(self, in_dim: int, out_dim: int, act: str = "relu"):
        super().__init__()
        self.linear = nn.Linear(in_dim, out_dim, bias=False)
        self.norm = nn.BatchNorm1d(out_dim)
        self.act = activation(act)

    def norm_act(self, pre: Tensor) -> Tensor:
        """BatchNorm + activation of a pre-activation (..., out_dim) computed elsewhere."""
        shape = pre.shape
        return self.act(self.norm(pre.reshape(-1, shape[-1]))).view(shape)

    def forward(self, x: Tensor) -> Tensor:
        return self.norm_act(self.linear(x))


class SharedMLP(nn.Module):
    """A stack of :class:`PointLinear` layers: in_dim -> widths[0] -> ... -> widths[-1]."""

    def __init__(self, in_dim: int, widths: Sequence[int], act: str = "relu"):
        super().__init__()
        dims = [in_dim, *widths]
        self.layers = nn.ModuleList(PointLinear(a, b, act) for a, b in itertools.pairwise(dims))
        self.out_dim = dims[-1]

    def forward(self, x: Tensor, start: int = 0) -> Tensor:
        """Apply layers[start:] (a caller that computed layer 0 itself passes start=1)."""
        for layer in self.layers[start:]:
            x = layer(x)
        return x

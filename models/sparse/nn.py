"""Sparse layers: modules over :class:`SparseTensor` with MinkowskiEngine's semantics.

Weights are (k**3, C_in, C_out), offsets in :func:`kernel_offsets` order; the dense
equivalent of a weight is ``w.view(k, k, k, C_in, C_out).permute(4, 3, 0, 1, 2)`` for
``conv3d`` and ``permute(3, 4, 0, 1, 2)`` for ``conv_transpose3d``.
"""
from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from models.sparse.functional import (
    global_avg_pool,
    global_max_pool,
    sparse_avg_pool,
    sparse_conv,
    sparse_max_pool,
)
from models.sparse.tensor import SparseTensor


class _ConvBase(nn.Module):
    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, stride: int, dilation: int,
                 bias: bool, transposed: bool):
        super().__init__()
        self.in_channels, self.out_channels = in_channels, out_channels
        self.kernel_size, self.stride, self.dilation = kernel_size, stride, dilation
        self.weight = nn.Parameter(torch.empty(kernel_size**3, in_channels, out_channels))
        self.bias = nn.Parameter(torch.zeros(out_channels)) if bias else None
        # He initialisation over fan-out, as MinkowskiEngine's ResNets (and torchvision's) do.
        fan_out = (in_channels if transposed else out_channels) * kernel_size**3
        nn.init.normal_(self.weight, 0.0, math.sqrt(2.0 / fan_out))

    def _finish(self, out: Tensor) -> Tensor:
        return out if self.bias is None else out + self.bias

    def extra_repr(self) -> str:
        return (f"{self.in_channels}, {self.out_channels}, kernel_size={self.kernel_size}, "
                f"stride={self.stride}, dilation={self.dilation}, bias={self.bias is not None}")


class SparseConv3d(_ConvBase):
    """Convolution from stride t to stride ``stride * t``; ``stride=1`` is submanifold (odd k).

    A strided conv's output sites are the input sites quantised to the coarser stride
    (``floor(x / s) * s``); each reads the inputs at ``u + offset * t``.
    """

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int = 3, stride: int = 1,
                 dilation: int = 1, bias: bool = False):
        if stride == 1 and kernel_size % 2 == 0:
            raise ValueError("a submanifold conv needs an odd kernel size")
        if stride != 1 and dilation != 1:
            raise ValueError("dilation is supported for submanifold convs only")
        super().__init__(in_channels, out_channels, kernel_size, stride, dilation, bias, transposed=False)

    def forward(self, x: SparseTensor) -> SparseTensor:
        out_stride = x.stride * self.stride
        kmap = x.manager.kernel_map(x.stride, out_stride, self.kernel_size, self.dilation)
        return SparseTensor(self._finish(sparse_conv(x.feats, self.weight, kmap)), out_stride, x.manager)


class SubmanifoldConv3d(SparseConv3d):
    """Output on the input's own sites."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int = 3, dilation: int = 1,
                 bias: bool = False):
        super().__init__(in_channels, out_channels, kernel_size, 1, dilation, bias)


class SparseConvTranspose3d(_ConvBase):
    """Transposed conv from stride t back onto the existing sites at stride ``t / stride``.

    It reads the kernel map of the strided conv that went down (built once, cached), so a
    U-Net's up path lands exactly on the sites of its skip connection.
    """

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int = 2, stride: int = 2,
                 bias: bool = False):
        if stride < 2:
            raise ValueError("a transposed conv needs stride >= 2")
        super().__init__(in_channels, out_channels, kernel_size, stride, 1, bias, transposed=True)

    def forward(self, x: SparseTensor) -> SparseTensor:
        if x.stride % self.stride:
            raise ValueError(f"cannot go from stride {x.stride} down by {self.stride}")
        fine = x.stride // self.stride
        kmap = x.manager.transposed_map(x.stride, fine, self.kernel_size)
        return SparseTensor(self._finish(sparse_conv(x.feats, self.weight, kmap)), fine, x.manager)


class _Pool(nn.Module):
    def __init__(self, kernel_size: int = 2, stride: int = 2):
        super().__init__()
        if stride < 2:
            raise ValueError("sparse pooling here is strided (stride >= 2)")
        self.kernel_size, self.stride = kernel_size, stride

    def _map(self, x: SparseTensor):
        return x.manager.kernel_map(x.stride, x.stride * self.stride, self.kernel_size)

    def extra_repr(self) -> str:
        return f"kernel_size={self.kernel_size}, stride={self.stride}"


class SparseMaxPool3d(_Pool):
    def forward(self, x: SparseTensor) -> SparseTensor:
        return SparseTensor(sparse_max_pool(x.feats, self._map(x)), x.stride * self.stride, x.manager)


class SparseAvgPool3d(_Pool):
    def forward(self, x: SparseTensor) -> SparseTensor:
        return SparseTensor(sparse_avg_pool(x.feats, self._map(x)), x.stride * self.stride, x.manager)


class SparseBatchNorm(nn.BatchNorm1d):
    """BatchNorm over all active sites of the batch (empty space does not count)."""

    def forward(self, x: SparseTensor) -> SparseTensor:  # type: ignore[override]
        return x.replace(super().forward(x.feats))


class SparseReLU(nn.ReLU):
    def forward(self, x: SparseTensor) -> SparseTensor:  # type: ignore[override]
        return x.replace(super().forward(x.feats))


class SparseLinear(nn.Linear):
    """A 1x1x1 conv with bias: per-site linear map."""

    def forward(self, x: SparseTensor) -> SparseTensor:  # type: ignore[override]
        return x.replace(super().forward(x.feats))


class GlobalAvgPool(nn.Module):
    """Mean over each sample's sites -> dense (B, C)."""

    def forward(self, x: SparseTensor) -> Tensor:
        return global_avg_pool(x.feats, x.batch_index, x.batch_size)


class GlobalMaxPool(nn.Module):
    """Max over each sample's sites -> dense (B, C)."""

    def forward(self, x: SparseTensor) -> Tensor:
        return global_max_pool(x.feats, x.batch_index, x.batch_size)


def cat(*xs: SparseTensor) -> SparseTensor:
    """Channel concatenation of tensors on the same sites (U-Net skips)."""
    first = xs[0]
    for x in xs[1:]:
        if x.manager is not first.manager or x.stride != first.stride:
            raise ValueError("cat needs tensors on the same sites")
    return first.replace(torch.cat([x.feats for x in xs], dim=1))


def add(a: SparseTensor, b: SparseTensor) -> SparseTensor:
    """Residual sum of two tensors on the same sites."""
    if a.manager is not b.manager or a.stride != b.stride:
        raise ValueError("add needs tensors on the same sites")
    return a.replace(a.feats + b.feats)

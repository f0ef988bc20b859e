"""Sparse convolution in pure PyTorch (CPU and CUDA), MinkowskiEngine semantics.

- :mod:`coords`: sites per stride, int64 keys, kernel maps (sort + searchsorted), cached
  per (in stride, out stride, kernel size, dilation) on the batch's coordinate manager.
- :mod:`tensor`: :class:`SparseTensor` and voxelisation of a :class:`SceneBatch`.
- :mod:`functional`: gather -> matmul -> index_add over a kernel map; pooling.
- :mod:`nn`: the layers; :mod:`blocks`: the residual block of ResNet14 and the U-Net.
- :mod:`backend`: optional spconv arithmetic on CUDA (``SCENEBENCH_SPARSE_BACKEND=spconv``).
"""
from models.sparse.backend import get_backend, set_backend
from models.sparse.blocks import BasicBlock, make_layer
from models.sparse.coords import CoordinateManager, KernelMap, kernel_offsets
from models.sparse.nn import (
    GlobalAvgPool,
    GlobalMaxPool,
    SparseAvgPool3d,
    SparseBatchNorm,
    SparseConv3d,
    SparseConvTranspose3d,
    SparseLinear,
    SparseMaxPool3d,
    SparseReLU,
    SubmanifoldConv3d,
    add,
    cat,
)
from models.sparse.tensor import SparseTensor, sparse_input, voxelize

__all__ = [
    "BasicBlock", "CoordinateManager", "GlobalAvgPool", "GlobalMaxPool", "KernelMap", "SparseAvgPool3d",
    "SparseBatchNorm", "SparseConv3d", "SparseConvTranspose3d", "SparseLinear", "SparseMaxPool3d",
    "SparseReLU", "SparseTensor", "SubmanifoldConv3d", "add", "cat", "get_backend", "kernel_offsets",
    "make_layer", "set_backend", "sparse_input", "voxelize",
]

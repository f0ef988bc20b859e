"""The sparse tensor (features on the sites of one stride) and voxelisation of a batch."""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from datamodules.batch import SceneBatch
from models.sparse.coords import CoordinateManager


@dataclass
class SparseTensor:
    """Features (N, C) on the N sites ``manager.coords(stride)``, rows in site order."""

    feats: Tensor
    stride: int
    manager: CoordinateManager

    def __post_init__(self):
        n = len(self.manager.coords(self.stride))
        if self.feats.dim() != 2 or len(self.feats) != n:
            raise ValueError(f"features {tuple(self.feats.shape)} do not match {n} sites at stride {self.stride}")

    @property
    def coords(self) -> Tensor:
        """int64 (N, 4): [b, x, y, z], x y z multiples of the stride."""
        return self.manager.coords(self.stride)

    @property
    def batch_index(self) -> Tensor:
        return self.coords[:, 0]

    @property
    def batch_size(self) -> int:
        return self.manager.batch_size

    @property
    def num_channels(self) -> int:
        return self.feats.shape[1]

    def replace(self, feats: Tensor) -> SparseTensor:
        """The same sites with other features (the output of a pointwise layer)."""
        return SparseTensor(feats, self.stride, self.manager)


def voxelize(coords: Tensor, feats: Tensor, batch_size: int | None = None) -> tuple[SparseTensor, Tensor]:
    """Sites of integer points ``coords`` (P, 4) = [b, i, j, k]; features averaged per voxel.

    Returns the sparse tensor at stride 1 and ``inverse`` (P,): the row of each point's
    voxel, so that per-voxel outputs map back to points as ``out[inverse]``.
    """
    if batch_size is None:
        batch_size = int(coords[:, 0].max()) + 1 if len(coords) else 0
    manager = CoordinateManager(coords, batch_size)
    inverse = manager.point_rows
    n = len(manager.coords(1))
    counts = torch.zeros(n, dtype=feats.dtype, device=feats.device).index_add_(
        0, inverse, torch.ones_like(inverse, dtype=feats.dtype))
    vfeats = feats.new_zeros(n, feats.shape[1]).index_add_(0, inverse, feats) / counts[:, None]
    return SparseTensor(vfeats, 1, manager), inverse


def sparse_input(batch: SceneBatch, voxel_size: float | None = None,
                 in_channels: int | None = None) -> tuple[SparseTensor, Tensor]:
    """A batch as a sparse tensor: ``batch.sparse()`` voxelised, plus the point -> voxel rows.

    The batch's own ``voxel_size`` (set when the datamodule voxelised) wins over the model's,
    so that the grid the data was thinned on is the grid the network sees. ``in_channels``
    (0 or 3, the backbone convention) is checked against the batch's features.
    """
    if in_channels is not None and batch.feats.shape[1] != in_channels:
        raise ValueError(f"the network expects {in_channels} feature channels, the batch has "
                         f"{batch.feats.shape[1]} (colour on in the data but not in the model, or back)")
    coords, feats = batch.sparse(batch.voxel_size or voxel_size)
    return voxelize(coords, feats, batch.batch_size)

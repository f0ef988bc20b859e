"""Sparse ResNet14 backbone (docs/facts.md section 7).

conv k5 s2 -> 64 (BN, ReLU), max pool k2 s2, four stages of one BasicBlock 64/128/256/512
(each stride 2, 1x1x1 conv + BN shortcut), conv k3 s3 512 -> 512 (BN, ReLU), global average
pooling -> 512 features. The linear 512 -> 21 is the classification head that
SceneClassifier adds (``MLPHead(512, hidden=[], dropout=0)``): 21.44 M parameters with the
head for xyz input, 21.45 M with colour.
"""
from __future__ import annotations

from torch import Tensor, nn

from datamodules.batch import SceneBatch
from models.sparse import (
    GlobalAvgPool,
    SparseBatchNorm,
    SparseConv3d,
    SparseMaxPool3d,
    SparseReLU,
    make_layer,
    sparse_input,
)


class ResNet14(nn.Module):
    """Backbone: SceneBatch -> (B, 512) global features.

    ``in_channels``: 0 for xyz only (the network sees one constant-1 feature per voxel), 3
    for colour (rgb / 255 - 0.5). ``voxel_size`` (metres) is used only when the batch was not
    voxelised by the datamodule; otherwise the batch's voxel size defines the grid.
    """

    PLANES = (64, 128, 256, 512)

    def __init__(self, in_channels: int = 0, voxel_size: float = 0.02, planes: tuple[int, ...] = PLANES):
        super().__init__()
        self.in_channels = in_channels
        self.voxel_size = voxel_size
        width = planes[0]
        self.stem = nn.Sequential(
            SparseConv3d(max(in_channels, 1), width, kernel_size=5, stride=2),
            SparseBatchNorm(width), SparseReLU(), SparseMaxPool3d(kernel_size=2, stride=2))
        stages = []
        for p in planes:
            stages.append(make_layer(width, p, blocks=1, stride=2))
            width = p
        self.stages = nn.Sequential(*stages)
        self.conv5 = nn.Sequential(SparseConv3d(width, width, kernel_size=3, stride=3),
                                   SparseBatchNorm(width), SparseReLU())
        self.pool = GlobalAvgPool()
        self.out_dim = width

    def forward(self, batch: SceneBatch) -> Tensor:
        x, _ = sparse_input(batch, self.voxel_size, self.in_channels)
        return self.pool(self.conv5(self.stages(self.stem(x))))

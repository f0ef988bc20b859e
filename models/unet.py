"""Multi-task sparse network: Res16UNet34C with a segmentation and a classification head.

docs/facts.md section 7. Parts, so that a training schedule can freeze them (put a frozen
part in ``eval()`` as well, so that its BatchNorm running statistics stay fixed too):

- ``encoder``: conv0p1s1 (k3) + bn0, then four times a k2 s2 down conv + BN and a stage of
  BasicBlocks (2, 3, 4, 6 blocks; 32, 64, 128, 256 channels), strides 1 -> 16. BN layers:
  bn0..bn4 and the two (three with a shortcut) in every block. 24.62 M parameters.
- ``decoder``: four k2 s2 transposed convs + BN (bntr4..bntr7), each followed by a skip
  concatenation with the encoder output at that stride and a stage of two BasicBlocks
  (256, 128, 96, 96 channels), back to stride 1. 13.22 M.
- ``seg_head``: per-voxel linear 96 -> 20 (a 1x1x1 conv with bias); no BN.
- ``cls_head``: on the stride-16 encoder output, conv k3 s2 256 -> 512, BN, conv k3 s2
  512 -> 512, BN, ReLU, global average pooling, linear 512 -> 21. Its two BN layers are its
  own. 10.63 M.

Encoder + classification head = 35.25 M (the paper's 35.3 M); the whole model 48.48 M.
"""
from __future__ import annotations

from torch import Tensor, nn

from datamodules.batch import SceneBatch
from models.sparse import (
    GlobalAvgPool,
    SparseBatchNorm,
    SparseConv3d,
    SparseConvTranspose3d,
    SparseLinear,
    SparseReLU,
    SparseTensor,
    cat,
    make_layer,
    sparse_input,
)


def _conv_bn_relu(conv: nn.Module, channels: int) -> nn.Sequential:
    return nn.Sequential(conv, SparseBatchNorm(channels), SparseReLU())


class UNetEncoder(nn.Module):
    """Stride 1 -> 16; returns the output at every stride (the decoder's skips)."""

    def __init__(self, in_channels: int, init_dim: int = 32, planes=(32, 64, 128, 256), blocks=(2, 3, 4, 6),
                 conv0_kernel: int = 3):
        super().__init__()
        self.conv0p1s1 = _conv_bn_relu(SparseConv3d(in_channels, init_dim, conv0_kernel), init_dim)
        width = init_dim
        downs, stages = [], []
        for p, n in zip(planes, blocks):
            downs.append(_conv_bn_relu(SparseConv3d(width, width, kernel_size=2, stride=2), width))
            stages.append(make_layer(width, p, n))
            width = p
        self.downs = nn.ModuleList(downs)
        self.stages = nn.ModuleList(stages)
        self.out_dims = (init_dim, *planes)

    def forward(self, x: SparseTensor) -> list[SparseTensor]:
        outs = [self.conv0p1s1(x)]
        for down, stage in zip(self.downs, self.stages):
            outs.append(stage(down(outs[-1])))
        return outs


class UNetDecoder(nn.Module):
    """Stride 16 -> 1 with a skip concatenation at every stride."""

    def __init__(self, skip_dims=(32, 32, 64, 128, 256), planes=(256, 128, 96, 96), blocks=(2, 2, 2, 2)):
        super().__init__()
        width = skip_dims[-1]
        ups, stages = [], []
        for p, n, skip in zip(planes, blocks, reversed(skip_dims[:-1])):
            ups.append(_conv_bn_relu(SparseConvTranspose3d(width, p, kernel_size=2, stride=2), p))
            stages.append(make_layer(p + skip, p, n))
            width = p
        self.ups = nn.ModuleList(ups)
        self.stages = nn.ModuleList(stages)
        self.out_dim = width

    def forward(self, skips: list[SparseTensor]) -> SparseTensor:
        x = skips[-1]
        for up, stage, skip in zip(self.ups, self.stages, reversed(skips[:-1])):
            x = stage(cat(up(x), skip))
        return x


class ClassificationHead(nn.Module):
    """conv k3 s2, BN, conv k3 s2, BN, ReLU, global average pooling, linear (docs/facts.md section 7).

    ``stride``: of both convs (2, the paper's: stride 64 of 2 cm voxels, 1.28 m cells). At the
    quick profile's 10 cm the same strides leave one or two cells a room; stride 1 keeps cells of
    about the paper's size (1.6 m) with the same parameters. perf/multitask_heads.py compares the
    two on a trained encoder (results/README.md: no gain), so no profile changes it.
    """

    def __init__(self, in_channels: int = 256, width: int = 512, num_classes: int = 21, stride: int = 2):
        super().__init__()
        self.convs = nn.Sequential(
            SparseConv3d(in_channels, width, kernel_size=3, stride=stride), SparseBatchNorm(width),
            SparseConv3d(width, width, kernel_size=3, stride=stride), SparseBatchNorm(width), SparseReLU())
        self.pool = GlobalAvgPool()
        self.linear = nn.Linear(width, num_classes)

    def set_stride(self, stride: int) -> None:
        """Run both convs at ``stride`` from now on, with the trained weights (a conv's parameters
        do not depend on its stride)."""
        for conv in (self.convs[0], self.convs[2]):
            conv.stride = stride

    def forward(self, x: SparseTensor) -> Tensor:
        return self.linear(self.pool(self.convs(x)))


class Res16UNet34C(nn.Module):
    """SceneBatch -> (scene logits (B, 21), semantic logits (P, 20) for every point in batch order).

    ``in_channels``: 0 for xyz only (one constant-1 feature per voxel) or 3 for colour.
    Points sharing a voxel get that voxel's logits. With ``segment=False`` the decoder is
    skipped and the second output is None (stage 2 of the schedule trains the classifier only).
    """

    def __init__(self, in_channels: int = 3, num_sem_classes: int = 20, num_classes: int = 21,
                 voxel_size: float = 0.02, conv0_kernel: int = 3):
        super().__init__()
        self.in_channels = in_channels
        self.voxel_size = voxel_size
        self.encoder = UNetEncoder(max(in_channels, 1), conv0_kernel=conv0_kernel)
        self.decoder = UNetDecoder(self.encoder.out_dims)
        self.seg_head = SparseLinear(self.decoder.out_dim, num_sem_classes)
        self.cls_head = ClassificationHead(self.encoder.out_dims[-1], num_classes=num_classes)

    def forward(self, batch: SceneBatch, segment: bool = True) -> tuple[Tensor, Tensor | None]:
        x, point_rows = sparse_input(batch, self.voxel_size, self.in_channels)
        skips = self.encoder(x)
        scene_logits = self.cls_head(skips[-1])
        if not segment:
            return scene_logits, None
        sem_logits = self.seg_head(self.decoder(skips)).feats[point_rows]
        return scene_logits, sem_logits

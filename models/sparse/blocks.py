"""The residual block both sparse networks are built from."""
from __future__ import annotations

from torch import nn

from models.sparse.nn import SparseBatchNorm, SparseConv3d, SparseReLU, add
from models.sparse.tensor import SparseTensor


class BasicBlock(nn.Module):
    """conv3 (stride s) - BN - ReLU - conv3 - BN, plus the shortcut, then ReLU (ResNet-18/34 block).

    The shortcut is a 1x1x1 conv (stride s) + BN when the stride or the width changes, as in
    MinkowskiEngine's ResNets; a strided 1x1x1 conv reads only the input site at the output
    site itself, so coarse sites with no input exactly there get a zero shortcut.
    """

    expansion = 1

    def __init__(self, in_channels: int, channels: int, stride: int = 1, dilation: int = 1):
        super().__init__()
        self.conv1 = SparseConv3d(in_channels, channels, 3, stride=stride, dilation=dilation)
        self.bn1 = SparseBatchNorm(channels)
        self.conv2 = SparseConv3d(channels, channels, 3, dilation=dilation)
        self.bn2 = SparseBatchNorm(channels)
        self.relu = SparseReLU()
        self.downsample = None
        if stride != 1 or in_channels != channels:
            self.downsample = nn.Sequential(SparseConv3d(in_channels, channels, 1, stride=stride),
                                            SparseBatchNorm(channels))

    def forward(self, x: SparseTensor) -> SparseTensor:
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        shortcut = x if self.downsample is None else self.downsample(x)
        return self.relu(add(out, shortcut))


def make_layer(in_channels: int, channels: int, blocks: int, stride: int = 1) -> nn.Sequential:
    layers = [BasicBlock(in_channels, channels, stride)]
    layers += [BasicBlock(channels, channels) for _ in range(1, blocks)]
    return nn.Sequential(*layers)

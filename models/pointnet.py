"""PointNet without T-Nets (docs/facts.md section 7).

Shared per-point MLP 64-64-64-128-1024 (BN, ReLU) and a global max pool; the head (FC 512 with
BN, ReLU, dropout 0.5, FC 21) is the SceneClassifier's MLPHead(1024, hidden=[512]). The 1x1
Conv1d layers are :class:`SharedMLP` rows (same parameters, one GEMM each, bias cancelled by
BN): 0.686 M parameters with the head for xyz and for xyz + colour, the paper's 0.68 M.
"""
from __future__ import annotations

import torch
from torch import Tensor, nn

from datamodules.batch import SceneBatch
from models.ops import SharedMLP, max_pool

WIDTHS = (64, 64, 64, 128, 1024)


def point_inputs(batch: SceneBatch, in_channels: int) -> tuple[Tensor, Tensor]:
    """Padded (xyz B x N x 3, extra features B x N x in_channels) with a clear error on mismatch."""
    xyz, feats, _ = batch.padded()
    if feats.shape[-1] != in_channels:
        raise ValueError(f"model built for in_channels={in_channels}, batch has {feats.shape[-1]} "
                         "feature channels (use_color and in_channels disagree)")
    return xyz, feats


class PointNet(nn.Module):
    def __init__(self, in_channels: int = 0):
        super().__init__()
        self.in_channels = in_channels
        self.mlp = SharedMLP(3 + in_channels, WIDTHS)
        self.out_dim = WIDTHS[-1]

    def forward(self, batch: SceneBatch) -> Tensor:
        xyz, feats = point_inputs(batch, self.in_channels)
        x = torch.cat([xyz, feats], -1) if self.in_channels else xyz
        return max_pool(self.mlp(x), 1)

"""PointNeXt-S classifier (Qian et al., NeurIPS 2022: PointNet++ revisited), on our point ops.

Not a row of the paper: a modern point backbone beside its rows (docs/facts.md section 7 has the
paper's architectures; this one follows the authors' official configuration of PointNeXt-S for
classification, ``cfgs/*/pointnext-s.yaml`` of their openpoints library):

- stem: a per-point linear layer (with bias, no norm) from xyz (+ colour) to 32 channels;
- four set abstractions of stride 2 (FPS to half the points, ball query of 32 neighbours,
  radius 0.15 growing x1.5 per stage: 0.15, 0.225, 0.34, 0.51), each a two-layer MLP on
  [normalised offset (x_j - c) / r, f_j] (mid width out/2; BN, ReLU; the second layer without
  activation), max over the ball, plus a linear shortcut of the centre's features, then ReLU;
  widths double per stage: 64, 128, 256, 512;
- a global set abstraction: [xyz, f] of all remaining points through two 512-wide layers
  (BN, ReLU) and max pooling, 512 features;
- the suite's head, MLPHead(512, hidden [512, 256], dropout 0.5): the official ClsHead.

PointNeXt-S has no InvResMLP block in its stages (B = 0; PointNeXt-B/L/XL add 1-3 per stage:
``blocks``). Parameters with 21 classes: 1.369 M (xyz), 1.369 M (colour: +96); the authors
report 1.4 M for PointNeXt-S (ScanObjectNN, 15 classes: 1.367 M by the same count).

Units: coordinates (metres) are multiplied by ``coord_scale`` (default 1/4, as our PointNet++)
before sampling and grouping, so the radii 0.15..0.51 mean 0.6..2.0 m in a room; the authors'
objects are normalised to the unit sphere. The training recipe of the paper (AdamW, label
smoothing, cosine schedule) is the row's config (configs/model/pointnext_*.yaml).
"""
from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from datamodules.batch import SceneBatch
from models.ops import PointLinear, ball_query, farthest_point_sample, gather, max_pool
from models.pointnet import point_inputs


class _LinearNorm(nn.Module):
    """Linear (no bias) -> BatchNorm over all leading dims, no activation."""

    def __init__(self, in_dim: int, out_dim: int):
        super().__init__()
        self.linear = nn.Linear(in_dim, out_dim, bias=False)
        self.norm = nn.BatchNorm1d(out_dim)

    def forward(self, x: Tensor) -> Tensor:
        y = self.linear(x)
        return self.norm(y.reshape(-1, y.shape[-1])).view(y.shape)


class SetAbstraction(nn.Module):
    """Stride-s set abstraction with a residual shortcut (PointNeXt-S's ``sa_use_res``)."""

    def __init__(self, in_dim: int, out_dim: int, stride: int, radius: float, nsample: int):
        super().__init__()
        self.stride, self.radius, self.nsample = stride, radius, nsample
        mid = out_dim // 2
        self.conv1 = PointLinear(3 + in_dim, mid)
        self.conv2 = _LinearNorm(mid, out_dim)
        self.skip = nn.Linear(in_dim, out_dim) if in_dim != out_dim else nn.Identity()
        self.act = nn.ReLU(inplace=True)

    def forward(self, xyz: Tensor, feats: Tensor) -> tuple[Tensor, Tensor]:
        m = max(1, xyz.shape[1] // self.stride)
        centre_idx = farthest_point_sample(xyz, m)
        centres = gather(xyz, centre_idx)
        idx = ball_query(centres, xyz, self.radius, self.nsample)
        offsets = (gather(xyz, idx) - centres.unsqueeze(2)) / self.radius
        x = torch.cat([offsets, gather(feats, idx)], -1)  # B x M x K x (3 + C)
        pooled = max_pool(self.conv2(self.conv1(x)), 2)
        return centres, self.act(pooled + self.skip(gather(feats, centre_idx)))


class InvResMLP(nn.Module):
    """PointNeXt's inverted residual block (depth scaling of the B/L/XL variants): a local
    aggregation (one layer on [normalised offset, f_j], BN, ReLU, max over the ball), then a
    pointwise MLP C -> expansion C -> C (BN, ReLU between; BN only after), residual, ReLU."""

    def __init__(self, dim: int, radius: float, nsample: int, expansion: int = 4):
        super().__init__()
        self.radius, self.nsample = radius, nsample
        self.local = PointLinear(3 + dim, dim)
        self.pw1 = PointLinear(dim, dim * expansion)
        self.pw2 = _LinearNorm(dim * expansion, dim)
        self.act = nn.ReLU(inplace=True)

    def forward(self, xyz: Tensor, feats: Tensor) -> Tensor:
        idx = ball_query(xyz, xyz, self.radius, self.nsample)
        offsets = (gather(xyz, idx) - xyz.unsqueeze(2)) / self.radius
        f = max_pool(self.local(torch.cat([offsets, gather(feats, idx)], -1)), 2)
        return self.act(self.pw2(self.pw1(f)) + feats)


class PointNeXt(nn.Module):
    """Args:
        in_channels: extra per-point features (0: xyz only, 3: colour).
        width: stem width (32 for PointNeXt-S and -B/-L, 64 for -XL).
        blocks: InvResMLP blocks after each of the four set abstractions (S: 0 0 0 0).
        radius, radius_scaling, nsample: ball query of the first stage and its growth per stage.
        coord_scale: multiplies coordinates (metres) before sampling and grouping.
    """

    def __init__(self, in_channels: int = 0, width: int = 32, blocks: Sequence[int] = (0, 0, 0, 0),
                 radius: float = 0.15, radius_scaling: float = 1.5, nsample: int = 32, expansion: int = 4,
                 coord_scale: float = 0.25):
        super().__init__()
        self.in_channels, self.coord_scale = in_channels, coord_scale
        self.stem = nn.Linear(3 + in_channels, width)
        stages, dim, r = [], width, radius
        for b in blocks:
            sa = SetAbstraction(dim, dim * 2, 2, r, nsample)
            dim *= 2
            r *= radius_scaling
            stages.append(nn.ModuleList([sa, *(InvResMLP(dim, r, nsample, expansion) for _ in range(b))]))
        self.stages = nn.ModuleList(stages)
        self.head1, self.head2 = PointLinear(3 + dim, dim), PointLinear(dim, dim)
        self.out_dim = dim

    def forward(self, batch: SceneBatch) -> Tensor:
        xyz, feats = point_inputs(batch, self.in_channels)
        xyz = xyz * self.coord_scale
        f = self.stem(torch.cat([xyz, feats], -1))
        for sa, *blocks in self.stages:
            xyz, f = sa(xyz, f)
            for block in blocks:
                f = block(xyz, f)
        return max_pool(self.head2(self.head1(torch.cat([xyz, f], -1))), 1)

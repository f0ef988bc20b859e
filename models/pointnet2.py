"""PointNet++ MSG classifier (docs/facts.md section 7).

SA1: 512 centres, radii 0.1/0.2/0.4, 16/32/128 samples, MLPs [32,32,64] [64,64,128] [64,96,128];
SA2: 128 centres, radii 0.2/0.4/0.8, 32/64/128 samples, MLPs [64,64,128] [128,128,256]
[128,128,256]; SA3: group-all MLP [256,512,1024] and max pool. The head (FC 512, FC 256 with BN,
ReLU, dropout 0.5; FC 21) is MLPHead(1024, hidden=[512, 256]): 1.738 M parameters with the head,
the paper's 1.74 M (1.738 M with colour too: colour adds 3 inputs to SA1's three first layers).

Units: coordinates are multiplied by ``coord_scale`` (default 1/4, as the authors divide by 4)
before anything else, so the radii are in units of 4 m: 0.1..0.8 mean 0.4..3.2 m. The relative
offsets concatenated to the grouped features are in the same scaled units; colour is unscaled.

Profiles may lower ``npoint`` and ``nsample`` (the cost scales with centres x samples) but never
the widths, so the parameter count is the same in every profile. With fewer input points than
centres, every point becomes a centre.
"""
from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from datamodules.batch import SceneBatch
from models.ops import SharedMLP, farthest_point_sample, gather, max_pool
from models.ops.neighbours import multi_scale_ball_query
from models.pointnet import point_inputs

SA1_MLPS = ((32, 32, 64), (64, 64, 128), (64, 96, 128))
SA2_MLPS = ((64, 64, 128), (128, 128, 256), (128, 128, 256))
SA3_MLP = (256, 512, 1024)


class SetAbstractionMSG(nn.Module):
    """FPS centres, multi-radius ball query, a shared MLP per scale on [offset, features], max pool.

    ``factorized``: the first layer is linear in [x_j - c, f_j], so W [x_j - c, f_j] =
    (W [x_j, f_j]) - (W_xyz c): project every point once and gather the projections instead of
    gathering the inputs and multiplying each of the M x K copies. Same function, same
    parameters; ``factorized=False`` is the literal form (used to count the nominal FLOPs and to
    test that both agree).
    """

    def __init__(self, npoint: int, radii: Sequence[float], nsamples: Sequence[int], in_feats: int,
                 mlps: Sequence[Sequence[int]], factorized: bool = True):
        super().__init__()
        if not len(radii) == len(nsamples) == len(mlps):
            raise ValueError("one radius, nsample and MLP per scale")
        self.npoint, self.radii, self.nsamples = npoint, list(radii), list(nsamples)
        self.factorized = factorized
        self.mlps = nn.ModuleList(SharedMLP(3 + in_feats, widths) for widths in mlps)
        self.out_dim = sum(widths[-1] for widths in mlps)

    def forward(self, xyz: Tensor, feats: Tensor | None) -> tuple[Tensor, Tensor]:
        centres = gather(xyz, farthest_point_sample(xyz, min(self.npoint, xyz.shape[1])))
        groups = multi_scale_ball_query(centres, xyz, self.radii, self.nsamples)
        points = xyz if feats is None else torch.cat([xyz, feats], -1)
        outs = []
        for mlp, idx in zip(self.mlps, groups):  # loop over the (three) scales only
            first = mlp.layers[0]
            if self.factorized:
                w = first.linear.weight
                pre = gather(F.linear(points, w), idx) - F.linear(centres, w[:, :3]).unsqueeze(2)
            else:
                grouped = gather(points, idx)
                offsets = grouped[..., :3] - centres.unsqueeze(2)
                pre = first.linear(torch.cat([offsets, grouped[..., 3:]], -1))
            outs.append(max_pool(mlp(first.norm_act(pre), start=1), 2))
        return centres, torch.cat(outs, -1)


class PointNet2(nn.Module):
    """Args:
        in_channels: extra per-point features (0: xyz only, 3: colour).
        coord_scale: multiplies coordinates (metres) before sampling and grouping.
        npoint: centres of SA1 and SA2 (the paper: 512, 128).
        radii: per SA layer, one radius per scale, in scaled units.
        nsample: per SA layer, the samples per ball at each scale.
        factorized: project before gathering in every first layer (see SetAbstractionMSG).
    """

    def __init__(self, in_channels: int = 0, coord_scale: float = 0.25, npoint: Sequence[int] = (512, 128),
                 radii: Sequence[Sequence[float]] = ((0.1, 0.2, 0.4), (0.2, 0.4, 0.8)),
                 nsample: Sequence[Sequence[int]] = ((16, 32, 128), (32, 64, 128)), factorized: bool = True):
        super().__init__()
        if not len(npoint) == len(radii) == len(nsample) == 2:
            raise ValueError("PointNet++ MSG has two set-abstraction layers with their own npoint, radii, nsample")
        self.in_channels, self.coord_scale = in_channels, coord_scale
        self.sa1 = SetAbstractionMSG(npoint[0], radii[0], nsample[0], in_channels, SA1_MLPS, factorized)
        self.sa2 = SetAbstractionMSG(npoint[1], radii[1], nsample[1], self.sa1.out_dim, SA2_MLPS, factorized)
        self.sa3 = SharedMLP(3 + self.sa2.out_dim, SA3_MLP)
        self.out_dim = SA3_MLP[-1]

    def forward(self, batch: SceneBatch) -> Tensor:
        xyz, feats = point_inputs(batch, self.in_channels)
        xyz = xyz * self.coord_scale
        xyz, feats = self.sa1(xyz, feats if self.in_channels else None)
        xyz, feats = self.sa2(xyz, feats)
        return max_pool(self.sa3(torch.cat([xyz, feats], -1)), 1)

"""DGCNN classifier (docs/facts.md section 7).

EdgeConv 64, 64, 128, 256 (BN, LeakyReLU 0.2, max over the k neighbours), each on a kNN graph
rebuilt from the previous layer's features; concatenation (512) -> 1024 (BN, LeakyReLU);
global max and mean pooling concatenated (out_dim 2048). The head (FC 512, FC 256 with BN,
LeakyReLU, dropout 0.5; FC 21) is MLPHead(2048, hidden=[512, 256], activation='leaky_relu'):
1.804 M parameters (xyz) and 1.805 M (colour), the paper's 1.80 M / 1.81 M.

``k`` defaults to 20 (DGCNN's paper); the authors of the scene-recognition paper used 40, which
doubles every EdgeConv's cost. The first graph is built on xyz only (``graph_on_input=False``):
with colour, a kNN on [xyz, rgb] would mix metres with colour units; ``True`` uses all input
channels, as DGCNN's classification code literally does.
"""
from __future__ import annotations

import itertools

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from datamodules.batch import SceneBatch
from models.ops import PointLinear, gather, knn, max_pool
from models.ops.edge import edge_norm_act_max
from models.pointnet import point_inputs

EDGE_WIDTHS = (64, 64, 128, 256)
EMB_DIM = 1024


class EdgeConv(nn.Module):
    """h_i = max_j act(BN(W [x_j - x_i, x_i])) over the k neighbours j of i.

    ``factorized``: W [x_j - x_i, x_i] = W_a x_j + (W_b - W_a) x_i, so both products are taken
    once per point (N rows) instead of once per edge (N x k rows), and BatchNorm + LeakyReLU +
    max run on per-point reductions (models/ops/edge.py) instead of N x k x C edge tensors.
    Same function, gradients and parameters; ``factorized=False`` is the literal form.
    """

    def __init__(self, in_dim: int, out_dim: int, factorized: bool = True):
        super().__init__()
        self.in_dim = in_dim
        self.layer = PointLinear(2 * in_dim, out_dim, "leaky_relu")
        self.factorized = factorized

    def forward(self, x: Tensor, idx: Tensor) -> Tensor:
        if self.factorized:
            w_nbr, w_ctr = self.layer.linear.weight.split(self.in_dim, dim=1)
            return edge_norm_act_max(F.linear(x, w_nbr), F.linear(x, w_ctr - w_nbr), idx,
                                     self.layer.norm, self.layer.act)
        nbr = gather(x, idx)
        ctr = x.unsqueeze(2).expand_as(nbr)
        return self.layer(torch.cat([nbr - ctr, ctr], -1)).max(2).values


class DGCNN(nn.Module):
    """Args:
        in_channels: extra per-point features (0: xyz only, 3: colour).
        k: neighbours per point (20; the authors: 40).
        graph_on_input: build the first graph on all input channels instead of xyz.
        factorized: see EdgeConv.
        knn_backend: ``auto`` (k-d tree for the low-dimensional first graph on CPU), ``torch``, ``kdtree``.
    """

    def __init__(self, in_channels: int = 0, k: int = 20, graph_on_input: bool = False,
                 factorized: bool = True, knn_backend: str = "auto"):
        super().__init__()
        self.in_channels, self.k = in_channels, k
        self.graph_on_input, self.knn_backend = graph_on_input, knn_backend
        dims = [3 + in_channels, *EDGE_WIDTHS]
        self.convs = nn.ModuleList(EdgeConv(a, b, factorized) for a, b in itertools.pairwise(dims))
        self.embed = PointLinear(sum(EDGE_WIDTHS), EMB_DIM, "leaky_relu")
        self.out_dim = 2 * EMB_DIM

    def forward(self, batch: SceneBatch) -> Tensor:
        xyz, feats = point_inputs(batch, self.in_channels)
        x = torch.cat([xyz, feats], -1) if self.in_channels else xyz
        k = min(self.k, x.shape[1])
        layers = []
        for i, conv in enumerate(self.convs):
            graph = xyz if i == 0 and not self.graph_on_input else x
            _, idx = knn(graph, k, backend=self.knn_backend)
            x = conv(x, idx)
            layers.append(x)
        h = self.embed(torch.cat(layers, -1))
        return torch.cat([max_pool(h, 1), h.mean(1)], -1)

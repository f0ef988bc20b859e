"""Classification and segmentation heads (the FC stacks of docs/facts.md section 7)."""
from __future__ import annotations

from torch import Tensor, nn


class MLPHead(nn.Module):
    """FC hidden[0] -> ... (BN, activation, dropout each) -> FC num_classes."""

    def __init__(self, in_dim: int, hidden: list[int] | tuple[int, ...] = (512,), num_classes: int = 21,
                 dropout: float = 0.5, activation: str = "relu", norm: bool = True):
        super().__init__()
        layers: list[nn.Module] = []
        d = in_dim
        for h in hidden:
            layers.append(nn.Linear(d, h, bias=not norm))
            if norm:
                layers.append(nn.BatchNorm1d(h))
            layers.append(nn.LeakyReLU(0.2) if activation == "leaky_relu" else nn.ReLU())
            if dropout:
                layers.append(nn.Dropout(dropout))
            d = h
        layers.append(nn.Linear(d, num_classes))
        self.net = nn.Sequential(*layers)
        self.in_dim = in_dim

    def forward(self, x: Tensor) -> Tensor:
        return self.net(x)

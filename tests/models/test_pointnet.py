"""PointNet (no T-Nets): parameter count, forward/backward at the paper's size, invariances."""
from __future__ import annotations

import pytest
import torch
from torch import nn

from datamodules.batch import SceneBatch
from models.heads import MLPHead
from models.pointnet import PointNet


def random_batch(b: int, n: int | list[int], channels: int, seed: int = 0, dtype=torch.float32) -> SceneBatch:
    """Random rooms (5.5 x 5.1 x 2.4 m) with rgb/255 - 0.5 colour, ``n`` points each (or a list)."""
    g = torch.Generator().manual_seed(seed)
    counts = [n] * b if isinstance(n, int) else n
    p = sum(counts)
    xyz = torch.rand(p, 3, generator=g, dtype=torch.float64) * torch.tensor([5.5, 5.1, 2.4], dtype=torch.float64)
    feats = torch.rand(p, channels, generator=g, dtype=torch.float64) - 0.5
    offsets = torch.zeros(b + 1, dtype=torch.int64)
    offsets[1:] = torch.cumsum(torch.tensor(counts), 0)
    return SceneBatch(xyz.to(dtype), feats.to(dtype), offsets, torch.zeros(b, dtype=torch.int64),
                      torch.zeros(p, dtype=torch.int64), [f"s{i}" for i in range(b)])


def count_with_head(backbone: nn.Module, **head) -> int:
    """Backbone + the SceneClassifier's MLPHead: what the parameter counts of docs/facts.md section 7 include."""
    full = nn.ModuleList([backbone, MLPHead(backbone.out_dim, **head)])
    return sum(p.numel() for p in full.parameters())


def check_forward_backward(backbone: nn.Module, batch: SceneBatch, **head) -> None:
    """One training step's forward and backward: finite features, a gradient on every parameter."""
    head_module = MLPHead(backbone.out_dim, **head)
    feats = backbone(batch)
    assert feats.shape == (batch.batch_size, backbone.out_dim) and torch.isfinite(feats).all()
    logits = head_module(feats)
    assert logits.shape == (batch.batch_size, 21)
    nn.functional.cross_entropy(logits, torch.tensor([3, 17])[: batch.batch_size]).backward()
    for name, p in list(backbone.named_parameters()) + list(head_module.named_parameters()):
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, name


@pytest.mark.parametrize("channels", [0, 3])
def test_parameter_count_is_the_papers(channels):
    n = count_with_head(PointNet(channels), hidden=[512])
    assert abs(n / 0.68e6 - 1) < 0.01, n


@pytest.mark.parametrize("channels", [0, 3])
def test_forward_backward_4096_points(channels):
    torch.manual_seed(0)
    check_forward_backward(PointNet(channels), random_batch(2, 4096, channels), hidden=[512])


def test_permutation_invariant_and_padding_exact():
    torch.manual_seed(0)
    model = PointNet(3).double().eval()
    batch = random_batch(2, 300, 3, dtype=torch.float64)
    perm = torch.cat([torch.randperm(300), 300 + torch.randperm(300)])
    shuffled = SceneBatch(batch.xyz[perm], batch.feats[perm], batch.offsets, batch.label, batch.sem)
    torch.testing.assert_close(model(batch), model(shuffled))
    # a shorter scene is padded by repeating its own points: max pooling is unchanged
    ragged = random_batch(2, [300, 170], 3, seed=1, dtype=torch.float64)
    alone = SceneBatch(ragged.xyz[300:], ragged.feats[300:], torch.tensor([0, 170]), ragged.label[:1],
                       ragged.sem[300:])
    torch.testing.assert_close(model(ragged)[1], model(alone)[0])


def test_channel_mismatch_is_a_clear_error():
    with pytest.raises(ValueError, match="in_channels"):
        PointNet(3)(random_batch(2, 64, 0))

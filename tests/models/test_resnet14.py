"""ResNet14: parameter counts of docs/facts.md section 7 and a training step on CPU."""
from __future__ import annotations

import pytest
import torch

from datamodules.batch import SceneBatch
from models.heads import MLPHead
from models.resnet14 import ResNet14


def count(*modules) -> int:
    return sum(p.numel() for m in modules for p in m.parameters())


def room_batch(batch_size=2, points=3000, colour=False, voxel_size=0.1, seed=0) -> SceneBatch:
    """Random points on the six faces of a 6 x 5 x 2.5 m box, one scene per sample."""
    g = torch.Generator().manual_seed(seed)
    size = torch.tensor([6.0, 5.0, 2.5])
    xyz = torch.rand(batch_size * points, 3, generator=g) * size
    axis = torch.randint(0, 3, (len(xyz),), generator=g)
    side = torch.randint(0, 2, (len(xyz),), generator=g).float()
    xyz[torch.arange(len(xyz)), axis] = side * size[axis]
    feats = torch.rand(len(xyz), 3, generator=g) - 0.5 if colour else torch.zeros(len(xyz), 0)
    return SceneBatch(xyz=xyz, feats=feats, offsets=torch.arange(batch_size + 1) * points,
                      label=torch.arange(batch_size) % 21, sem=torch.zeros(len(xyz), dtype=torch.int64),
                      voxel_size=voxel_size)


@pytest.mark.parametrize("in_channels,expected_m", [(0, 21.4), (3, 21.5)])
def test_parameter_count_with_linear_head(in_channels, expected_m):
    net = ResNet14(in_channels=in_channels)
    head = MLPHead(net.out_dim, hidden=[], dropout=0)  # the final linear 512 -> 21
    n = count(net, head)
    assert abs(n / 1e6 - expected_m) / expected_m < 0.01
    assert net.out_dim == 512
    # The exact figure counted from the architecture (docs/facts.md section 7: 21.45 M with colour).
    assert n == {0: 21_435_477, 3: 21_451_477}[in_channels]


@pytest.mark.parametrize("colour", [False, True])
def test_training_step_on_cpu(colour):
    torch.manual_seed(0)
    net = ResNet14(in_channels=3 if colour else 0)
    head = MLPHead(net.out_dim, hidden=[], dropout=0)
    batch = room_batch(colour=colour)
    logits = head(net(batch))
    assert logits.shape == (2, 21) and torch.isfinite(logits).all()
    torch.nn.functional.cross_entropy(logits, batch.label).backward()
    grads = [p.grad for p in net.parameters()]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)
    assert net.stem[0].weight.grad.abs().sum() > 0  # the gradient reaches the first layer


def test_samples_do_not_mix():
    """Each sample's features depend on its own points only (batch index in the keys)."""
    net = ResNet14().eval()
    batch = room_batch(batch_size=2, seed=1)
    with torch.no_grad():
        both = net(batch)
        first = net(SceneBatch(batch.xyz[:3000], batch.feats[:3000], torch.tensor([0, 3000]), batch.label[:1],
                               batch.sem[:3000], voxel_size=batch.voxel_size))
    torch.testing.assert_close(both[:1], first, rtol=1e-4, atol=1e-5)


def test_colour_mismatch_is_a_clear_error():
    with pytest.raises(ValueError, match="feature channels"):
        ResNet14(in_channels=3)(room_batch(colour=False))

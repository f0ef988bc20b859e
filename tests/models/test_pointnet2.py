"""PointNet++ MSG: parameter count in every profile, factorised == literal, units, training step."""
from __future__ import annotations

import pytest
import torch

from models import pointnet2
from models.pointnet2 import PointNet2
from tests.models.test_pointnet import check_forward_backward, count_with_head, random_batch

HEAD = {"hidden": [512, 256], "dropout": 0.5}
CHEAP = {"npoint": (64, 16), "nsample": ((8, 8, 16), (8, 8, 16))}


@pytest.mark.parametrize("channels", [0, 3])
def test_parameter_count_is_the_papers_in_every_profile(channels):
    n = count_with_head(PointNet2(channels), **HEAD)
    assert abs(n / 1.74e6 - 1) < 0.01, n
    assert count_with_head(PointNet2(channels, **CHEAP), **HEAD) == n


def test_forward_backward_default_config_4096_points():
    torch.manual_seed(0)
    check_forward_backward(PointNet2(3), random_batch(2, 4096, 3), **HEAD)


def test_forward_backward_cheap_config_xyz():
    torch.manual_seed(0)
    check_forward_backward(PointNet2(0, **CHEAP), random_batch(2, 4096, 0), **HEAD)


@pytest.mark.parametrize("channels", [0, 3])
def test_factorised_first_layer_equals_the_literal_one(channels):
    torch.manual_seed(0)
    fast = PointNet2(channels, **CHEAP).double()
    literal = PointNet2(channels, factorized=False, **CHEAP).double()
    literal.load_state_dict(fast.state_dict())
    batch = random_batch(2, 500, channels, dtype=torch.float64)
    out_fast, out_literal = fast(batch), literal(batch)  # training mode: batch statistics
    torch.testing.assert_close(out_fast, out_literal)
    out_fast.sum().backward()
    out_literal.sum().backward()
    for (name, a), b in zip(fast.named_parameters(), literal.parameters()):
        torch.testing.assert_close(a.grad, b.grad, msg=name)


def test_radii_are_in_units_of_four_metres(monkeypatch):
    seen = []
    real = pointnet2.multi_scale_ball_query

    def spy(centres, xyz, radii, nsamples):
        seen.append((xyz.detach().clone(), list(radii)))
        return real(centres, xyz, radii, nsamples)

    monkeypatch.setattr(pointnet2, "multi_scale_ball_query", spy)
    batch = random_batch(2, 600, 0)
    PointNet2(0, **CHEAP)(batch)
    xyz, radii = seen[0]
    metres, _, _ = batch.padded()
    torch.testing.assert_close(xyz, metres / 4)  # SA1 groups the scaled input ...
    assert radii == [0.1, 0.2, 0.4]  # ... so its radii are 0.4, 0.8, 1.6 m


def test_fewer_points_than_centres():
    torch.manual_seed(0)
    model = PointNet2(0)  # 512 centres, 128 samples
    out = model(random_batch(2, 100, 0))
    assert out.shape == (2, 1024) and torch.isfinite(out).all()

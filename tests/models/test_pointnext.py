"""PointNeXt-S on our point ops: the published size, shapes, gradients, and the depth-scaled variant."""
import torch

from datamodules.batch import SceneBatch
from models.lit import SceneClassifier
from models.pointnext import PointNeXt

HEAD = {"hidden": [512, 256], "dropout": 0.5}


def _batch(b=2, n=1024, colour=False, seed=0):
    g = torch.Generator().manual_seed(seed)
    xyz = torch.rand(b * n, 3, generator=g) * torch.tensor([5.5, 5.1, 2.4])
    feats = torch.rand(b * n, 3, generator=g) - 0.5 if colour else torch.zeros(b * n, 0)
    return SceneBatch(xyz=xyz, feats=feats, offsets=torch.arange(b + 1) * n, label=torch.arange(b),
                      sem=torch.zeros(b * n, dtype=torch.int64))


def test_parameter_count_is_pointnext_s():
    """Our count with 21 classes (1.369 M) against the authors' 1.4 M for PointNeXt-S (their
    classification head on 15 ScanObjectNN classes gives 1.367 M by the same count)."""
    xyz = SceneClassifier(PointNeXt(in_channels=0), head=HEAD)
    colour = SceneClassifier(PointNeXt(in_channels=3), head=HEAD)
    n_xyz, n_colour = (sum(p.numel() for p in m.parameters()) for m in (xyz, colour))
    assert n_xyz == 1_368_629 and n_colour == n_xyz + 3 * 32
    assert abs(n_xyz / 1e6 - 1.4) / 1.4 < 0.03
    encoder = sum(p.numel() for p in xyz.backbone.parameters())
    assert encoder == 968_480  # stem 128, SA 5472 + 21184 + 83328 + 330496, global 527872


def test_forward_backward_shapes_and_every_parameter_gets_a_gradient():
    torch.manual_seed(0)
    model = SceneClassifier(PointNeXt(in_channels=3), head=HEAD)
    batch = _batch(colour=True)
    logits = model(batch)
    assert logits.shape == (2, 21) and torch.isfinite(logits).all()
    logits.sum().backward()
    missing = [n for n, p in model.named_parameters() if p.grad is None or not torch.isfinite(p.grad).all()]
    assert missing == []


def test_depth_scaling_adds_invresmlp_blocks_and_keeps_shapes():
    net = PointNeXt(blocks=(1, 2, 1, 1))
    assert [len(s) - 1 for s in net.stages] == [1, 2, 1, 1]
    out = net.eval()(_batch(n=256))
    assert out.shape == (2, 512)


def test_translation_of_the_input_does_not_change_the_features():
    """Offsets are relative inside every ball; only the global stage sees absolute xyz, which the
    data pipeline centres: shifting a room centred here would change it, so check the ball stages."""
    net = PointNeXt().eval()
    a = _batch(n=256)
    xyz = a.xyz * net.coord_scale
    f = net.stem(torch.cat([xyz.view(2, 256, 3), a.feats.view(2, 256, 0)], -1))
    shifted = xyz.view(2, 256, 3) + 3.0
    _, f1 = net.stages[0][0](xyz.view(2, 256, 3), f)
    _, f2 = net.stages[0][0](shifted, f)
    torch.testing.assert_close(f1, f2, atol=1e-5, rtol=1e-5)

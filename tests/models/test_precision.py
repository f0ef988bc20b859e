"""``precision: bf16-mixed`` (models/ops/precision.py): the forward under bfloat16 autocast gives
the float32 model's logits within bfloat16's rounding, trains float32 weights, keeps geometry exact,
and falls back to float32 (with a warning) where the CPU has no native bfloat16."""
from __future__ import annotations

import pytest
import torch

from models.dgcnn import DGCNN
from models.lit import SceneClassifier
from models.ops import knn, precision
from models.ops.neighbours import multi_scale_ball_query
from models.pointnet2 import PointNet2
from tests.models.test_pointnet import random_batch
from tests.models.test_pointnet2 import CHEAP

HEAD = {"hidden": [64], "dropout": 0.0}


@pytest.fixture
def native(monkeypatch):
    """Run bf16-mixed whatever the CPU (emulated bfloat16 is slow, not wrong)."""
    monkeypatch.setattr(precision, "native_bf16", lambda device_type: True)


def _pair(backbone_fn):
    torch.manual_seed(0)
    full = SceneClassifier(backbone_fn(), head=HEAD)
    mixed = SceneClassifier(backbone_fn(), head=HEAD, precision="bf16-mixed")
    mixed.load_state_dict(full.state_dict())
    return full, mixed


@pytest.mark.parametrize("backbone_fn", [lambda: PointNet2(3, **CHEAP), lambda: DGCNN(3, k=8)],
                         ids=["PointNet++", "DGCNN"])
def test_bf16_mixed_logits_are_the_float32_ones_within_rounding(native, backbone_fn):
    full, mixed = _pair(backbone_fn)
    batch = random_batch(4, 512, 3)
    full.eval(), mixed.eval()
    with torch.no_grad():
        ref, out = full(batch), mixed(batch)
    assert out.dtype == torch.float32
    assert not torch.equal(out, ref)  # autocast did run in bfloat16
    torch.testing.assert_close(out, ref, rtol=0.05, atol=0.05 * float(ref.abs().max()))


def test_bf16_mixed_training_step_updates_float32_weights_and_batchnorm_statistics(native):
    _, mixed = _pair(lambda: DGCNN(3, k=8))
    batch = random_batch(4, 256, 3)
    mixed.train()
    loss = mixed.training_step(batch, 0)
    loss.backward()
    grads = [p.grad for p in mixed.parameters() if p.grad is not None]
    assert grads and all(g.dtype == torch.float32 and torch.isfinite(g).all() for g in grads)
    stats = [b for n, b in mixed.named_buffers() if n.endswith("running_mean")]
    assert stats and all(s.dtype == torch.float32 for s in stats)
    assert any(not torch.equal(s, torch.zeros_like(s)) for s in stats)


def test_neighbour_searches_under_autocast_are_the_float32_ones():
    g = torch.Generator().manual_seed(0)
    feats = torch.randn(2, 300, 16, generator=g) * 20 + 100  # far from 0: a bf16 matmul ranks them wrongly
    xyz = torch.rand(2, 400, 3, generator=g) * torch.tensor([5.5, 5.1, 2.4])
    ref_knn = knn(feats, 10)[1]
    ref_ball = multi_scale_ball_query(xyz[:, :64], xyz, [0.1, 0.2], [8, 16])
    with torch.autocast("cpu", dtype=torch.bfloat16):
        assert torch.equal(knn(feats, 10)[1], ref_knn)
        for a, b in zip(multi_scale_ball_query(xyz[:, :64], xyz, [0.1, 0.2], [8, 16]), ref_ball):
            assert torch.equal(a, b)


def test_without_native_bf16_the_forward_runs_in_float32_and_says_so(monkeypatch):
    monkeypatch.setattr(precision, "native_bf16", lambda device_type: False)
    precision._say_float32.cache_clear()
    full, mixed = _pair(lambda: PointNet2(3, **CHEAP))
    full.eval(), mixed.eval()
    batch = random_batch(2, 512, 3)
    with pytest.warns(UserWarning, match="no native bfloat16"), torch.no_grad():
        out = mixed(batch)
    with torch.no_grad():
        assert torch.equal(out, full(batch))
    assert mixed.effective_precision("cpu") == "32"


def test_an_unknown_precision_is_refused():
    with pytest.raises(ValueError, match="unknown precision 'bf16'"):
        SceneClassifier(PointNet2(0, **CHEAP), head=HEAD, precision="bf16")


def test_bf16_mixed_multitask_net_gives_the_float32_logits_within_rounding(native):
    """The multi-task U-Net under autocast: its sparse convs multiply in bfloat16 and sum in float32
    (models/sparse/functional.py), so both outputs are float32 and near the float32 net's."""
    from models.multitask import MultiTaskSceneNet
    from models.unet import Res16UNet34C

    torch.manual_seed(0)
    full = MultiTaskSceneNet(Res16UNet34C(in_channels=3, voxel_size=0.2)).eval()
    mixed = MultiTaskSceneNet(Res16UNet34C(in_channels=3, voxel_size=0.2), precision="bf16-mixed").eval()
    mixed.load_state_dict(full.state_dict())
    batch = random_batch(2, 3000, 3)
    with torch.no_grad():
        refs, outs = full(batch), mixed(batch)
    for ref, out in zip(refs, outs):
        assert out.dtype == torch.float32
        assert not torch.equal(out, ref)
        torch.testing.assert_close(out, ref, rtol=0.05, atol=0.05 * float(ref.abs().max()))
    assert mixed.effective_precision("cpu") == "bf16-mixed" and full.effective_precision("cpu") == "32"

"""Res16UNet34C multi-task network: parameter counts, outputs per point, parts, a training step."""
from __future__ import annotations

import torch

from datamodules.batch import SceneBatch
from models.sparse import SparseBatchNorm
from models.unet import Res16UNet34C
from tests.models.test_resnet14 import count, room_batch


def test_parameter_counts():
    net = Res16UNet34C(in_channels=3, num_sem_classes=20)
    # docs/facts.md section 7: encoder 24.62 M + classification head 10.63 M = 35.25 M (paper 35.3 M).
    assert abs(count(net.encoder, net.cls_head) / 35.3e6 - 1) < 0.01
    assert round(count(net.encoder) / 1e6, 2) == 24.62
    assert round(count(net.cls_head) / 1e6, 2) == 10.63
    assert abs(count(net) / 48.5e6 - 1) < 0.01
    assert round(count(net) / 1e6, 2) == 48.48


def test_parts_partition_the_model():
    net = Res16UNet34C(in_channels=0)
    parts = [net.encoder, net.decoder, net.seg_head, net.cls_head]
    assert count(*parts) == count(net)
    owned = {id(m) for part in parts for m in part.modules() if isinstance(m, SparseBatchNorm)}
    assert owned == {id(m) for m in net.modules() if isinstance(m, SparseBatchNorm)}
    assert not any(isinstance(m, SparseBatchNorm) for m in net.seg_head.modules())


def test_training_step_returns_logits_for_every_point():
    torch.manual_seed(0)
    net = Res16UNet34C(in_channels=3, num_sem_classes=20)
    b = room_batch(batch_size=2, points=1500, colour=True, voxel_size=0.1)
    # Duplicate every point of the first scene: both copies fall into one voxel.
    n0 = 1500
    xyz = torch.cat([b.xyz[:n0], b.xyz[:n0], b.xyz[n0:]])
    feats = torch.cat([b.feats[:n0], b.feats[:n0], b.feats[n0:]])
    sem = torch.randint(0, 20, (len(xyz),))
    batch = SceneBatch(xyz, feats, torch.tensor([0, 2 * n0, 2 * n0 + 1500]), b.label, sem, voxel_size=0.1)
    scene, semantic = net(batch)
    assert scene.shape == (2, 21) and semantic.shape == (len(xyz), 20)
    torch.testing.assert_close(semantic[:n0], semantic[n0:2 * n0])  # same voxel, same logits
    loss = torch.nn.functional.cross_entropy(scene, batch.label) + torch.nn.functional.cross_entropy(semantic, sem)
    loss.backward()
    for name, part in [("encoder", net.encoder), ("decoder", net.decoder), ("seg_head", net.seg_head),
                       ("cls_head", net.cls_head)]:
        assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in part.parameters()), name


def test_classification_only_skips_the_decoder():
    net = Res16UNet34C(in_channels=0).eval()
    batch = room_batch(batch_size=1, points=800, voxel_size=0.1)
    with torch.no_grad():
        scene, semantic = net(batch, segment=False)
        full_scene, _ = net(batch)
    assert semantic is None
    torch.testing.assert_close(scene, full_scene)


def test_each_kernel_map_is_built_once_per_forward(monkeypatch):
    """Down and up convs share maps; every (stride, kernel) map is built once per forward."""
    from models.sparse.coords import CoordinateManager

    built = []
    original = CoordinateManager._build
    monkeypatch.setattr(CoordinateManager, "_build", lambda self, *key: built.append(key) or original(self, *key))
    net = Res16UNet34C(in_channels=0)
    scene, semantic = net(room_batch(batch_size=2, points=800, voxel_size=0.1))
    (scene.sum() + semantic.sum()).backward()
    assert len(built) == len(set(built))
    # The four transposed convs reuse the k2 s2 maps of the four down convs.
    assert sum(1 for key in built if key[2] == 2) == 4


def test_classification_head_at_stride_1_is_the_same_head_on_finer_cells():
    """ClassificationHead.set_stride (perf.multitask_finetune --cls-head-stride) turns a trained
    stride-2 head into the stride-1 one."""
    from models.sparse import sparse_input
    from models.unet import ClassificationHead

    torch.manual_seed(0)
    paper = ClassificationHead(3, width=16, num_classes=5).eval()
    fine = ClassificationHead(3, width=16, num_classes=5, stride=1).eval()
    assert [p.shape for p in paper.parameters()] == [p.shape for p in fine.parameters()]
    fine.load_state_dict(paper.state_dict())
    x, _ = sparse_input(room_batch(colour=True), 0.5, 3)
    with torch.no_grad():
        coarse = paper(x)
        assert len(paper.convs[:2](x).feats) < len(fine.convs[:2](x).feats)  # stride 1 keeps every site
        paper.set_stride(1)
        assert torch.allclose(paper(x), fine(x)) and not torch.allclose(coarse, fine(x))

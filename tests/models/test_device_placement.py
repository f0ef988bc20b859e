"""Every op and network builds its tensors on its inputs' device, through the code a GPU runs.

No GPU is needed to check that: the inputs stay on the CPU while torch's default device is set to
``meta``, so a tensor made without ``device=`` (an ``arange``, a ``zeros``, an index table) lands
on ``meta`` and the first operation that mixes it with the inputs fails. The CPU-only fast paths
(scipy's k-d tree, torch_quickfps) are switched off, so kNN, ball query and FPS take their torch
paths, the ones a CUDA tensor takes; the kernel maps and the sparse convolutions have one path.
Results must equal those computed without the trap.
"""
from __future__ import annotations

import pytest
import torch

import models.ops.fps as fps_mod
import models.ops.neighbours as nb_mod
from datamodules.batch import SceneBatch
from models.ops import ball_query, farthest_point_sample, knn
from models.ops.neighbours import multi_scale_ball_query
from models.sparse.coords import CoordinateManager


@pytest.fixture
def gpu_paths(monkeypatch):
    """The torch paths that CUDA tensors take (no k-d tree, no quickfps)."""
    monkeypatch.setattr(nb_mod, "cKDTree", None)
    monkeypatch.setattr(fps_mod, "_quickfps", None)


def trapped(fn):
    """``fn()`` with torch's default device set to meta: a tensor made without ``device=`` breaks it."""
    with torch.device("meta"):
        return fn()


def clouds(b=2, n=600, seed=0) -> torch.Tensor:
    return torch.rand(b, n, 3, generator=torch.Generator().manual_seed(seed)) * torch.tensor([5.0, 4.0, 2.5])


def _same(a, b):
    if isinstance(a, (tuple, list)):
        for x, y in zip(a, b, strict=True):
            _same(x, y)
        return
    assert a.device.type == "cpu", a.device
    assert torch.equal(a, b)


def test_the_trap_catches_a_tensor_made_on_the_default_device():
    x = torch.zeros(3)
    with pytest.raises((RuntimeError, NotImplementedError)):
        trapped(lambda: x[torch.arange(2)] + torch.ones(2))  # arange and ones land on meta


def test_fps_torch_path(gpu_paths):
    x = clouds()
    _same(trapped(lambda: farthest_point_sample(x, 64)), farthest_point_sample(x, 64))


def test_knn_torch_path(gpu_paths):
    x = clouds()
    q = x[:, :50]
    _same(trapped(lambda: knn(x, 8, q)), knn(x, 8, q))
    _same(trapped(lambda: knn(x, 8, q, exact=True)), knn(x, 8, q, exact=True))
    # memory-bounded blocks (one cloud's query rows at a time)
    _same(trapped(lambda: knn(x, 8, q, max_bytes=4096)), knn(x, 8, q, max_bytes=4096))


def test_ball_query(gpu_paths):
    x = clouds()
    c = x[:, :40]
    _same(trapped(lambda: ball_query(c, x, 0.4, 16)), ball_query(c, x, 0.4, 16))
    far = c + 100.0  # empty balls: the nearest-point fallback
    _same(trapped(lambda: ball_query(far, x, 0.1, 8)), ball_query(far, x, 0.1, 8))
    _same(trapped(lambda: multi_scale_ball_query(c, x, [0.2, 0.4], [8, 32], max_bytes=8192)),
          multi_scale_ball_query(c, x, [0.2, 0.4], [8, 32], max_bytes=8192))


def _points(b=2, n=800, seed=0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    xyz = torch.randint(0, 40, (b * n, 3), generator=g)
    return torch.cat([torch.arange(b).repeat_interleave(n)[:, None], xyz], 1)


def test_kernel_maps():
    pts = _points()

    def build():
        cm = CoordinateManager(pts, 2)
        maps = [cm.kernel_map(1, 1, 3), cm.kernel_map(1, 2, 2), cm.kernel_map(2, 2, 3), cm.kernel_map(2, 4, 3)]
        tr = maps[1].transposed()
        return cm, maps, tr

    cm_t, maps_t, tr_t = trapped(build)
    cm, maps, tr = build()
    for a, b in zip([*maps_t, tr_t], [*maps, tr], strict=True):
        _same(a.in_idx, b.in_idx)
        _same(a.out_idx, b.out_idx)
        assert a.counts == b.counts
    _same(trapped(lambda: cm_t.coords(4)), cm.coords(4))
    _same(trapped(lambda: cm_t.neighbours(1)), cm.neighbours(1))


def _scene_batch(colour: bool, voxel_size: float | None = None, b=2, n=1024, seed=0) -> SceneBatch:
    g = torch.Generator().manual_seed(seed)
    xyz = torch.rand(b * n, 3, generator=g) * torch.tensor([5.0, 4.0, 2.5])
    feats = torch.rand(b * n, 3, generator=g) - 0.5 if colour else torch.zeros(b * n, 0)
    return SceneBatch(xyz=xyz, feats=feats, offsets=torch.arange(b + 1) * n, label=torch.arange(b) % 21,
                      sem=torch.randint(0, 20, (b * n,), generator=g), voxel_size=voxel_size)


def _networks():
    from models.dgcnn import DGCNN
    from models.pointnet import PointNet
    from models.pointnet2 import PointNet2
    from models.pointnext import PointNeXt
    from models.resnet14 import ResNet14
    from models.unet import Res16UNet34C

    return {
        "pointnet": (lambda: PointNet(in_channels=3), None),
        "dgcnn": (lambda: DGCNN(in_channels=3), None),
        "pointnet2": (lambda: PointNet2(in_channels=3), None),
        "pointnext": (lambda: PointNeXt(in_channels=3), None),
        "resnet14": (lambda: ResNet14(in_channels=3), 0.2),
        "unet": (lambda: Res16UNet34C(in_channels=3, num_sem_classes=20), 0.2),
    }


@pytest.mark.parametrize("name", list(_networks()))
def test_network_forward_and_backward(gpu_paths, name):
    """A training forward and backward of each backbone on CPU tensors with the trap set: the same
    outputs and gradients as without it."""
    make, voxel = _networks()[name]
    batch = _scene_batch(colour=True, voxel_size=voxel)

    torch.manual_seed(0)
    net = make()
    state = {k: v.clone() for k, v in net.state_dict().items()}

    def run(model):
        model.train()
        out = model(batch)
        out = out[0] if isinstance(out, tuple) else out
        loss = out.float().pow(2).mean()
        loss.backward()
        return out.detach(), [p.grad.detach().clone() for p in model.parameters() if p.grad is not None]

    ref_out, ref_grads = run(net)
    net.load_state_dict(state)
    net.zero_grad(set_to_none=True)
    out, grads = trapped(lambda: run(net))
    assert out.device.type == "cpu"
    torch.testing.assert_close(out, ref_out, rtol=1e-4, atol=1e-5)
    assert len(grads) == len(ref_grads)
    for g, r in zip(grads, ref_grads, strict=True):
        torch.testing.assert_close(g, r, rtol=1e-3, atol=1e-5)

"""Point ops against brute-force float64 references on random clouds."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from models.ops import (
    PointLinear,
    SharedMLP,
    ball_query,
    farthest_point_sample,
    farthest_point_sample_torch,
    gather,
    knn,
    pairwise_sqdist,
)
from models.ops.neighbours import multi_scale_ball_query

DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


def cloud(b, n, c=3, seed=0, dtype=torch.float64, scale=(5.5, 5.1, 2.4)):
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(b, n, c, generator=g, dtype=torch.float64)
    if c == 3:
        x = x * torch.tensor(scale, dtype=torch.float64)
    return x.to(dtype)


# ---------------------------------------------------------------- references (loops, float64)

def fps_reference(x: np.ndarray, k: int, start: int) -> list[int]:
    """Greedy FPS from scratch: each step recomputes every point's distance to the chosen set."""
    chosen = [start]
    for _ in range(k - 1):
        d = ((x[:, None, :] - x[None, chosen, :]) ** 2).sum(-1).min(1)
        chosen.append(int(np.argmax(d)))
    return chosen


def knn_reference(q: np.ndarray, x: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    d = ((q[:, None, :] - x[None, :, :]) ** 2).sum(-1)
    idx = np.argsort(d, axis=1, kind="stable")[:, :k]
    return np.take_along_axis(d, idx, 1), idx


def ball_reference(c: np.ndarray, x: np.ndarray, r: float, s: int) -> np.ndarray:
    out = np.empty((len(c), s), dtype=np.int64)
    for i, ci in enumerate(c):
        d = np.sqrt(((x - ci) ** 2).sum(-1))
        inside = np.nonzero(d < r)[0][:s]
        first = inside[0] if len(inside) else int(np.argmin(d))
        out[i] = np.concatenate([inside, np.full(s - len(inside), first)])
    return out


# ---------------------------------------------------------------- FPS

@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("start", [0, 17])
def test_fps_torch_matches_reference_exactly(device, start):
    x = cloud(3, 600, seed=start)
    got = farthest_point_sample_torch(x.to(device), 64, start_idx=start).cpu()
    for b in range(3):
        assert got[b].tolist() == fps_reference(x[b].numpy(), 64, start)


def test_fps_quickfps_is_exact_fps_from_the_given_start():
    pytest.importorskip("torch_quickfps")
    x = cloud(2, 1500, seed=3, dtype=torch.float32)
    fast = farthest_point_sample(x, 120, start_idx=5, backend="quickfps")
    assert fast.dtype == torch.int64 and fast.shape == (2, 120)
    # what quickfps guarantees: the start index, then greedy farthest points; on a cloud without
    # distance ties that is one order, the same as the pure-torch loop's and the float64 reference's
    assert torch.equal(fast, farthest_point_sample(x, 120, start_idx=5, backend="torch"))
    for b in range(2):
        assert fast[b].tolist() == fps_reference(x[b].double().numpy(), 120, 5)


@pytest.mark.parametrize("backend", ["torch", "quickfps"])
def test_fps_takes_every_distinct_position_first(backend):
    if backend == "quickfps":
        pytest.importorskip("torch_quickfps")
    base = cloud(1, 40, seed=4, dtype=torch.float32)
    x = torch.cat([base, base, base[:, :10]], 1)  # every position two or three times
    idx = farthest_point_sample(x, 40, backend=backend)[0]
    positions = {tuple(p) for p in x[0, idx].tolist()}
    assert len(positions) == 40


def test_fps_unbatched_and_errors():
    x = cloud(1, 50, dtype=torch.float32)[0]
    assert farthest_point_sample(x, 10).shape == (10,)
    with pytest.raises(ValueError):
        farthest_point_sample(x, 51)
    with pytest.raises(ValueError):
        farthest_point_sample(x, 5, backend="nope")


# ---------------------------------------------------------------- kNN

@pytest.mark.parametrize("backend,exact", [("torch", False), ("torch", True), ("kdtree", False)])
def test_knn_matches_reference(backend, exact):
    x = cloud(2, 700, seed=5)
    q = cloud(2, 90, seed=6)
    for query in (None, q):
        dist, idx = knn(x, 12, query=query, backend=backend, exact=exact)
        qq = x if query is None else query
        for b in range(2):
            ref_d, ref_i = knn_reference(qq[b].numpy(), x[b].numpy(), 12)
            np.testing.assert_array_equal(idx[b].numpy(), ref_i)
            np.testing.assert_allclose(dist[b].numpy(), ref_d, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("device", DEVICES)
def test_knn_float32_distances_and_feature_space(device):
    x = cloud(2, 500, c=16, seed=7, dtype=torch.float32).to(device)
    dist, idx = knn(x, 20)
    assert (idx[..., 0] == torch.arange(500, device=device)).all()  # a point finds itself first
    for b in range(2):
        ref_d, _ = knn_reference(x[b].double().cpu().numpy(), x[b].double().cpu().numpy(), 20)
        np.testing.assert_allclose(dist[b].cpu().numpy(), ref_d, rtol=1e-4, atol=1e-4)
        # the returned indices really are at the returned distances
        direct = (x[b][idx[b]] - x[b][:, None]).square().sum(-1)
        torch.testing.assert_close(direct, dist[b], rtol=1e-4, atol=1e-4)


def test_knn_blocks_give_the_same_answer():
    x = cloud(3, 400, c=8, seed=8)
    whole = knn(x, 10, backend="torch")
    per_cloud = knn(x, 10, backend="torch", max_bytes=400 * 400 * 16)
    per_rows = knn(x, 10, backend="torch", max_bytes=400 * 16 * 7)  # 7 query rows at a time
    for other in (per_cloud, per_rows):  # matmul blocking may change the last bits only
        assert torch.equal(whole[1], other[1])
        torch.testing.assert_close(whole[0], other[0])


# ---------------------------------------------------------------- ball query

@pytest.mark.parametrize("device", DEVICES)
def test_ball_query_matches_reference(device):
    x = cloud(2, 1500, seed=9)
    c = gather(x, farthest_point_sample_torch(x, 64))
    radii, ns = [0.4, 0.8, 1.6], [16, 32, 128]
    outs = multi_scale_ball_query(c.to(device), x.to(device), radii, ns)
    for out, r, s in zip(outs, radii, ns):
        assert torch.equal(out.cpu(), ball_query(c, x, r, s))
        for b in range(2):
            np.testing.assert_array_equal(out[b].cpu().numpy(), ball_reference(c[b].numpy(), x[b].numpy(), r, s))


def test_ball_query_float32_is_exact_at_the_boundary_far_from_the_origin():
    # points a few ulps inside and outside the sphere, 30 m from the origin: |a|^2 - 2ab + |b|^2
    # in float32 is off by ~1e-4 m^2 there, the coordinate differences are exact
    g = torch.Generator().manual_seed(10)
    centre = torch.tensor([30.0, -20.0, 3.0])
    r = 0.25
    direction = torch.nn.functional.normalize(torch.randn(400, 3, generator=g), dim=1)
    radial = r + torch.linspace(-4e-6, 4e-6, 400)
    x = (centre + direction * radial[:, None]).float()
    x = x[torch.randperm(400, generator=g)][None]
    idx = ball_query(centre.view(1, 1, 3), x, r, 400)
    ref = ball_reference(centre.double().view(1, 3).numpy(), x[0].double().numpy(), r, 400)
    np.testing.assert_array_equal(idx[0].numpy(), ref)


def test_ball_query_padding_empty_balls_and_blocks():
    x = cloud(2, 300, seed=11)
    far = torch.full((2, 1, 3), 100.0, dtype=torch.float64)
    idx = ball_query(far, x, 0.5, 4)  # nothing inside: the nearest point, repeated
    nearest = pairwise_sqdist(far, x, exact=True).argmin(-1)
    assert torch.equal(idx, nearest.unsqueeze(-1).expand(2, 1, 4))
    c = x[:, :50]
    small = ball_query(c, x, 0.3, 8)
    assert (small[..., 0] <= torch.arange(50)).all()  # a centre finds itself or an earlier point
    assert torch.equal(small, ball_query(c, x, 0.3, 8, max_bytes=300 * 12 * 5))


# ---------------------------------------------------------------- gather, distances, shared MLP

def test_gather_matches_indexing_and_gradcheck():
    x = cloud(2, 30, c=5, seed=12).requires_grad_()
    idx = torch.randint(0, 30, (2, 7, 4), generator=torch.Generator().manual_seed(0))
    assert torch.equal(gather(x, idx), x[torch.arange(2)[:, None, None], idx])
    assert torch.autograd.gradcheck(lambda t: gather(t, idx), (x,))


def test_pairwise_sqdist_both_modes():
    a, b = cloud(2, 40, seed=13), cloud(2, 50, seed=14)
    ref = ((a[:, :, None] - b[:, None]) ** 2).sum(-1)
    torch.testing.assert_close(pairwise_sqdist(a, b), ref)
    torch.testing.assert_close(pairwise_sqdist(a, b, exact=True), ref)


def test_point_linear_is_a_1x1_conv_with_batchnorm():
    torch.manual_seed(0)
    layer = PointLinear(6, 16).double()
    conv = nn.Conv2d(6, 16, 1, bias=False).double()
    bn = nn.BatchNorm2d(16).double()
    conv.weight.data.copy_(layer.linear.weight[:, :, None, None])
    x = cloud(2, 40, c=24, seed=15).view(2, 40, 4, 6)  # (B, M, K, C) channels last
    ours = layer(x)
    theirs = torch.relu(bn(conv(x.permute(0, 3, 1, 2)))).permute(0, 2, 3, 1)
    torch.testing.assert_close(ours, theirs)
    torch.testing.assert_close(layer.norm.running_mean, bn.running_mean)
    torch.testing.assert_close(layer.norm.running_var, bn.running_var)
    mlp = SharedMLP(6, [8, 8, 32])
    assert mlp.out_dim == 32 and mlp(x.float()).shape == (2, 40, 4, 32)


@pytest.mark.parametrize("dim", [1, 2, -1])
def test_max_pool_equals_max_and_passes_gradcheck(dim):
    from models.ops import max_pool

    x = torch.randn(2, 5, 4, 3, dtype=torch.float64, requires_grad=True)
    torch.testing.assert_close(max_pool(x, dim), x.max(dim).values)
    assert torch.autograd.gradcheck(lambda t: max_pool(t, dim), (x,))
    g = torch.randn_like(x.max(dim).values)
    a, = torch.autograd.grad(max_pool(x, dim), x, g)
    b, = torch.autograd.grad(x.max(dim).values, x, g)
    torch.testing.assert_close(a, b)


def test_max_pool_splits_the_gradient_over_tied_copies():
    """Padding duplicates points: two copies of the max row share its gradient, so the weight
    gradient of the layer before equals that of the literal max (which picks one copy)."""
    from models.ops import max_pool

    torch.manual_seed(0)
    lin = nn.Linear(3, 8)
    pts = torch.randn(1, 6, 3)
    padded = torch.cat([pts, pts[:, :2]], 1)  # rows 0 and 1 repeated, as padding does
    max_pool(lin(padded), 1).sum().backward()
    fused = lin.weight.grad.clone()
    lin.weight.grad = None
    lin(pts).max(1).values.sum().backward()
    torch.testing.assert_close(fused, lin.weight.grad)

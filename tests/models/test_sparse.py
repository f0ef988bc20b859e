"""Sparse layers against dense conv3d / conv_transpose3d / pooling on small random grids (float64).

Each check builds one feature leaf, runs it through the sparse layer and through the dense
operator on the scattered grid, and compares values at the active sites and the gradients
with respect to the features and the weights.
"""
from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

import models.sparse.coords as coords_module
from datamodules.batch import SceneBatch
from models.sparse import (
    GlobalAvgPool,
    GlobalMaxPool,
    SparseAvgPool3d,
    SparseConv3d,
    SparseConvTranspose3d,
    SparseMaxPool3d,
    SparseTensor,
    SubmanifoldConv3d,
    kernel_offsets,
    sparse_input,
    voxelize,
)

SHAPE = (12, 12, 12)  # a multiple of every stride below, so dense outputs cover every site


def random_sites(batch=2, shape=SHAPE, density=0.15, seed=0):
    g = torch.Generator().manual_seed(seed)
    mask = torch.rand(batch, *shape, generator=g) < density
    return mask.nonzero()  # (N, 4) [b, x, y, z]


def sparse_leaf(coords, channels, seed=1):
    g = torch.Generator().manual_seed(seed)
    x, _ = voxelize(coords, torch.randn(len(coords), channels, generator=g, dtype=torch.float64))
    feats = x.feats.clone().requires_grad_(True)
    return x.replace(feats), feats


def at_sites(dense, x: SparseTensor):
    grid = torch.div(x.coords[:, 1:], x.stride, rounding_mode="floor")
    return dense[x.coords[:, 0], :, grid[:, 0], grid[:, 1], grid[:, 2]]


def scatter_dense(x: SparseTensor, shape, fill=0.0):
    """Differentiable dense grid (B, C, *shape) of a sparse tensor, ``fill`` at empty voxels."""
    out = x.feats.new_full((x.batch_size, x.num_channels, *shape), fill)
    grid = torch.div(x.coords[:, 1:], x.stride, rounding_mode="floor")
    idx = (x.coords[:, 0], grid[:, 0], grid[:, 1], grid[:, 2])
    perm = out.permute(0, 2, 3, 4, 1).index_put(idx, x.feats)
    return perm.permute(0, 4, 1, 2, 3)


def dense_weight(w, k, transposed=False):
    w = w.view(k, k, k, w.shape[1], w.shape[2])
    return w.permute(3, 4, 0, 1, 2) if transposed else w.permute(4, 3, 0, 1, 2)


def compare(sparse_out: SparseTensor, dense_out, leaves, seed=2):
    """Values at active sites equal, and equal gradients of a random linear loss."""
    ref = at_sites(dense_out, sparse_out)
    torch.testing.assert_close(sparse_out.feats, ref, rtol=1e-10, atol=1e-10)
    g = torch.randn(sparse_out.feats.shape, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    mine = torch.autograd.grad((sparse_out.feats * g).sum(), leaves, retain_graph=True)
    theirs = torch.autograd.grad((ref * g).sum(), leaves)
    for a, b in zip(mine, theirs):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-10)


def coarser(x: SparseTensor, stride: int) -> SparseTensor:
    """The same batch at a coarser stride (sites quantised), features averaged."""
    return SparseAvgPool3d(stride, stride)(x)


# 1 input channel takes the im2col schedule, more the per-offset gather-matmul-scatter.
CHANNELS = [1, 3]


@pytest.fixture(params=["search", "hierarchy"])
def map_builder(request, monkeypatch):
    """Neighbour tables by search (these grids are small) or all the way through the parents."""
    if request.param == "hierarchy":
        monkeypatch.setattr(coords_module, "SEARCH_BELOW", 0)
    return request.param


@pytest.mark.parametrize("k,dilation", [(3, 1), (5, 1), (3, 2), (1, 1)])
@pytest.mark.parametrize("in_stride", [1, 2])
@pytest.mark.parametrize("channels", CHANNELS)
def test_submanifold_conv_matches_dense(k, dilation, in_stride, channels, map_builder):
    x, feats = sparse_leaf(random_sites(), channels)
    if in_stride > 1:
        x = coarser(x, in_stride)
    conv = SubmanifoldConv3d(channels, 4, k, dilation=dilation).double()
    out = conv(x)
    assert out.stride == x.stride and torch.equal(out.coords, x.coords)
    shape = tuple(s // x.stride for s in SHAPE)
    dense = F.conv3d(scatter_dense(x, shape), dense_weight(conv.weight, k),
                     padding=dilation * (k // 2), dilation=dilation)
    compare(out, dense, (feats, conv.weight))


@pytest.mark.parametrize("k,s", [(2, 2), (3, 2), (5, 2), (3, 3), (1, 2)])
@pytest.mark.parametrize("in_stride", [1, 2])
@pytest.mark.parametrize("channels", CHANNELS)
def test_strided_conv_matches_dense(k, s, in_stride, channels, map_builder):
    x, feats = sparse_leaf(random_sites(), channels)
    if in_stride > 1:
        x = coarser(x, in_stride)
    conv = SparseConv3d(channels, 5, k, stride=s).double()
    out = conv(x)
    assert out.stride == x.stride * s
    # Output sites are the input sites quantised to the coarser stride.
    q = torch.cat([x.coords[:, :1], torch.div(x.coords[:, 1:], out.stride, rounding_mode="floor") * out.stride], 1)
    assert torch.equal(torch.unique(q, dim=0), torch.unique(out.coords, dim=0))
    shape = tuple(v // x.stride for v in SHAPE)
    dense = F.conv3d(scatter_dense(x, shape), dense_weight(conv.weight, k), stride=s,
                     padding=k // 2 if k % 2 else 0)
    compare(out, dense, (feats, conv.weight))


@pytest.mark.parametrize("in_stride", [1, 2])
@pytest.mark.parametrize("channels", CHANNELS)
def test_transposed_conv_matches_dense_on_finer_sites(in_stride, channels, map_builder):
    fine, feats = sparse_leaf(random_sites(), 3)
    if in_stride > 1:
        fine = coarser(fine, in_stride)
    down = SparseConv3d(3, channels, 2, stride=2).double()
    coarse = down(fine)
    up = SparseConvTranspose3d(channels, 4, 2, stride=2).double()
    out = up(coarse)
    assert out.stride == fine.stride and torch.equal(out.coords, fine.coords)
    # The up path reuses the down path's kernel map instead of building its own.
    assert len([key for key in fine.manager._maps if key[:3] == (fine.stride, 2 * fine.stride, 2)]) == 1
    shape = tuple(v // coarse.stride for v in SHAPE)
    dense = F.conv_transpose3d(scatter_dense(coarse, shape), dense_weight(up.weight, 2, transposed=True), stride=2)
    compare(out, dense, (feats, down.weight, up.weight))


@pytest.mark.parametrize("k,s", [(2, 2), (3, 2)])
def test_max_pool_matches_dense(k, s):
    x, feats = sparse_leaf(random_sites(), 3)
    out = SparseMaxPool3d(k, s)(x)
    # Empty voxels must never win the max, so the dense grid holds -inf-like values there.
    dense = F.max_pool3d(scatter_dense(x, SHAPE, fill=-1e30), k, s, padding=k // 2 if k % 2 else 0)
    compare(out, dense, (feats,))


def test_avg_pool_averages_active_sites_only():
    x, feats = sparse_leaf(random_sites(), 3)
    out = SparseAvgPool3d(2, 2)(x)
    total = F.avg_pool3d(scatter_dense(x, SHAPE), 2, 2, divisor_override=1)
    ones = x.replace(torch.ones(len(x.feats), 1, dtype=torch.float64))
    count = F.avg_pool3d(scatter_dense(ones, SHAPE), 2, 2, divisor_override=1)
    compare(out, total / count.clamp(min=1), (feats,))


def test_global_pools_per_sample():
    coords = random_sites(batch=3)
    x, feats = sparse_leaf(coords, 4)
    avg, mx = GlobalAvgPool()(x), GlobalMaxPool()(x)
    for b in range(3):
        rows = x.coords[:, 0] == b
        torch.testing.assert_close(avg[b], feats[rows].mean(0))
        torch.testing.assert_close(mx[b], feats[rows].max(0).values)


def test_voxelize_averages_duplicates_and_maps_points_back():
    coords = torch.tensor([[0, 1, 2, 3], [0, 1, 2, 3], [1, 1, 2, 3], [0, -5, 0, 7]])
    feats = torch.tensor([[1.0], [3.0], [5.0], [7.0]])
    x, inverse = voxelize(coords, feats)
    assert len(x.coords) == 3 and x.batch_size == 2
    torch.testing.assert_close(x.coords[inverse], coords)  # negative coordinates survive the keys
    torch.testing.assert_close(x.feats[inverse][:, 0], torch.tensor([2.0, 2.0, 5.0, 7.0]))


def test_sparse_input_from_batch_uses_constant_feature_without_colour():
    xyz = torch.tensor([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.5, 0.5, 0.5], [1.0, 1.0, 1.0]])
    batch = SceneBatch(xyz=xyz, feats=torch.zeros(4, 0), offsets=torch.tensor([0, 3, 4]),
                       label=torch.tensor([0, 1]), sem=torch.zeros(4, dtype=torch.int64), voxel_size=0.05)
    x, inverse = sparse_input(batch)
    assert x.num_channels == 1 and torch.all(x.feats == 1)
    assert len(x.coords) == 3 and inverse[0] == inverse[1]
    assert x.coords[:, 0].tolist() == [0, 0, 1]


def test_kernel_map_cached_per_stride_and_kernel():
    x, _ = sparse_leaf(random_sites(), 2)
    conv_a, conv_b = SubmanifoldConv3d(2, 2, 3).double(), SubmanifoldConv3d(2, 2, 3).double()
    conv_b(conv_a(x))
    assert list(x.manager._maps) == [(1, 1, 3, 1)]
    m = x.manager.kernel_map(1, 1, 3)
    assert m is x.manager.kernel_map(1, 1, 3)
    assert m.counts[13] == len(x.coords) and m.identity == 13


def test_kernel_offsets_order_matches_conv3d_weight_layout():
    offs = kernel_offsets(3)
    assert offs.shape == (27, 3)
    assert offs[0].tolist() == [-1, -1, -1] and offs[1].tolist() == [-1, -1, 0] and offs[13].tolist() == [0, 0, 0]
    assert kernel_offsets(2).tolist()[:2] == [[0, 0, 0], [0, 0, 1]]


@pytest.mark.parametrize("stride", [1, 2])
def test_hierarchical_tables_equal_search_on_a_surface(stride):
    """Neighbour and strided tables through the parents equal a direct search (~6k sites)."""
    g = torch.Generator().manual_seed(3)
    u, v = torch.rand(2, 6000, generator=g) * 60
    pts = torch.stack([torch.randint(0, 2, (6000,), generator=g), u, v, 0.3 * u + 5 * torch.sin(v / 7)], 1)
    x, _ = voxelize(pts.floor().long(), torch.ones(6000, 1))
    m = x.manager
    if stride > 1:
        m.downsample(1, stride)
    assert m.size(stride) > coords_module.SEARCH_BELOW or stride > 1
    offsets3 = kernel_offsets(3)
    by_search = m._search_table(stride, stride, offsets3)
    torch.testing.assert_close(m._through_parents(stride, 2 * stride, offsets3, fine_query=True), by_search)
    m.downsample(stride, 2 * stride)
    for k in (2, 3, 5):
        offsets = kernel_offsets(k)
        torch.testing.assert_close(m._through_parents(stride, 2 * stride, offsets),
                                   m._search_table(stride, 2 * stride, offsets))


@pytest.mark.parametrize("channels", CHANNELS)
def test_conv_under_bf16_autocast_trains_in_float32_weights(channels):
    x, feats = sparse_leaf(random_sites(), channels)
    x = x.replace(feats.float())
    conv = SparseConv3d(channels, 4, 3, stride=2)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = SubmanifoldConv3d(4, 4, 3)(conv(x))
    assert out.feats.dtype == torch.float32
    out.feats.float().sum().backward()
    assert conv.weight.grad.dtype == torch.float32 and torch.isfinite(conv.weight.grad).all()


def _conv_and_grads(conv, x, grad):
    conv.zero_grad()
    leaf = x.feats.detach().clone().requires_grad_(True)
    out = conv(x.replace(leaf)).feats
    out.backward(grad)
    return out.detach(), leaf.grad, conv.weight.grad.clone()


@pytest.mark.parametrize("make_conv", [lambda: SubmanifoldConv3d(32, 24, 3), lambda: SparseConv3d(32, 24, 2, stride=2)],
                         ids=["submanifold", "strided"])
def test_wide_conv_under_bf16_autocast_multiplies_in_bf16_and_sums_in_float32(make_conv):
    """Wide convs: products in bfloat16, sums, output and gradients in float32, within bfloat16's
    rounding of the float32 conv; narrow ones (the stems) stay float32 to the bit."""
    x, _ = sparse_leaf(random_sites(density=0.3), 32)
    x = x.replace(x.feats.detach().float())
    torch.manual_seed(0)
    conv = make_conv()
    ref = _conv_and_grads(conv, x, grad := torch.randn(len(conv(x).feats), 24))
    with torch.autocast("cpu", dtype=torch.bfloat16):
        mixed = _conv_and_grads(conv, x, grad)
    for r, m in zip(ref, mixed):
        assert m.dtype == torch.float32
        assert not torch.equal(m, r)  # the products did run in bfloat16
        assert float((m - r).norm() / r.norm()) < 0.01  # bfloat16 keeps 8 bits: about 0.3 % here
    narrow = SubmanifoldConv3d(3, 8, 3)
    small = x.replace(x.feats[:, :3].contiguous())
    with torch.autocast("cpu", dtype=torch.bfloat16):
        under = narrow(small).feats
    assert torch.equal(under, narrow(small).feats)


def test_empty_batch_passes_through():
    x, _ = voxelize(torch.zeros(0, 4, dtype=torch.int64), torch.zeros(0, 3), batch_size=2)
    out = SparseConv3d(3, 4, 3, stride=2)(SubmanifoldConv3d(3, 3, 3)(x))
    assert out.feats.shape == (0, 4)
    assert GlobalAvgPool()(out).shape == (2, 4) and GlobalMaxPool()(out).abs().sum() == 0


def test_backend_switch_defaults_to_torch_and_is_guarded():
    from models.sparse import backend

    assert backend.get_backend() == "torch"
    with pytest.raises(ValueError):
        backend.set_backend("minkowski")
    try:
        import spconv  # noqa: F401
    except ImportError:
        with pytest.raises(ImportError):
            backend.set_backend("spconv")
        assert backend.get_backend() == "torch"
    assert not backend.use_spconv(torch.zeros(1, 1))  # CPU features never leave the torch path


def test_per_offset_only_gives_the_same_conv_with_exact_flops():
    from torch.utils.flop_counter import FlopCounterMode

    from models.sparse.functional import per_offset_only

    x, _ = sparse_leaf(random_sites(), 1)
    conv = SparseConv3d(1, 8, 5, stride=2).double()
    with FlopCounterMode(display=False) as blocks:
        out = conv(x).feats
    with per_offset_only(), FlopCounterMode(display=False) as exact:
        ref = conv(x).feats
    torch.testing.assert_close(out, ref)
    pairs = sum(x.manager.kernel_map(1, 2, 5).counts)
    assert exact.get_total_flops() == 2 * pairs * 1 * 8 < blocks.get_total_flops()


def test_bf16_products_run_on_few_row_counts():
    """oneDNN builds a kernel per matrix shape: the mixed conv pads every product's rows to one of
    a few sizes (64, 96, 128, 192, ...), never more than half as many rows again."""
    from models.sparse.functional import _rows

    sizes = {_rows(n) for n in range(1, 100_001)}
    assert len(sizes) <= 2 * 11 + 1
    assert all(n <= _rows(n) <= max(64, 1.5 * n) for n in range(1, 20_000))

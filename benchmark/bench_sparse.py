"""Speed of the pure-PyTorch sparse convolution (not a test; prints a report).

Run: ``OMP_NUM_THREADS=2 python -m benchmark.bench_sparse`` (add ``--quick`` for a short run).

1. Submanifold 3x3x3 conv, 32 -> 32 channels, forward + backward, on two surface-like rooms
   (~30k active voxels), against a dense ``conv3d`` on the same grids; the kernel-map
   build is timed separately, and the conv's matmul FLOPs are set against a measured
   ``torch.mm`` rate, both for a large square product and for the thin (n x 32) @ (32 x 32)
   products the conv is made of.
2. A ResNet14 training step at 5 cm voxels, batch 8 of ~100k-point rooms: scenes per second
   and FLOP utilisation (FlopCounterMode FLOPs / step time / the square-mm rate).

The CPU is shared with other work, so every number of one run is measured in that run,
repeats are interleaved, and the medians are reported; compare the ratios, not runs.
"""
from __future__ import annotations

import argparse
import statistics
import time

import torch
from torch.utils.flop_counter import FlopCounterMode

from datamodules.batch import SceneBatch
from models.heads import MLPHead
from models.resnet14 import ResNet14
from models.sparse import SubmanifoldConv3d, voxelize

ROOM = (6.0, 5.0, 2.5)


def room_points(n: int, g: torch.Generator, furniture: int = 6) -> torch.Tensor:
    """n points on the surfaces of a 6 x 5 x 2.5 m room and of a few boxes inside it."""
    boxes = [(torch.zeros(3), torch.tensor(ROOM))]
    for _ in range(furniture):
        size = torch.rand(3, generator=g) * torch.tensor([1.5, 1.5, 1.0]) + 0.3
        lo = torch.rand(3, generator=g) * (torch.tensor(ROOM) - size)
        lo[2] = 0.0
        boxes.append((lo, size))
    area = torch.tensor([float(2 * (s[0] * s[1] + s[1] * s[2] + s[0] * s[2])) for _, s in boxes])
    which = torch.multinomial(area, n, replacement=True, generator=g)
    lo = torch.stack([b[0] for b in boxes])[which]
    size = torch.stack([b[1] for b in boxes])[which]
    xyz = lo + torch.rand(n, 3, generator=g) * size
    axis = torch.randint(0, 3, (n,), generator=g)
    side = torch.randint(0, 2, (n,), generator=g).to(xyz.dtype)
    rows = torch.arange(n)
    xyz[rows, axis] = lo[rows, axis] + side * size[rows, axis]
    return xyz


def room_batch(batch_size: int, points: int, voxel_size: float, seed: int = 0) -> SceneBatch:
    g = torch.Generator().manual_seed(seed)
    xyz = torch.cat([room_points(points, g) for _ in range(batch_size)])
    return SceneBatch(xyz=xyz, feats=torch.zeros(len(xyz), 0), offsets=torch.arange(batch_size + 1) * points,
                      label=torch.randint(0, 21, (batch_size,), generator=g),
                      sem=torch.zeros(len(xyz), dtype=torch.int64), voxel_size=voxel_size)


def timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def median_interleaved(fns: dict, repeats: int) -> dict[str, float]:
    """Median seconds of each callable, the repeats of all callables interleaved."""
    for fn in fns.values():
        fn()  # warm-up: allocator, thread pool, lazy initialisation
    times = {k: [] for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            times[k].append(timed(fn))
    return {k: statistics.median(v) for k, v in times.items()}


def mm_rates(repeats: int) -> dict[str, float]:
    """GFLOP/s of a large square fp32 product and of a thin (16k x 32) @ (32 x 32) one."""
    a, b = torch.randn(2048, 2048), torch.randn(2048, 2048)
    t, w = torch.randn(16384, 32), torch.randn(32, 32)
    secs = median_interleaved({"square": lambda: a @ b, "thin": lambda: t @ w}, repeats)
    return {"square": 2 * 2048**3 / secs["square"] / 1e9, "thin": 2 * 16384 * 32 * 32 / secs["thin"] / 1e9}


def bench_conv(voxel_size: float, repeats: int, dense: bool) -> dict:
    batch = room_batch(2, 100_000, voxel_size, seed=1)
    coords, feats = batch.sparse()
    x, _ = voxelize(coords, feats, 2)
    n = len(x.coords)
    conv = SubmanifoldConv3d(32, 32, 3)
    f = torch.randn(n, 32, requires_grad=True)
    kmap = x.manager.kernel_map(1, 1, 3)
    pairs = sum(kmap.counts)
    grad = torch.randn(n, 32)

    def build():
        voxelize(coords, feats, 2)[0].manager.kernel_map(1, 1, 3)

    def sparse_step():
        out = conv(x.replace(f))
        out.feats.backward(grad)

    fns = {"map": build, "sparse": sparse_step}
    shape = tuple(int(v) + 1 for v in x.coords[:, 1:].max(0).values.tolist())
    if dense:
        dense_in = torch.zeros(2, 32, *shape)
        dense_in[x.coords[:, 0], :, x.coords[:, 1], x.coords[:, 2], x.coords[:, 3]] = f.detach()
        dense_in.requires_grad_(True)
        w = torch.randn(32, 32, 3, 3, 3, requires_grad=True)
        dense_grad = torch.randn(2, 32, *shape)

        def dense_step():
            torch.nn.functional.conv3d(dense_in, w, padding=1).backward(dense_grad)

        fns["dense"] = dense_step
    secs = median_interleaved(fns, repeats)
    # fwd: one (n_k x 32) @ (32 x 32) per offset; bwd: the same for the input and the weight.
    flops = 3 * 2 * pairs * 32 * 32
    return {"voxels": n, "pairs": pairs, "grid": shape, "secs": secs, "flops": flops}


def bench_resnet14(batch_size: int, points: int, repeats: int) -> dict:
    batch = room_batch(batch_size, points, 0.05, seed=2)
    net, head = ResNet14(in_channels=0), MLPHead(512, hidden=[], dropout=0)
    params = list(net.parameters()) + list(head.parameters())
    opt = torch.optim.Adam(params, lr=1e-3)

    def step():
        opt.zero_grad(set_to_none=True)
        loss = torch.nn.functional.cross_entropy(head(net(batch)), batch.label)
        loss.backward()
        opt.step()

    with FlopCounterMode(display=False) as counter:
        step()
    flops = counter.get_total_flops()
    coords, _ = batch.sparse()
    voxels = len(torch.unique(coords, dim=0))
    secs = median_interleaved({"step": step}, repeats)["step"]
    return {"voxels": voxels, "secs": secs, "flops": flops}


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="fewer repeats, smaller ResNet14 batch")
    p.add_argument("--conv-voxel", type=float, default=0.09, help="voxel size (m) of the conv benchmark")
    p.add_argument("--no-dense", action="store_true")
    args = p.parse_args(argv)
    repeats = 3 if args.quick else 7
    torch.manual_seed(0)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    rates = mm_rates(repeats)
    print(f"torch.mm fp32: square 2048^3 {rates['square']:.1f} GFLOP/s, thin (16k x 32)@(32 x 32) "
          f"{rates['thin']:.1f} GFLOP/s")

    c = bench_conv(args.conv_voxel, repeats, dense=not args.no_dense)
    s = c["secs"]
    print(f"\nsubmanifold 3x3x3, 32 -> 32, fwd + bwd: {c['voxels']} voxels, {c['pairs']} pairs "
          f"({c['pairs'] / c['voxels']:.1f} per voxel), grids {c['grid']}")
    print(f"  kernel map build  {s['map'] * 1e3:8.1f} ms  ({s['map'] / s['sparse']:.2f} of the conv's fwd + bwd)")
    print(f"  sparse fwd + bwd  {s['sparse'] * 1e3:8.1f} ms  {c['flops'] / s['sparse'] / 1e9:6.1f} GFLOP/s = "
          f"{c['flops'] / s['sparse'] / 1e9 / rates['thin']:.2f} of thin mm, "
          f"{c['flops'] / s['sparse'] / 1e9 / rates['square']:.2f} of square mm")
    if "dense" in s:
        print(f"  dense conv3d      {s['dense'] * 1e3:8.1f} ms  (sparse is {s['dense'] / s['sparse']:.1f}x faster)")

    bs, pts = (2, 50_000) if args.quick else (8, 100_000)
    r = bench_resnet14(bs, pts, max(2, repeats // 2))
    print(f"\nResNet14 training step, 5 cm voxels, batch {bs} x {pts} points ({r['voxels']} voxels):")
    print(f"  {r['secs']:.2f} s/step = {bs / r['secs']:.1f} scenes/s; {r['flops'] / 1e9:.1f} GFLOP/step "
          f"-> {r['flops'] / r['secs'] / 1e9:.1f} GFLOP/s = {r['flops'] / r['secs'] / 1e9 / rates['square']:.1%} "
          f"of square mm")


if __name__ == "__main__":
    main()

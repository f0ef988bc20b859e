"""Speed of the pure-PyTorch sparse convolution (not a test; prints a report).

Run: ``python -m perf.sparse`` (``--quick`` for a short run, ``--threads 1 2`` to
choose the thread counts; each is measured in the same run).

1. Submanifold 3x3x3 conv, 32 -> 32 channels, forward + backward, on two surface-like rooms
   (~30k active voxels), against a dense ``conv3d`` on the same grids; the kernel-map build
   is timed on its own, and the conv's matmul FLOPs are set against measured ``torch.mm``
   rates: a large square product, and the thin (n x 32) @ (32 x 32) products the conv is
   made of.
2. A ResNet14 training step at 5 cm voxels, batch 8 of ~100k-point rooms: scenes per second
   and FLOP utilisation (FlopCounterMode FLOPs / step time / the square-mm rate), with the
   time split into voxelisation + kernel maps, forward + backward, and the Adam step. FLOPs
   are counted with the per-offset schedule, i.e. the products of existing voxel pairs only:
   the im2col stem multiplies zeros too, which FlopCounterMode would count as work.
3. With ``--unet``, forward + backward of the multi-task U-Net (batch 2), the same way.

The CPU is shared with other work, so every number of one run is measured in that run,
repeats are interleaved, and the fastest repeat is reported (the least disturbed one). Wall
time is what a user waits for; CPU time (``process_time`` divided by the threads) is also
shown, because other processes on the same cores inflate wall time, above all with
several threads, whose parallel regions wait for a descheduled thread. Compare ratios
within one run, not numbers across runs.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from datamodules.batch import SceneBatch
from models.heads import MLPHead
from models.resnet14 import ResNet14
from models.sparse import SubmanifoldConv3d, sparse_input, voxelize
from models.sparse.functional import per_offset_only
from models.unet import Res16UNet34C
from perf.common import best_of, mm_rates, room_points


def room_batch(batch_size: int, points: int, voxel_size: float, seed: int = 0) -> SceneBatch:
    g = torch.Generator().manual_seed(seed)
    xyz = torch.cat([room_points(points, g) for _ in range(batch_size)])
    return SceneBatch(xyz=xyz, feats=torch.zeros(len(xyz), 0), offsets=torch.arange(batch_size + 1) * points,
                      label=torch.randint(0, 21, (batch_size,), generator=g),
                      sem=torch.zeros(len(xyz), dtype=torch.int64), voxel_size=voxel_size)


def bench_conv(voxel_size: float, repeats: int, dense: bool, points: int = 100_000) -> dict:
    """Two rooms of ``points`` points each; returns sizes, best (wall, cpu) seconds of the kernel
    map, the sparse fwd + bwd and the dense one, the conv's FLOPs and the voxel coordinates
    (for the same conv in other libraries: :func:`bench_ocnn`)."""
    batch = room_batch(2, points, voxel_size, seed=1)
    coords, feats = batch.sparse()
    x, _ = voxelize(coords, feats, 2)
    n = len(x.coords)
    conv = SubmanifoldConv3d(32, 32, 3)
    f = torch.randn(n, 32, requires_grad=True)
    pairs = sum(x.manager.kernel_map(1, 1, 3).counts)
    grad = torch.randn(n, 32)

    fresh = [voxelize(coords, feats, 2)[0] for _ in range(repeats + 1)]  # managers without maps

    def kernel_map():  # what every forward pays once per stride
        fresh.pop().manager.kernel_map(1, 1, 3).pairs()

    def sparse_step():
        out = conv(x.replace(f))
        out.feats.backward(grad)

    fns = {"map": kernel_map, "sparse": sparse_step}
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
    secs = best_of(fns, repeats)
    # fwd: one (n_k x 32) @ (32 x 32) per offset; bwd: the same for the input and the weight.
    return {"voxels": n, "pairs": pairs, "grid": shape, "secs": secs, "flops": 3 * 2 * pairs * 32 * 32,
            "coords": x.coords}


# --- the same conv in O-CNN (ocnn), which is no dependency of the suite ------------------------
OCNN_VENV = Path(os.environ.get("SCENEBENCH_OCNN_VENV", "/tmp/ocnn-venv"))

# Runs with the Python of O-CNN's own venv. ocnn imports torchvision at import time for one
# image model only; a stub stands in for it, so that venv needs no torchvision (nor its torch pin).
_OCNN_WORKER = r"""
import json, sys, time, types
tv, tvm = types.ModuleType("torchvision"), types.ModuleType("torchvision.models")
tvm.resnet18, tv.models = None, tvm
sys.modules.update({"torchvision": tv, "torchvision.models": tvm})
import numpy as np, torch, ocnn
coords_path, repeats, threads = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
torch.set_num_threads(threads)
torch.manual_seed(0)
c = torch.from_numpy(np.load(coords_path)).long()
batch_size = int(c[:, 0].max()) + 1
depth = max(2, int(np.ceil(np.log2(int(c[:, 1:].max()) + 1))))
# voxel centres scaled into [-1, 1]: the octree's cells at this depth are exactly our voxels
pts = (c[:, 1:].double() + 0.5) / 2 ** (depth - 1) - 1
octree = ocnn.octree.Octree(depth, full_depth=2, batch_size=batch_size)
octree.build_octree(ocnn.octree.Points(pts.float(), batch_id=c[:, :1].float(), batch_size=batch_size))
octree.construct_all_neigh()
n = int(octree.nnum_nempty[depth])
best = {}
for method in ("block_gemm", "explicit_gemm"):  # its two CPU paths (triton needs CUDA)
    conv = ocnn.nn.OctreeConv(32, 32, [3], nempty=True, method=method)
    f, g = torch.randn(n, 32, requires_grad=True), torch.randn(n, 32)
    times = []
    for _ in range(repeats + 1):  # the first is a warm-up
        t, c = time.perf_counter(), time.process_time()
        conv(f, octree, depth).backward(g)
        times.append((time.perf_counter() - t, (time.process_time() - c) / threads))
    best[method] = [min(w for w, _ in times[1:]), min(c for _, c in times[1:])]
print(json.dumps({"version": ocnn.__version__, "voxels": n, "depth": depth, "secs": best}))
"""


class OcnnUnavailable(RuntimeError):
    """ocnn cannot be run here; the message says why."""


def setup_ocnn(venv: Path = OCNN_VENV, torch_requirement: str = f"torch=={torch.__version__.split('+')[0]}") -> None:
    """A scratch venv with torch and ocnn (``--no-deps``: its pins would replace torch)."""
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    pip = [str(venv / "bin" / "python"), "-m", "pip", "install", "-q"]
    subprocess.run(pip + [torch_requirement], check=True)
    subprocess.run(pip + ["--no-deps", "ocnn", "numpy", "packaging"], check=True)


def bench_ocnn(coords: torch.Tensor, repeats: int, threads: int, venv: Path = OCNN_VENV,
               timeout: float = 600) -> dict:
    """Submanifold-equivalent octree conv (3x3x3, 32 -> 32, non-empty nodes only) of ocnn on the
    same voxels, fwd + bwd, in a subprocess of ocnn's venv: {version, voxels, depth, secs: per
    method the best (wall s, CPU s per thread)}. Raises :class:`OcnnUnavailable` when that venv or ocnn is missing or fails."""
    python = venv / "bin" / "python"
    if not python.is_file():
        raise OcnnUnavailable(f"no venv at {venv} (python -m perf.bench --setup-ocnn makes one)")
    with tempfile.TemporaryDirectory(prefix="bench_ocnn_") as tmp:
        path = Path(tmp) / "coords.npy"
        np.save(path, coords.numpy())
        env = dict(os.environ, OMP_NUM_THREADS=str(threads))
        try:
            proc = subprocess.run([str(python), "-c", _OCNN_WORKER, str(path), str(repeats), str(threads)],
                                  check=False, capture_output=True, text=True, timeout=timeout, env=env)
        except subprocess.TimeoutExpired:
            raise OcnnUnavailable(f"ocnn run exceeded {timeout:.0f} s") from None
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        raise OcnnUnavailable(f"ocnn run failed: {last}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def bench_resnet14(batch_size: int, points: int, repeats: int) -> dict:
    batch = room_batch(batch_size, points, 0.05, seed=2)
    net, head = ResNet14(in_channels=0), MLPHead(512, hidden=[], dropout=0)
    params = list(net.parameters()) + list(head.parameters())
    adam = torch.optim.Adam(params, lr=1e-3)
    fused = torch.optim.Adam(params, lr=1e-3, fused=True)

    def fwd_bwd():
        for p in params:
            p.grad = None
        torch.nn.functional.cross_entropy(head(net(batch)), batch.label).backward()

    def step(opt):
        fwd_bwd()
        opt.step()

    with per_offset_only(), FlopCounterMode(display=False) as counter:
        fwd_bwd()
    flops = counter.get_total_flops()
    voxels = len(sparse_input(batch)[0].coords)
    secs = best_of({"fwd_bwd": fwd_bwd, "step": lambda: step(adam), "step_fused": lambda: step(fused)}, repeats)
    return {"voxels": voxels, "secs": secs, "flops": flops, "maps": _map_time(net, batch, repeats)}


def bench_unet(batch_size: int, points: int, repeats: int) -> dict:
    """Forward + backward of the multi-task U-Net (both heads), xyz only, 5 cm voxels."""
    batch = room_batch(batch_size, points, 0.05, seed=3)
    net = Res16UNet34C(in_channels=0)
    sem = torch.randint(0, 20, (len(batch.xyz),))

    def fwd_bwd():
        net.zero_grad(set_to_none=True)
        scene, semantic = net(batch)
        (torch.nn.functional.cross_entropy(scene, batch.label)
         + torch.nn.functional.cross_entropy(semantic, sem)).backward()

    with per_offset_only(), FlopCounterMode(display=False) as counter:
        fwd_bwd()
    return {"secs": best_of({"fwd_bwd": fwd_bwd}, repeats)["fwd_bwd"], "flops": counter.get_total_flops()}


def _map_time(net: ResNet14, batch: SceneBatch, repeats: int) -> tuple[float, float]:
    """Voxelisation plus every kernel map of a ResNet14 forward: a forward on a fresh batch
    minus one on sites whose maps are already cached (so each map is built in the form the
    convolution reads it)."""
    def trunk(x):
        with torch.no_grad():
            net.pool(net.conv5(net.stages(net.stem(x))))

    cached, _ = sparse_input(batch)
    net.eval()  # batch statistics must not drift between the two
    secs = best_of({"fresh": lambda: trunk(sparse_input(batch)[0]), "cached": lambda: trunk(cached)}, repeats)
    net.train()
    return secs["fresh"][0] - secs["cached"][0], secs["fresh"][1] - secs["cached"][1]


def report(args) -> None:
    repeats = 3 if args.quick else 5
    print(f"\n=== {torch.get_num_threads()} thread(s) ===")
    rates = mm_rates(repeats)
    print(f"torch.mm fp32: square 2048^3 {rates['square']:.1f} GFLOP/s, thin (16k x 32) @ (32 x 32) "
          f"{rates['thin']:.1f} GFLOP/s")

    c = bench_conv(args.conv_voxel, repeats, dense=not args.no_dense)
    s = c["secs"]
    gflops = c["flops"] / s["sparse"][0] / 1e9
    print(f"submanifold 3x3x3, 32 -> 32, fwd + bwd: {c['voxels']} voxels, {c['pairs']} pairs "
          f"({c['pairs'] / c['voxels']:.1f} per voxel), grids {c['grid']}")
    print(f"  kernel map build  {s['map'][0] * 1e3:7.1f} ms wall {s['map'][1] * 1e3:7.1f} ms cpu  "
          f"= {s['map'][0] / s['sparse'][0]:.2f} of the conv's fwd + bwd")
    print(f"  sparse fwd + bwd  {s['sparse'][0] * 1e3:7.1f} ms wall {s['sparse'][1] * 1e3:7.1f} ms cpu  "
          f"{gflops:.1f} GFLOP/s = {gflops / rates['thin']:.2f} of thin mm, {gflops / rates['square']:.2f} of square")
    if "dense" in s:
        print(f"  dense conv3d      {s['dense'][0] * 1e3:7.1f} ms wall {s['dense'][1] * 1e3:7.1f} ms cpu  "
              f"(sparse {s['dense'][0] / s['sparse'][0]:.1f}x faster)")
    try:
        o = bench_ocnn(c["coords"], repeats, torch.get_num_threads())
        method, (wall, cpu) = min(o["secs"].items(), key=lambda kv: kv[1][0])
        print(f"  ocnn {o['version']:7s}      {wall * 1e3:7.1f} ms wall {cpu * 1e3:7.1f} ms cpu  ({method}, "
              f"{o['voxels']} voxels; sparse {wall / s['sparse'][0]:.1f}x faster)")
    except OcnnUnavailable as e:
        print(f"  ocnn: skipped ({e})")

    bs, pts = (2, 100_000) if args.quick else (8, 100_000)
    r = bench_resnet14(bs, pts, max(2, repeats - 2))
    s = r["secs"]
    print(f"ResNet14 training step, 5 cm voxels, batch {bs} x {pts} points ({r['voxels']} voxels), "
          f"{r['flops'] / 1e9:.1f} GFLOP (fwd + bwd):")
    print(f"  voxelise + maps   {r['maps'][0]:6.2f} s wall {r['maps'][1]:6.2f} s cpu")
    for key, name in [("fwd_bwd", "fwd + bwd"), ("step", "step, Adam"), ("step_fused", "step, fused Adam")]:
        w = s[key][0]
        print(f"  {name:17} {w:6.2f} s wall {s[key][1]:6.2f} s cpu  {bs / w:5.2f} scenes/s  "
              f"{r['flops'] / w / 1e9:5.1f} GFLOP/s = {r['flops'] / w / 1e9 / rates['square']:.1%} of square mm")
    if args.unet:
        u = bench_unet(2, 100_000, max(2, repeats - 3))
        w = u["secs"][0]
        print(f"Res16UNet34C fwd + bwd, 5 cm voxels, batch 2 x 100000 points: {w:.2f} s wall "
              f"{u['secs'][1]:.2f} s cpu, {u['flops'] / 1e9:.0f} GFLOP -> {u['flops'] / w / 1e9:.1f} GFLOP/s = "
              f"{u['flops'] / w / 1e9 / rates['square']:.1%} of square mm")


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="fewer repeats, ResNet14 batch 2")
    p.add_argument("--threads", type=int, nargs="+", default=[2, 1])
    p.add_argument("--conv-voxel", type=float, default=0.09, help="voxel size (m) of the conv benchmark")
    p.add_argument("--no-dense", action="store_true")
    p.add_argument("--unet", action="store_true", help="also time a multi-task U-Net step")
    args = p.parse_args(argv)
    torch.manual_seed(0)
    print(f"torch {torch.__version__}; sparse conv benchmark (best of interleaved repeats)")
    for threads in args.threads:
        torch.set_num_threads(threads)
        report(args)


if __name__ == "__main__":
    main()

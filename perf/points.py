"""Speed of the point networks and point ops on this machine's CPU cores (not a test).

Training throughput (scenes/s) of PointNet, PointNet++ and DGCNN at the paper's input (batch 16,
4096 points) and their model FLOP utilisation: FLOPs of one training step, counted by
``torch.utils.flop_counter.FlopCounterMode``, over the step time and the machine's fp32 matmul
rate measured here with a large ``torch.mm``. Two counts per model:

- nominal: the architecture as written (``factorized=False``: every first layer multiplies each
  of the M x K grouped copies); MFU uses this, like the PaLM definition of model FLOPs;
- executed: what the default factorised implementation really multiplies (fewer FLOPs, faster).

Then kNN (k=20, 16 x 4096), ball query (PointNet++ SA1 settings) and FPS (16384 of 150k points)
against scipy, brute-force torch and open3d. The machine is shared: compare ratios from one run.

    OMP_NUM_THREADS=2 .venv/bin/python -m perf.points [--models pointnet2 dgcnn] [--profile]
"""
from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.utils.flop_counter import FlopCounterMode

from datamodules.batch import SceneBatch
from models.dgcnn import DGCNN
from models.heads import MLPHead
from models.ops import ball_query, farthest_point_sample, gather, knn
from models.ops.memory import retain_freed_memory
from models.ops.neighbours import multi_scale_ball_query
from models.pointnet import PointNet
from models.pointnet2 import PointNet2
from perf.common import best_time, matmul_peak, room_cloud

MODELS: dict[str, tuple[Callable[..., nn.Module], dict]] = {
    "pointnet": (PointNet, {"hidden": [512]}),
    "pointnet2": (PointNet2, {"hidden": [512, 256]}),
    "dgcnn": (DGCNN, {"hidden": [512, 256], "activation": "leaky_relu"}),
}


def random_batch(b: int, n: int, channels: int) -> SceneBatch:
    xyz = room_cloud(b, n).reshape(-1, 3)
    g = torch.Generator().manual_seed(1)
    return SceneBatch(xyz, torch.rand(b * n, channels, generator=g) - 0.5, torch.arange(b + 1) * n,
                      torch.randint(0, 21, (b,), generator=g), torch.zeros(b * n, dtype=torch.int64))


def build(name: str, channels: int, **kwargs) -> nn.Module:
    cls, head = MODELS[name]
    backbone = cls(channels, **kwargs)
    return nn.Sequential(backbone, MLPHead(backbone.out_dim, **head))


def step_flops(model: nn.Module, batch: SceneBatch) -> int:
    with FlopCounterMode(display=False) as counter:
        nn.functional.cross_entropy(model(batch), batch.label).backward()
    model.zero_grad(set_to_none=True)
    return counter.get_total_flops()


def bench_model(name: str, args) -> dict:
    torch.manual_seed(0)
    batch = random_batch(args.batch, args.points, args.channels)
    model = build(name, args.channels)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)

    def train_step():
        opt.zero_grad(set_to_none=True)
        nn.functional.cross_entropy(model(batch), batch.label).backward()
        opt.step()

    # the machine is shared: the matmul rate is measured right before and after the model
    peak_before = matmul_peak()
    seconds = best_time(train_step, args.steps)
    peak = (peak_before + matmul_peak()) / 2
    # FLOPs are linear in the batch (every op is per scene): count on 2 scenes and scale, as the
    # literal models need several times the memory (literal DGCNN: ~15 GB at batch 16)
    small = random_batch(2, args.points, args.channels)
    executed = step_flops(model, small) * args.batch / 2
    nominal = executed
    if name != "pointnet":  # PointNet has no factorised layer
        literal = build(name, args.channels, factorized=False)
        literal.load_state_dict(model.state_dict())
        nominal = step_flops(literal, small) * args.batch / 2
        del literal
    row = {"model": name, "channels": args.channels, "batch": args.batch, "points": args.points,
               "step_s": seconds, "scenes_per_s": args.batch / seconds,
               "nominal_gflop_per_scene": nominal / args.batch / 1e9,
               "executed_gflop_per_scene": executed / args.batch / 1e9,
               "matmul_peak_gflops": peak / 1e9, "mfu": nominal / seconds / peak, "executed_utilisation": executed / seconds / peak,
               "params": sum(p.numel() for p in model.parameters())}
    if args.profile:
        from torch.profiler import ProfilerActivity, profile
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            train_step()
        print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=args.profile_rows))
    return row


def kdtree_knn(x: np.ndarray, k: int) -> None:
    from scipy.spatial import cKDTree
    for cloud in x:
        cKDTree(cloud).query(cloud, k, workers=-1)


def kdtree_ball(centres: np.ndarray, x: np.ndarray, r: float, s: int) -> np.ndarray:
    """scipy's radius search, then PointNet++'s rule (first s by index, pad with the first)."""
    from scipy.spatial import cKDTree
    out = np.empty(centres.shape[:2] + (s,), dtype=np.int64)
    for b, (c, cloud) in enumerate(zip(centres, x)):
        for i, found in enumerate(cKDTree(cloud).query_ball_point(c, r, return_sorted=True, workers=-1)):
            found = found[:s]
            out[b, i, :len(found)] = found
            out[b, i, len(found):] = found[0]
    return out


def brute_knn(x: torch.Tensor, k: int) -> torch.Tensor:
    """One cdist over the whole batch (B x N x N in memory) and a topk."""
    return torch.cdist(x, x).topk(k, largest=False).indices


def brute_ball(centres: torch.Tensor, x: torch.Tensor, r: float, s: int) -> torch.Tensor:
    d = torch.cdist(centres, x, compute_mode="donot_use_mm_for_euclid_dist")
    n = x.shape[1]
    first = torch.where(d < r, torch.arange(n), n).topk(s, largest=False).values
    return torch.where(first < n, first, first[..., :1])


def torch_fps_loop(x: torch.Tensor, k: int) -> torch.Tensor:
    return farthest_point_sample(x, k, backend="torch")


def bench_ops(args) -> dict:
    res = {}
    x = room_cloud(16, 4096)
    xn = x.double().numpy()
    res["knn_k20_16x4096_s"] = {
        "ours_auto": best_time(lambda: knn(x, 20), args.op_repeats),
        "ours_torch_blocked": best_time(lambda: knn(x, 20, backend="torch"), args.op_repeats),
        "scipy_ckdtree": best_time(lambda: kdtree_knn(xn, 20), args.op_repeats),
        "brute_torch_cdist_topk": best_time(lambda: brute_knn(x, 20), args.op_repeats),
    }
    for c in (6, 16, 64):  # where the k-d tree stops paying: the kNN backend's cut-off
        xc = torch.rand(16, 4096, c)
        res["knn_k20_16x4096_s"][f"dim{c}_kdtree"] = best_time(lambda xc=xc: knn(xc, 20, backend="kdtree"), 1)
        res["knn_k20_16x4096_s"][f"dim{c}_torch"] = best_time(lambda xc=xc: knn(xc, 20, backend="torch"), 1)
    xs = x * 0.25  # PointNet++ units
    centres = gather(xs, farthest_point_sample(xs, 512))
    radii, ns = (0.1, 0.2, 0.4), (16, 32, 128)
    cn, xsn = centres.double().numpy(), xs.double().numpy()
    res["ball_query_sa1_16x512_of_4096_s"] = {
        "ours_multiscale": best_time(lambda: multi_scale_ball_query(centres, xs, radii, ns), args.op_repeats),
        "ours_per_scale": best_time(lambda: [ball_query(centres, xs, r, s) for r, s in zip(radii, ns)],
                                    args.op_repeats),
        "scipy_ckdtree": best_time(lambda: [kdtree_ball(cn, xsn, r, s) for r, s in zip(radii, ns)], 1),
        "brute_torch_cdist_topk": best_time(lambda: [brute_ball(centres, xs, r, s) for r, s in zip(radii, ns)],
                                            args.op_repeats),
    }
    big = room_cloud(1, 150_000, seed=2)[0]
    fps = {"ours_auto": best_time(lambda: farthest_point_sample(big, 16384), args.op_repeats)}
    try:
        import open3d as o3d
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(big.double().numpy()))
        fps["open3d"] = best_time(lambda: pcd.farthest_point_down_sample(16384), 1, warmup=0)
    except ImportError:
        fps["open3d"] = None
    if args.torch_fps_samples:
        # one vectorised step per sample, each O(N): time a prefix and scale to 16384 samples
        part = best_time(lambda: torch_fps_loop(big, args.torch_fps_samples), 1, warmup=0)
        fps["pure_torch_loop_extrapolated"] = part * 16384 / args.torch_fps_samples
    res["fps_16384_of_150k_s"] = fps
    return res


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--points", type=int, default=4096)
    p.add_argument("--channels", type=int, default=0, help="0: xyz, 3: xyz + colour")
    p.add_argument("--models", nargs="*", default=list(MODELS), choices=list(MODELS))
    p.add_argument("--steps", type=int, default=2, help="timed training steps per model (best is kept)")
    p.add_argument("--op-repeats", type=int, default=3)
    p.add_argument("--no-ops", action="store_true", help="skip the op benchmarks")
    p.add_argument("--torch-fps-samples", type=int, default=1024,
                   help="samples the pure-torch FPS loop is timed for (0: skip), scaled to 16384")
    p.add_argument("--profile", action="store_true", help="print a torch.profiler table per model")
    p.add_argument("--profile-rows", type=int, default=25)
    p.add_argument("--return-memory", action="store_true",
                   help="leave glibc's default of unmapping freed large blocks (see models/ops/memory.py)")
    p.add_argument("--out", type=Path, help="also write the results as JSON here")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    retained = False if args.return_memory else retain_freed_memory()
    out = {"threads": args.threads, "retain_freed_memory": retained, "models": [], "ops": {}}
    print(f"{args.threads} threads, freed memory retained: {retained}")
    for name in args.models:
        row = bench_model(name, args)
        out["models"].append(row)
        print(f"{name:10s} {row['scenes_per_s']:6.2f} scenes/s  step {row['step_s']:.2f} s  "
              f"matmul peak {row['matmul_peak_gflops']:.0f} GFLOP/s  "
              f"nominal {row['nominal_gflop_per_scene']:.1f} GFLOP/scene (MFU {100 * row['mfu']:.0f}%)  "
              f"executed {row['executed_gflop_per_scene']:.1f} ({100 * row['executed_utilisation']:.0f}%)")
    if not args.no_ops:
        out["ops"] = bench_ops(args)
        for group, times in out["ops"].items():
            print(group)
            for k, v in times.items():
                print(f"  {k:26s} {'-' if v is None else f'{v * 1e3:9.1f} ms'}")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()

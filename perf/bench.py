"""``make bench``: the suite's speed, memory and utilisation on this machine, against alternatives.

    python -m perf.bench [--quick] [--out results/bench] [--threads 2] [--sections fps ...]
    python -m perf.bench --setup-ocnn     # once: a scratch venv with ocnn, for the sparse-conv row

Writes ``<out>/bench.csv`` and ``<out>/bench.md``. One CSV row per side-by-side comparison
(``benchmark, ours, alternative, ours_value, alternative_value, unit, speedup``, then
``target, met, note``) and one per single figure (``alternative`` empty). ``speedup`` is the
alternative's cost over ours for times and memory, ours over the alternative's for throughputs:
above 1 means ours is better either way. What is measured, all in one run:

- FPS order of 16384 of a 150k-point room (surfaces, as a mesh's vertices): ours
  (``datamodules.sampling.fps_order``) vs open3d's ``farthest_point_down_sample`` vs the
  pure-torch loop (``fps_order_torch``).
- kNN (k = 20, 16 x 4096) and PointNet++ SA1 ball query (512 centres, radii 0.1/0.2/0.4 with
  16/32/128 samples, coordinates x 0.25): ``models.ops`` vs scipy's cKDTree vs brute-force
  torch (one cdist + topk); time and the peak extra RSS of one call.
- Submanifold 3x3x3 conv, 32 -> 32, fwd + bwd, ~30k voxels of two surface rooms: ``models.sparse``
  vs a dense conv3d on the same grids vs ocnn's octree conv on the same voxels (in its own venv).
- Data loading: augmented training scenes per second of ``ScanNetDataModule`` (quick-profile
  settings, main process as in the profile) for point and voxel input, on a synthetic set made
  here, over each model's training consumption (target: at least 3x).
- Training step of each model with the quick profile's model and data settings, in a
  subprocess of its own: scenes/s, peak RSS (VmHWM) and FLOP utilisation
  (``FlopCounterMode`` FLOPs of one step over the step time and the fp32 rate of a large
  ``torch.mm`` measured in that process before and after).
- PointNet++ and DGCNN training steps at the paper profile's inputs (4096 FPS points, batch 16,
  the paper's sampling radii and counts), ResNet14 and the multi-task U-Net at 2 cm voxels of
  full-density scans (batch 16): scenes/s, FLOP utilisation, peak RSS, kernel-map build time.
- ``torch.compile`` (inductor) vs eager training step of each backbone at the quick profile's
  settings, one thread, in a subprocess of its own: median step over distinct batches, the
  first (compiling) call, and the first step's loss in both (same weights, same batch).
- Inference latency of every model at batch 1, one thread, 1024 and 4096 points (median).
- Wall time of ``make table1 PROFILE=quick`` on a fresh clone, install and data included (the
  target: at most 60 min on the 2-core machine): not run here (about an hour); read from
  ``results/bench/table1_quick_wall.txt`` when someone wrote it.

The machine may be shared: every comparison is measured side by side in one run, times are
the best of the repeats (the least disturbed one) except latency (median), and the load
average before and after is recorded. Compare ratios within a run, not numbers across runs.
"""
from __future__ import annotations

import argparse
import csv
import ctypes
import datetime as dt
import gc
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from perf.common import best_time, matmul_peak, room_cloud, surface_room
from perf.points import brute_ball, brute_knn, kdtree_ball, kdtree_knn

COLUMNS = ["benchmark", "ours", "alternative", "ours_value", "alternative_value", "unit", "speedup",
           "target", "met", "note"]
SECTIONS = ("fps", "neighbours", "conv", "models", "compile", "precision", "paper-inputs", "table1")
TABLE1_WALL = Path("results/bench/table1_quick_wall.txt")
TABLE1_TARGET_MIN = 60  # minutes: make table1 PROFILE=quick on a fresh clone, install and data included
PROFILE = "quick"

# The Table 1 networks as the quick profile trains them (colour input, the paper's best rows).
MODELS = {
    "PointNet": "model/pointnet_color.yaml",
    "DGCNN": "model/dgcnn_color.yaml",
    "PointNet++": "model/pointnet2_color.yaml",
    "PointNeXt-S": "model/pointnext_color.yaml",
    "ResNet14": "model/resnet14_color.yaml",
    "multi-task": "model/multitask_color.yaml",
}
# The point networks at the paper's inputs (4096 FPS points, batch 16, the paper profile's
# sampling): the "point networks" issue's throughput and utilisation figures.
PAPER_INPUT_MODELS = ("PointNet++", "DGCNN")
# The sparse nets at the paper's 2 cm voxels on full-density scans (batch 16).
PAPER_VOXEL_MODELS = ("ResNet14", "multi-task")
# The multi-task U-Net is left out of the compile rows: its sparse convolutions change shape with
# every batch as ResNet14's do (whose first compiled call takes minutes), at 4x its step.
COMPILE_MODELS = ("PointNet", "DGCNN", "PointNet++", "PointNeXt-S", "ResNet14")
# The sparse nets' convs multiply in bfloat16 and sum in float32 under autocast (models/sparse/functional.py).
PRECISION_MODELS = (*COMPILE_MODELS, "multi-task")
MIN_MFU = {"PointNet": 0.20, "DGCNN": 0.20, "PointNet++": 0.20, "PointNeXt-S": 0.20, "ResNet14": 0.10,
           "multi-task": 0.10}
LATENCY_TARGET_MS = {("PointNet++", 1024): 30.0}
MAX_RSS_GIB = 4.0
MIN_LOADING_RATIO = 3.0


@dataclass(frozen=True)
class Sizes:
    fps_points: int = 150_000
    fps_k: int = 16384
    fps_repeats: int = 3
    knn_clouds: int = 16
    knn_points: int = 4096
    knn_k: int = 20
    ball_centres: int = 512
    op_repeats: int = 3
    conv_points: int = 100_000  # per room; ~33k voxels of 9 cm over both
    conv_voxel: float = 0.09
    conv_repeats: int = 5
    data_scans: int = 48
    data_scale: float | None = None  # points per scan relative to ScanNet; None: the profile's
    loader_epochs: int = 2
    train_batch: int | None = None  # None: the profile's
    train_steps: int = 5
    step_budget_s: float = 15.0  # no further timed step once this is spent (one at least)
    latency_points: tuple[int, ...] = (1024, 4096)
    latency_runs: int = 10
    mm_n: int = 2048
    data_overrides: tuple[tuple[str, object], ...] = ()  # over the profile's data settings
    paper_scans: int = 28  # the train part holds one batch of 16
    paper_scale: float = 0.25  # ~17k points per scan: 4096 FPS points in every one
    paper_overrides: tuple[tuple[str, object], ...] = (("num_workers", 0),)  # one process: its RSS is the model's
    paper_voxel_scale: float = 1.0  # the voxel nets at 2 cm see ScanNet's full density (~60k voxels a scene)
    paper_voxel_timeout_s: float = 2400.0  # the multi-task U-Net: ~5 min a batch of 16 here, twice (FLOPs, time)


FULL = Sizes()
QUICK = Sizes(fps_points=20_000, fps_k=2048, fps_repeats=1, knn_clouds=2, knn_points=1024, ball_centres=128,
              op_repeats=1, conv_points=8000, conv_voxel=0.2, conv_repeats=1, data_scans=12, data_scale=0.05,
              loader_epochs=1, train_batch=2, train_steps=1, latency_points=(256,), latency_runs=2, mm_n=512,
              data_overrides=(("num_points", 256), ("voxel_size", 0.2)), paper_scans=4, paper_scale=0.05,
              paper_overrides=(("num_workers", 0), ("num_points", 1024), ("batch_size", 2)),
              paper_voxel_scale=0.05, paper_voxel_timeout_s=900.0)


# --- rows ----------------------------------------------------------------------------------------
@dataclass
class Row:
    benchmark: str
    ours: str
    ours_value: float | None
    unit: str
    alternative: str = ""
    alternative_value: float | None = None
    higher_is_better: bool = False  # throughputs; times and memory: lower is better
    target: str = ""
    met: bool | None = None
    note: str = ""

    @property
    def speedup(self) -> float | None:
        a, b = self.ours_value, self.alternative_value
        if a is None or b is None or a <= 0 or b <= 0:
            return None
        return a / b if self.higher_is_better else b / a


def compare(benchmark: str, ours: str, ours_value: float | None, alternative: str, alternative_value: float | None,
            unit: str, *, higher_is_better: bool = False, min_speedup: float | None = None, note: str = "") -> Row:
    row = Row(benchmark, ours, ours_value, unit, alternative, alternative_value, higher_is_better, note=note)
    if min_speedup is not None:
        row.target = f"speedup >= {min_speedup:g}"
        row.met = None if row.speedup is None else row.speedup >= min_speedup
    return row


def single(benchmark: str, ours: str, value: float | None, unit: str, *, below: float | None = None,
           at_least: float | None = None, note: str = "") -> Row:
    row = Row(benchmark, ours, value, unit, note=note)
    if below is not None:
        row.target, row.met = f"< {below:g} {unit}", None if value is None else value < below
    elif at_least is not None:
        row.target, row.met = f">= {at_least:g} {unit}", None if value is None else value >= at_least
    return row


def _fmt(v: float | None) -> str:
    return "" if v is None else f"{v:.4g}"


def row_values(r: Row) -> dict[str, str]:
    return {"benchmark": r.benchmark, "ours": r.ours, "alternative": r.alternative, "ours_value": _fmt(r.ours_value),
            "alternative_value": _fmt(r.alternative_value), "unit": r.unit, "speedup": _fmt(r.speedup),
            "target": r.target, "met": "" if r.met is None else ("yes" if r.met else "no"), "note": r.note}


# --- memory --------------------------------------------------------------------------------------
def _status_kib(key: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1])
    raise KeyError(key)


def _malloc_trim() -> None:
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass


def peak_extra_mib(fn: Callable[[], object]) -> float | None:
    """Peak RSS above the current one during one call of ``fn`` (MiB), or None off Linux.

    Freed heap pages are handed back first and the kernel's high-water mark is reset
    (``clear_refs`` 5), so what ``fn`` touches shows up whatever ran before it; RSS sees numpy,
    scipy and torch allocations alike, which torch's own memory profiler would not.
    """
    gc.collect()
    _malloc_trim()
    try:
        base = _status_kib("VmRSS")
        Path("/proc/self/clear_refs").write_text("5")
    except (OSError, KeyError):
        return None
    out = fn()
    peak = _status_kib("VmHWM")
    del out
    return max(peak - base, 0) / 1024


# --- ops -----------------------------------------------------------------------------------------
def bench_fps(s: Sizes) -> list[Row]:
    from datamodules import sampling
    from datamodules.sampling import fps_order, fps_order_torch

    ours_name = "fps_order (" + ("pure-torch fallback" if sampling._quickfps is None else "torch_quickfps") + ")"
    xyz = surface_room(np.random.default_rng(0), s.fps_points)
    what = f"FPS order, {s.fps_k} of {s.fps_points // 1000}k points"
    ours = best_time(lambda: fps_order(xyz, s.fps_k), s.fps_repeats)
    rows = []
    try:
        import open3d as o3d

        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz.astype(np.float64)))
        o3d_s = best_time(lambda: pcd.farthest_point_down_sample(s.fps_k), 1, warmup=0)
        rows.append(compare(what, ours_name, ours, f"open3d {o3d.__version__} "
                            "farthest_point_down_sample", o3d_s, "s", min_speedup=10))
    except ImportError:
        rows.append(Row(what, ours_name, ours, "s", "open3d", None, target="speedup >= 10",
                        note="not measured: open3d not installed"))
    loop = best_time(lambda: fps_order_torch(xyz, s.fps_k), 1, warmup=0)
    rows.append(compare(what, ours_name, ours, "fps_order_torch (pure-torch loop)", loop, "s"))
    return rows


def bench_neighbours(s: Sizes) -> list[Row]:
    from models.ops import farthest_point_sample, gather, knn
    from models.ops.neighbours import multi_scale_ball_query

    rows = []
    x = room_cloud(s.knn_clouds, s.knn_points)
    xn = x.double().numpy()
    k = s.knn_k
    what = f"kNN k={k}, {s.knn_clouds} x {s.knn_points}"
    fns = {"ours": lambda: knn(x, k), "scipy": lambda: kdtree_knn(xn, k), "brute": lambda: brute_knn(x, k)}
    rows += _neighbour_rows(what, fns, dict.fromkeys(fns, s.op_repeats), "models.ops.knn (auto)")

    xs = x * 0.25  # PointNet++ works in coordinates x 0.25 (the authors' code)
    centres = gather(xs, farthest_point_sample(xs, s.ball_centres))
    radii, ns = (0.1, 0.2, 0.4), (16, 32, 128)
    cn, xsn = centres.double().numpy(), xs.double().numpy()
    what = f"ball query SA1, {s.knn_clouds} x {s.ball_centres} of {s.knn_points}, radii 0.1/0.2/0.4"
    fns = {"ours": lambda: multi_scale_ball_query(centres, xs, radii, ns),
           "scipy": lambda: [kdtree_ball(cn, xsn, r, n) for r, n in zip(radii, ns)],
           "brute": lambda: [brute_ball(centres, xs, r, n) for r, n in zip(radii, ns)]}
    # scipy's ball query is a Python loop over the centres: one repeat is plenty
    repeats = {"ours": s.op_repeats, "scipy": 1, "brute": s.op_repeats}
    rows += _neighbour_rows(what, fns, repeats, "models.ops multi_scale_ball_query")
    rows += bench_edge(s)
    return rows


def bench_edge(s: Sizes) -> list[Row]:
    """DGCNN's per-layer neighbour sum and max, forward + backward, at its four EdgeConv widths."""
    from models.dgcnn import EDGE_WIDTHS
    from models.ops import gather, knn
    from models.ops.edge import neighbour_sum_max

    b, n, k = s.knn_clouds, 512, s.knn_k  # 512-point scenes, as the quick profile trains DGCNN
    _, idx = knn(room_cloud(b, n), k)
    layers = [torch.randn(b, n, c, requires_grad=True) for c in EDGE_WIDTHS]
    grads = [(torch.randn(b, n, c), torch.randn(b, n, c)) for c in EDGE_WIDTHS]

    def run(reduce) -> None:
        for p, (g_sum, g_max) in zip(layers, grads):
            total, top = reduce(p)
            torch.autograd.backward([total, top], [g_sum, g_max])

    def literal(p):  # the per-edge tensor under autograd, as the literal EdgeConv builds it
        nbr = gather(p, idx)
        return nbr.sum(2), nbr.amax(2)

    fns = {"ours": lambda: run(lambda p: neighbour_sum_max(p, idx)), "literal": lambda: run(literal)}
    secs = {name: best_time(fn, s.op_repeats) for name, fn in fns.items()}
    mem = {name: peak_extra_mib(fn) for name, fn in fns.items()}
    what = f"EdgeConv neighbour sum + max fwd+bwd, {b} x {n} points, k={k}, C={'/'.join(map(str, EDGE_WIDTHS))}"
    ours, alt = "models.ops.edge neighbour_sum_max", "gather + sum + amax under autograd"
    return [compare(what, ours, secs["ours"], alt, secs["literal"], "s"),
            compare(f"{what}: peak extra RSS", ours, mem["ours"], alt, mem["literal"], "MiB")]


def _neighbour_rows(what: str, fns: dict, repeats: dict[str, int], ours_name: str) -> list[Row]:
    import scipy

    secs = {name: best_time(fn, repeats[name]) for name, fn in fns.items()}
    mem = {name: peak_extra_mib(fn) for name, fn in fns.items()}
    scipy_name, brute_name = f"scipy {scipy.__version__} cKDTree", "brute-force torch (cdist + topk)"
    return [compare(what, ours_name, secs["ours"], scipy_name, secs["scipy"], "s", min_speedup=1),
            compare(what, ours_name, secs["ours"], brute_name, secs["brute"], "s"),
            compare(f"{what}: peak extra RSS", ours_name, mem["ours"], scipy_name, mem["scipy"], "MiB"),
            compare(f"{what}: peak extra RSS", ours_name, mem["ours"], brute_name, mem["brute"], "MiB")]


def bench_conv(s: Sizes, threads: int) -> list[Row]:
    from perf.sparse import OcnnUnavailable, bench_ocnn
    from perf.sparse import bench_conv as conv_times

    c = conv_times(s.conv_voxel, s.conv_repeats, dense=True, points=s.conv_points)
    secs = c["secs"]
    what = f"submanifold conv 3x3x3 32->32 fwd+bwd, {c['voxels']} voxels"
    ours = "models.sparse SubmanifoldConv3d"
    cpu = f"CPU s per thread: ours {secs['sparse'][1]:.3g}"
    rows = [compare(what, ours, secs["sparse"][0], f"dense conv3d on the {'x'.join(map(str, c['grid']))} grids",
                    secs["dense"][0], "s", note=f"{cpu}, dense {secs['dense'][1]:.3g}"),
            single(f"{what}: kernel map build (once per stride)", ours, secs["map"][0], "s")]
    try:
        o = bench_ocnn(c["coords"], s.conv_repeats, threads)
        method, (wall, ocpu) = min(o["secs"].items(), key=lambda kv: kv[1][0])
        rows.append(compare(what, ours, secs["sparse"][0], f"ocnn {o['version']} OctreeConv ({method})", wall, "s",
                            min_speedup=2, note=f"{cpu}, ocnn {ocpu:.3g}; {o['voxels']} octree nodes at depth "
                                                f"{o['depth']}, neighbours built beforehand as our kernel map; "
                                                "its own venv and process"))
    except OcnnUnavailable as e:
        rows.append(Row(what, ours, secs["sparse"][0], "s", "ocnn", None, target="speedup >= 2",
                        note=f"not measured: {e}"))
    return rows


# --- configs and data ----------------------------------------------------------------------------
def model_config(name: str, profile: str = PROFILE) -> dict:
    """The merged config a ``scenebench run`` of this model in ``profile`` trains with."""
    from benchmark.store.config import resolve

    return resolve(profile, [MODELS[name]])


def bench_config(name: str, s: Sizes, profile: str = PROFILE) -> dict:
    cfg = model_config(name, profile)
    overrides = s.data_overrides if profile == PROFILE else s.paper_overrides
    cfg["data"] = {**cfg["data"], **dict(overrides)}
    return cfg


def datamodule(cfg: dict, data_root: Path, batch_size: int | None):
    from datamodules.datamodule import ScanNetDataModule

    data = {**cfg["data"], "data_root": str(data_root), "prepare_workers": 1}
    if batch_size:
        data["batch_size"] = batch_size
    dm = ScanNetDataModule(**data)
    dm.setup()
    return dm


def data_scale(s: Sizes) -> float:
    from benchmark.store.config import profile_settings

    return s.data_scale or float((profile_settings(PROFILE).get("synth") or {}).get("scale", 1.0))


def make_dataset(root: Path, s: Sizes, scans: int | None = None, scale: float | None = None) -> Path:
    from datamodules.prepare import prepare
    from datamodules.synthetic import generate

    generate(root, scans or s.data_scans, seed=0, scale=scale or data_scale(s), workers=1)
    report = prepare(root / "scans", root / "cache", workers=1, progress=False)
    if report.failed:
        raise RuntimeError(f"prepare failed: {report.summary()}")
    return root


def loading_rate(cfg: dict, data_root: Path, s: Sizes) -> tuple[float, float]:
    """(augmented training scenes per second, mean points per scene) of the train loader."""
    dm = datamodule(cfg, data_root, s.train_batch)
    loader = dm.train_dataloader()  # builds the dataset: what a fit pays once, not per scene
    scenes, points = 0, 0
    t = time.perf_counter()
    for epoch in range(s.loader_epochs):
        loader.sampler.set_epoch(epoch)
        for batch in loader:
            scenes += batch.batch_size
            points += len(batch.xyz)
    return scenes / (time.perf_counter() - t), points / scenes


# --- one model, in its own process ---------------------------------------------------------------
def _count_flops(model, batch, sparse: bool) -> int:
    """FLOPs of one training forward + backward (the gradients are left in place)."""
    from torch.utils.flop_counter import FlopCounterMode

    from models.sparse.functional import per_offset_only

    # Sparse nets: count products of existing voxel pairs only (the im2col stem multiplies zeros).
    with per_offset_only() if sparse else nullcontext(), FlopCounterMode(display=False) as counter:
        model.training_step(batch, 0).backward()
    return counter.get_total_flops()


def kernel_map_seconds(model, batch) -> float:
    """Seconds a forward spends building its sites and kernel maps (``CoordinateManager``'s kernel
    maps, down-sampling, parent, child and neighbour tables; nested calls counted once)."""
    from models.sparse.coords import CoordinateManager

    names = ("kernel_map", "downsample", "parents", "children", "neighbours", "slots")
    originals = {n: getattr(CoordinateManager, n) for n in names}
    spent, depth = [0.0], [0]

    def timed(fn):
        def wrapper(self, *args, **kwargs):
            depth[0] += 1
            t = time.perf_counter()
            try:
                return fn(self, *args, **kwargs)
            finally:
                depth[0] -= 1
                if depth[0] == 0:
                    spent[0] += time.perf_counter() - t
        return wrapper

    for n, fn in originals.items():
        setattr(CoordinateManager, n, timed(fn))
    try:
        with torch.no_grad():
            model.scene_logits(batch)  # a new CoordinateManager: every map is built once
    finally:
        for n, fn in originals.items():
            setattr(CoordinateManager, n, fn)
    return spent[0]


def _first_scenes(batch, k: int):
    """The first ``k`` scenes of a batch as a batch of their own."""
    from datamodules.batch import SceneBatch

    end = int(batch.offsets[k])
    return SceneBatch(batch.xyz[:end], batch.feats[:end], batch.offsets[: k + 1], batch.label[:k], batch.sem[:end],
                      batch.scene_id[:k], batch.voxel_size)


def _latency_input(data_root: Path, cfg: dict, n: int) -> dict:
    """The largest cached scene's first ``n`` FPS points as one evaluation sample (voxelised for
    sparse nets), built by the preprocessing that training and ``classify`` use."""
    from datamodules.prepare import load_cached
    from datamodules.preprocess import evaluation_rng, network_input, select_points

    scenes = [load_cached(p) for p in sorted((data_root / "cache").glob("*.npz"))]
    d = max(scenes, key=lambda d: len(d["fps"]))
    data = cfg["data"]
    sid = str(d["scene_id"])
    rng = evaluation_rng(0, sid)
    scene = select_points({k: d[k] for k in ("xyz", "rgb", "sem", "scene_type", "fps")}, n, rng)
    voxels = data.get("input") == "voxels"
    return network_input(scene, sid, voxel_size=float(data["voxel_size"]) if voxels else None,
                         use_color=bool(data.get("use_color")), rng=rng)


def model_worker(name: str, data_root: Path, s: Sizes, threads: int, profile: str = PROFILE) -> dict:
    """Training step, FLOPs and peak RSS at ``threads`` threads, then (quick profile) latency at one thread."""
    from benchmark.train.checkpoints import instantiate as _instantiate
    from datamodules.batch import collate
    from models.optim import make_optimizer

    torch.set_num_threads(threads)
    cfg = bench_config(name, s, profile)
    dm = datamodule(cfg, data_root, s.train_batch if profile == PROFILE else None)
    batch = next(iter(dm.train_dataloader()))
    torch.manual_seed(0)
    model = _instantiate(cfg["model"]).train()
    params = [p for p in model.parameters() if p.requires_grad]
    opt = make_optimizer("adam", params, lr=float(model.hparams.get("lr", 1e-3)))  # as configure_optimizers
    sparse = cfg["data"].get("input") == "voxels"
    warnings.filterwarnings("ignore", message=r".*self\.log\(\)")  # no Trainer here: logging is a no-op

    def train_step():
        opt.zero_grad(set_to_none=True)
        model.training_step(batch, 0).backward()
        opt.step()

    peak_before = matmul_peak(s.mm_n, 3)
    # The counted step is also the warm-up (allocator, lazy init); its Adam step allocates the state.
    executed = _count_flops(model, batch, sparse)
    opt.step()
    times: list[float] = []
    start = time.perf_counter()
    while len(times) < s.train_steps and (not times or time.perf_counter() - start < s.step_budget_s):
        t = time.perf_counter()
        train_step()
        times.append(time.perf_counter() - t)
    step_s = min(times)  # the least disturbed step
    peak = (peak_before + matmul_peak(s.mm_n, 3)) / 2
    nominal = executed
    backbone = cfg["model"]["init_args"].get("backbone")
    if backbone and backbone["class_path"].endswith(("PointNet2", "DGCNN")):
        # Model FLOPs of the architecture as written (PaLM's MFU), not of its factorised shortcut.
        # Every scene of a point batch costs the same: two scenes (BatchNorm needs two) suffice.
        from benchmark.store.config import merge

        literal_cfg = merge(cfg["model"], {"init_args": {"backbone": {"init_args": {"factorized": False}}}})
        literal = _instantiate(literal_cfg).train()
        literal.load_state_dict(model.state_dict())
        k = min(2, batch.batch_size)
        nominal = _count_flops(literal, _first_scenes(batch, k), sparse) * batch.batch_size / k
        del literal
    # VmHWM, not ru_maxrss: Linux carries ru_maxrss over from the parent across fork + exec.
    rss_gib = _status_kib("VmHWM") / 2**20
    kmap_s = kernel_map_seconds(model, batch) if sparse else None

    torch.set_num_threads(1)
    model.eval()
    latency = {}
    with torch.inference_mode():
        for n in s.latency_points if profile == PROFILE else ():
            one = collate([_latency_input(data_root, cfg, n)])
            model.scene_logits(one)  # warm-up
            runs = []
            for _ in range(s.latency_runs):
                t = time.perf_counter()
                model.scene_logits(one)
                runs.append(time.perf_counter() - t)
            latency[str(n)] = {"ms": float(np.median(runs)) * 1e3, "inputs": len(one.xyz)}
    b = batch.batch_size
    return {"model": name, "batch": b, "inputs_per_scene": len(batch.xyz) / b, "step_s": step_s,
            "scenes_per_s": b / step_s, "timed_steps": len(times), "executed_gflop_per_scene": executed / b / 1e9,
            "nominal_gflop_per_scene": nominal / b / 1e9, "matmul_gflops": peak / 1e9,
            "mfu": nominal / step_s / peak, "executed_utilisation": executed / step_s / peak,
            "rss_gib": rss_gib, "latency": latency, "params_m": sum(p.numel() for p in model.parameters()) / 1e6,
            "input": cfg["data"].get("input", "points"), "voxel_size": cfg["data"].get("voxel_size"),
            "num_points": cfg["data"].get("num_points"), "kernel_map_s": kmap_s}


def variant_worker(name: str, data_root: Path, s: Sizes, threads: int, variant: str) -> dict:
    """Training steps of one model (quick profile) in float32 eager mode and as ``variant``
    (``compile``: ``torch.compile``; ``bf16-mixed``: the forward under bfloat16 autocast), same
    weights and batches."""
    from benchmark.store.config import merge
    from benchmark.train.checkpoints import instantiate as _instantiate
    from models.compile import compile_in_place
    from models.optim import make_optimizer

    torch.set_num_threads(threads)
    warnings.filterwarnings("ignore")
    cfg = bench_config(name, s)
    loader = datamodule(cfg, data_root, s.train_batch).train_dataloader()
    batches, epoch = [], 0  # distinct batches (voxel counts differ), over as many epochs as it takes
    while len(batches) <= s.train_steps:
        loader.sampler.set_epoch(epoch)
        batches += list(loader)[: s.train_steps + 1 - len(batches)]
        epoch += 1

    def build(precision: str):
        return _instantiate(merge(cfg["model"], {"init_args": {"precision": precision}})).train()

    torch.manual_seed(0)
    eager = build("32")
    state = {k: v.clone() for k, v in eager.state_dict().items()}

    def steps(model) -> tuple[float, float, float]:
        opt = make_optimizer("adam", [p for p in model.parameters() if p.requires_grad], lr=1e-3)
        torch.manual_seed(1)  # the same dropout masks in both
        times, first_loss = [], None
        for b in batches:
            t = time.perf_counter()
            opt.zero_grad(set_to_none=True)
            loss = model.training_step(b, 0)
            loss.backward()
            opt.step()
            times.append(time.perf_counter() - t)
            first_loss = float(loss) if first_loss is None else first_loss
        return times[0], float(np.median(times[1:])), first_loss

    _, eager_s, eager_loss = steps(eager)
    other = build("bf16-mixed" if variant == "bf16-mixed" else "32")
    other.load_state_dict(state)
    if variant == "compile":
        compile_in_place(other.backbone)
    first_s, other_s, other_loss = steps(other)
    return {"model": name, "eager_s": eager_s, "variant_s": other_s, "first_call_s": first_s,
            "loss_diff": abs(other_loss - eager_loss), "steps": len(batches) - 1, "batch": batches[0].batch_size}


def _variant_rows(s: Sizes, threads: int, log: Callable[[str], None], names: list[str], variant: str,
                  row: Callable[[str, dict], Row]) -> tuple[list[Row], bool]:
    title = {"compile": "torch.compile vs eager", "bf16-mixed": "bf16-mixed vs float32"}[variant]
    rows: list[Row] = []
    ok = True
    with tempfile.TemporaryDirectory(prefix=f"bench_{variant}_") as tmp:
        data_root = make_dataset(Path(tmp), s)
        for name in names:
            try:
                r = run_model(name, data_root, s is QUICK, threads, timeout=1200, variant=variant)
            except (RuntimeError, subprocess.TimeoutExpired) as e:
                ok = False
                log(f"{name} {variant}: FAILED {e}")
                rows.append(Row(f"training step {name}, {title}", variant, None, "s", note=f"not measured: {e}"))
                continue
            log(f"{name}: float32 eager {r['eager_s']:.3f} s, {variant} {r['variant_s']:.3f} s a step")
            rows.append(row(name, r))
    return rows, ok


def bench_compile(s: Sizes, threads: int, log: Callable[[str], None], names: list[str]) -> tuple[list[Row], bool]:
    def row(name: str, r: dict) -> Row:
        gain = r["eager_s"] - r["variant_s"]
        pays = (f"pays for its compilation after {r['first_call_s'] / gain:.0f} steps" if gain > 0
                else "never pays for its compilation")
        return compare(f"training step {name}, torch.compile vs eager (batch {r['batch']})",
                       "torch.compile (inductor)", r["variant_s"], "eager", r["eager_s"], "s",
                       note=f"median of {r['steps']} steps, {threads} thread(s); first compiled call "
                            f"{r['first_call_s']:.0f} s, {pays}; first-step loss differs by {r['loss_diff']:.1e}")

    return _variant_rows(s, threads, log, [n for n in names if n in COMPILE_MODELS], "compile", row)


def bench_precision(s: Sizes, threads: int, log: Callable[[str], None], names: list[str]) -> tuple[list[Row], bool]:
    """bf16-mixed vs float32 training steps: where it wins, the quick profile sets it (profile/quick/)."""
    from models.ops.precision import native_bf16

    if not native_bf16("cpu"):
        return [Row("training step, bf16-mixed vs float32", "bf16-mixed", None, "s",
                    note="not measured: this CPU has no native bfloat16 (AVX512-BF16 or AMX)")], True

    def row(name: str, r: dict) -> Row:
        return compare(f"training step {name}, bf16-mixed vs float32 (batch {r['batch']})", "bf16-mixed",
                       r["variant_s"], "float32", r["eager_s"], "s",
                       note=f"median of {r['steps']} steps, {threads} thread(s); first-step loss differs by "
                            f"{r['loss_diff']:.1e}")

    return _variant_rows(s, threads, log, [n for n in names if n in PRECISION_MODELS], "bf16-mixed", row)


def run_model(name: str, data_root: Path, quick: bool, threads: int, timeout: float = 900,
              profile: str = PROFILE, variant: str | None = None) -> dict:
    """:func:`model_worker` (``variant``: :func:`variant_worker`) in a fresh interpreter, so that
    its RSS high-water mark is this model's alone."""
    with tempfile.NamedTemporaryFile(suffix=".json") as f:
        cmd = [sys.executable, "-m", "perf.bench", "--worker", name, "--data-root", str(data_root),
               "--threads", str(threads), "--worker-out", f.name, "--worker-profile", profile] + \
              (["--quick"] if quick else []) + (["--worker-variant", variant] if variant else [])
        env = dict(os.environ, OMP_NUM_THREADS=str(threads))
        t = time.perf_counter()
        proc = subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=timeout, env=env)
        if proc.returncode != 0:
            last = (proc.stderr.strip().splitlines() or ["no output"])[-1]
            raise RuntimeError(f"{name} worker failed ({proc.returncode}): {last}")
        return {**json.loads(Path(f.name).read_text()), "worker_s": time.perf_counter() - t}


def _step_note(r: dict, threads: int) -> str:
    return f"best of {r['timed_steps']} steps: {r['step_s']:.3g} s, {threads} threads"


def _mfu_note(r: dict) -> str:
    return (f"{r['nominal_gflop_per_scene']:.3g} GFLOP/scene model FLOPs ({r['executed_gflop_per_scene']:.3g} "
            f"executed: {100 * r['executed_utilisation']:.1f}%) over torch.mm {r['matmul_gflops']:.0f} GFLOP/s")


def bench_models(s: Sizes, quick: bool, threads: int, log: Callable[[str], None], names: list[str],
                 jobs: int = 1) -> tuple[list[Row], bool]:
    rows: list[Row] = []
    ok = True
    with tempfile.TemporaryDirectory(prefix="bench_data_") as tmp:
        t = time.perf_counter()
        data_root = make_dataset(Path(tmp), s)
        log(f"synthetic set: {s.data_scans} scans at scale {data_scale(s)} in {time.perf_counter() - t:.1f} s")
        loading = {}
        for inp, name in (("points", "PointNet"), ("voxels", "ResNet14")):
            loading[inp] = loading_rate(bench_config(name, s), data_root, s)
            log(f"loader {inp}: {loading[inp][0]:.1f} scenes/s ({loading[inp][1]:.0f} inputs per scene)")
        results = {}
        # jobs > 1 runs models side by side: only for --quick, where times do not matter
        with ThreadPoolExecutor(max_workers=jobs) as pool:
            futures = {name: pool.submit(run_model, name, data_root, quick, threads) for name in names}
            for name, fut in futures.items():
                try:
                    r = results[name] = fut.result()
                    log(f"{name}: {r['scenes_per_s']:.2f} scenes/s, MFU {r['mfu']:.1%}, RSS {r['rss_gib']:.2f} GiB "
                        f"({r['worker_s']:.0f} s)")
                except (RuntimeError, subprocess.TimeoutExpired) as e:
                    ok = False
                    log(f"{name}: FAILED {e}")
                    rows.append(Row(f"training step {name}", name, None, "scenes/s", note=f"not measured: {e}"))
    for name, r in results.items():
        inp = r["input"]
        per = "voxels" if inp == "voxels" else "points"
        where = f"batch {r['batch']}, {r['inputs_per_scene']:.0f} {per}/scene"
        rows.append(single(f"training step {name} ({where})", name, r["scenes_per_s"], "scenes/s",
                           note=f"{_step_note(r, threads)}, {r['params_m']:.2f} M parameters"))
        rows.append(single(f"training FLOP utilisation {name}", name, 100 * r["mfu"], "%",
                           at_least=100 * MIN_MFU[name],
                           note=_mfu_note(r)))
        rows.append(single(f"peak RSS training {name}", name, r["rss_gib"], "GiB", below=MAX_RSS_GIB,
                           note="VmHWM of a process with the data module, model, Adam and its steps "
                                "(no Trainer, no MLflow)"))
        if r.get("kernel_map_s") is not None:
            rows.append(_kernel_map_row(name, r, where))
        lrate, linputs = loading[inp]
        rows.append(compare(f"data loading vs training consumption, {name}",
                            f"ScanNetDataModule {inp} (augmented, {linputs:.0f} {per}/scene)", lrate,
                            f"{name} training step", r["scenes_per_s"], "scenes/s", higher_is_better=True,
                            min_speedup=MIN_LOADING_RATIO))
    for name, r in results.items():
        for n, lat in r["latency"].items():
            target = LATENCY_TARGET_MS.get((name, int(n)))
            unit_note = (f"{lat['inputs']} voxels of {100 * r['voxel_size']:g} cm" if r["input"] == "voxels"
                         else f"{lat['inputs']} points")
            rows.append(single(f"inference latency {name}, {n} points", name, lat["ms"], "ms", below=target,
                               note=f"batch 1, 1 thread, eval, median of {s.latency_runs}; {unit_note}"))
    return rows, ok


def _kernel_map_row(name: str, r: dict, where: str) -> Row:
    return single(f"kernel map build {name} ({where})", name, r["kernel_map_s"], "s",
                  note=f"sites, kernel maps and down-sampling tables of one batch in a forward; the training step "
                       f"builds them once: {100 * r['kernel_map_s'] / r['step_s']:.0f}% of its {r['step_s']:.3g} s")


def bench_paper_inputs(s: Sizes, quick: bool, threads: int, log: Callable[[str], None]) -> tuple[list[Row], bool]:
    """Training steps at the paper profile's inputs, batch 16: PointNet++ and DGCNN on 4096 FPS
    points, ResNet14 and the multi-task U-Net on 2 cm voxels of full-density scans."""
    rows: list[Row] = []
    ok = True
    with tempfile.TemporaryDirectory(prefix="bench_paper_") as tmp:
        points_root = make_dataset(Path(tmp) / "points", s, s.paper_scans, s.paper_scale)
        voxels_root = make_dataset(Path(tmp) / "voxels", s, s.paper_scans, s.paper_voxel_scale)
        for name in PAPER_INPUT_MODELS + PAPER_VOXEL_MODELS:
            voxels = name in PAPER_VOXEL_MODELS
            try:
                r = run_model(name, voxels_root if voxels else points_root, quick, threads, profile="paper",
                              timeout=s.paper_voxel_timeout_s if voxels else 900)
            except (RuntimeError, subprocess.TimeoutExpired) as e:
                ok = False
                log(f"{name} (paper inputs): FAILED {e}")
                rows.append(Row(f"training step {name}, paper inputs", name, None, "scenes/s",
                                note=f"not measured: {e}"))
                continue
            log(f"{name} (paper inputs): {r['scenes_per_s']:.2f} scenes/s, MFU {r['mfu']:.1%}, "
                f"RSS {r['rss_gib']:.2f} GiB ({r['worker_s']:.0f} s)")
            if voxels:
                where = (f"paper inputs: batch {r['batch']}, {r['inputs_per_scene']:.0f} voxels/scene of "
                         f"{100 * r['voxel_size']:g} cm")
                how = f"full-density scans (scale {s.paper_voxel_scale:g}), every point voxelised"
            else:
                where = f"paper inputs: batch {r['batch']}, {r['inputs_per_scene']:.0f} points/scene"
                how = f"{r['num_points']} FPS points before the augmentation's dropout, the paper profile's sampling"
            rows.append(single(f"training step {name}, {where}", name, r["scenes_per_s"], "scenes/s",
                               note=f"{_step_note(r, threads)}; {how}"))
            rows.append(single(f"training FLOP utilisation {name}, paper inputs", name, 100 * r["mfu"], "%",
                               at_least=100 * MIN_MFU[name],
                               note=_mfu_note(r)))
            rows.append(single(f"peak RSS training {name}, paper inputs", name, r["rss_gib"], "GiB",
                               note="VmHWM of the worker process (no Trainer, no MLflow)"))
            if voxels:
                rows.append(_kernel_map_row(name, r, where))
    return rows, ok


# --- make table1 ---------------------------------------------------------------------------------
def parse_wall_time(text: str) -> float:
    """Seconds from ``2712``, ``2712 s``, ``45.2 min``, ``0.75 h``, ``45:12``, ``1:02:03`` or
    bash's ``real 45m12.3s``; raises ValueError otherwise."""
    m = re.search(r"(\d+)m([\d.]+)s", text)
    if m:
        return int(m.group(1)) * 60 + float(m.group(2))
    m = re.search(r"\b(\d+(?::\d{1,2}){1,2}(?:\.\d+)?)\b", text)
    if m:
        secs = 0.0
        for part in m.group(1).split(":"):
            secs = secs * 60 + float(part)
        return secs
    m = re.search(r"(\d+(?:\.\d+)?)\s*(s|sec|seconds?|m|min|minutes?|h|hours?)?\b", text)
    if not m:
        raise ValueError(f"no wall time in {text!r}")
    scale = {"m": 60, "h": 3600}.get((m.group(2) or "s")[0], 1)
    return float(m.group(1)) * scale


def table1_row(path: Path) -> Row:
    what, ours = "wall time of make table1 PROFILE=quick (fresh clone: install and data included)", "make table1"
    if not path.is_file():
        return Row(what, ours, None, "min", target=f"< {TABLE1_TARGET_MIN} min", note=f"not measured ({path} absent)")
    try:
        minutes = parse_wall_time(path.read_text()) / 60
    except ValueError as e:
        return Row(what, ours, None, "min", target=f"< {TABLE1_TARGET_MIN} min", note=f"not measured ({e})")
    return single(what, ours, minutes, "min", below=TABLE1_TARGET_MIN, note=f"read from {path}")


# --- machine and output --------------------------------------------------------------------------
def machine(threads: int) -> dict[str, str]:
    cpu = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {"CPU": cpu, "cores": f"{os.cpu_count()} ({usable} usable)", "torch": torch.__version__,
            "threads": f"{threads} (training and ops; inference latency: 1)", "python": platform.python_version(),
            "date": dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")}


METHOD_NOTES = """\
- Peak extra RSS: the kernel's RSS high-water mark during one call, reset just before it
  (`/proc/self/clear_refs`), minus the RSS then; freed heap pages are returned first (`malloc_trim`).
- Training: one step of the model's LightningModule (`training_step`, backward, Adam) on the first
  batch of the quick profile's train loader, in a process of its own; the first step runs under
  `FlopCounterMode` and is the warm-up. Peak RSS is that process's `VmHWM` (data module, model,
  optimiser and steps; no Trainer or MLflow).
- FLOP utilisation: FLOPs of one step / step time / the fp32 rate of a square `torch.mm` measured in
  the same process before and after. Point networks count the architecture as written
  (`factorized=False`, PaLM's model FLOPs); the note gives the executed count of the factorised
  default. Sparse networks count the products of existing voxel pairs only.
- Data loading: the `ScanNetDataModule` train loader (augmented, in the main process as the quick
  profile's `num_workers: 0`) on the synthetic set made for this run, over each model's training rate.
- Latency: `scene_logits` in eval mode under `inference_mode`, batch 1, one thread, on the first N FPS
  points of the largest scene (sparse networks: voxelised at the profile's voxel size); the median.
"""


def write_outputs(out: Path, rows: list[Row], info: dict[str, str]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "bench.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow(row_values(r))
    lines = ["# scenebench performance (`make bench`)", ""]
    lines += [f"- {k}: {v}" for k, v in info.items()]
    lines += ["", ("`speedup`: the alternative's time (or memory) over ours; for throughputs ours over the "
                   "alternative's. Above 1: ours is better. Times are the best of the repeats (latency: the "
                   "median); the cores are shared, so compare ratios within this run."), "",
              "| benchmark | ours | alternative | ours | alternative | unit | speedup | target | met | note |",
              "|---|---|---|---:|---:|---|---:|---|---|---|"]
    for r in rows:
        v = row_values(r)
        lines.append("| " + " | ".join(v[c].replace("|", "/") for c in COLUMNS) + " |")
    targets = [r for r in rows if r.target]
    met = sum(r.met is True for r in targets)
    lines += ["", "## Targets", "",
              f"{met} of {len(targets)} met, {sum(r.met is None for r in targets)} not measured.", ""]
    for r in targets:
        value = r.speedup if r.target.startswith("speedup") else r.ours_value
        verdict = "not measured" if r.met is None else ("met" if r.met else "NOT met")
        lines.append(f"- {verdict}: {r.benchmark} ({r.ours}{' vs ' + r.alternative if r.alternative else ''}): "
                     f"{_fmt(value) or '-'} {'x' if r.target.startswith('speedup') else r.unit}, target {r.target}")
    lines += ["", "## How", "", *METHOD_NOTES.splitlines()]
    (out / "bench.md").write_text("\n".join(lines) + "\n")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="tiny sizes, one repeat: checks the pipeline, not speed")
    p.add_argument("--out", type=Path, default=Path("results/bench"))
    p.add_argument("--threads", type=int, help="torch threads (default: 2, or the cores if fewer; --quick: 1)")
    p.add_argument("--sections", nargs="+", choices=SECTIONS, default=list(SECTIONS))
    p.add_argument("--models", nargs="+", choices=list(MODELS), default=list(MODELS))
    p.add_argument("--jobs", type=int, help="model processes side by side (default: 2 with --quick, else 1)")
    p.add_argument("--table1-wall", type=Path, default=TABLE1_WALL, help="file holding make table1's wall time")
    p.add_argument("--setup-ocnn", action="store_true", help="create the scratch venv with ocnn and exit")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    p.add_argument("--data-root", type=Path, help=argparse.SUPPRESS)
    p.add_argument("--worker-out", type=Path, help=argparse.SUPPRESS)
    p.add_argument("--worker-profile", default=PROFILE, help=argparse.SUPPRESS)
    p.add_argument("--worker-variant", choices=("compile", "bf16-mixed"), help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    s = QUICK if a.quick else FULL
    # --quick runs two model processes side by side: one thread each keeps the cores unshared
    a.threads = a.threads or (1 if a.quick else min(2, os.cpu_count() or 1))
    if a.worker:
        out = (variant_worker(a.worker, a.data_root, s, a.threads, a.worker_variant) if a.worker_variant
               else model_worker(a.worker, a.data_root, s, a.threads, a.worker_profile))
        a.worker_out.write_text(json.dumps(out))
        return 0
    if a.setup_ocnn:
        from perf.sparse import OCNN_VENV, setup_ocnn

        setup_ocnn()
        print(f"ocnn venv ready: {OCNN_VENV}")
        return 0

    if "conv" in a.sections and not a.quick:
        from perf.sparse import OCNN_VENV, setup_ocnn

        if not (OCNN_VENV / "bin" / "python").is_file():  # ocnn is not a dependency: its own scratch venv
            setup_ocnn()
    torch.set_num_threads(a.threads)
    t0 = time.perf_counter()
    load_before = os.getloadavg()

    def log(msg: str) -> None:
        print(f"[bench {time.perf_counter() - t0:6.0f} s] {msg}", flush=True)

    log(f"{'quick' if a.quick else 'full'} run, {a.threads} threads, load average {load_before[0]:.2f}")
    rows = [single("fp32 torch.mm rate", f"torch.mm {s.mm_n}^2", matmul_peak(s.mm_n, 3) / 1e9, "GFLOP/s",
                   note=f"threads: {a.threads}")]
    ok = True
    steps = [("fps", lambda: bench_fps(s)), ("neighbours", lambda: bench_neighbours(s)),
             ("conv", lambda: bench_conv(s, a.threads))]
    for name, fn in steps:
        if name in a.sections:
            t = time.perf_counter()
            rows += fn()
            log(f"{name} done in {time.perf_counter() - t:.0f} s")
    if "models" in a.sections:
        jobs = a.jobs or (2 if a.quick else 1)
        model_rows, ok = bench_models(s, a.quick, a.threads, log, a.models, jobs)
        rows += model_rows
    checked = [("compile", lambda: bench_compile(s, 1, log, a.models)),  # sections that can fail
               ("precision", lambda: bench_precision(s, 1, log, a.models)),
               ("paper-inputs", lambda: bench_paper_inputs(s, a.quick, a.threads, log))]
    for name, fn in checked:
        if name in a.sections:
            t = time.perf_counter()
            section_rows, section_ok = fn()
            rows += section_rows
            ok = ok and section_ok
            log(f"{name} done in {time.perf_counter() - t:.0f} s")
    if "table1" in a.sections:
        rows.append(table1_row(a.table1_wall))
    load_after = os.getloadavg()
    info = machine(a.threads)
    info["load average (1, 5, 15 min)"] = (f"before {', '.join(f'{v:.2f}' for v in load_before)}; "
                                           f"after {', '.join(f'{v:.2f}' for v in load_after)}")
    info["bench wall time"] = f"{time.perf_counter() - t0:.0f} s ({'--quick' if a.quick else 'full'} sizes)"
    write_outputs(a.out, rows, info)
    log(f"wrote {a.out / 'bench.csv'} and {a.out / 'bench.md'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

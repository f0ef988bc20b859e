"""Speed of ``prepare`` on ScanNet-sized scans (target: at most 0.5 s per scan per core).

    python -m perf.prepare [--scans 6] [--points 150000] [--workers 1 2]

Writes synthetic scans in ScanNet's layout (150k vertices and twice as many faces, the
paper's average; points on the floor, walls and a few boxes, as a mesh's vertices are), then
times the stages of one scan in this process and whole ``prepare`` runs with a fresh cache.
"""
from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from datamodules.prepare import FPS_K, _write_npz_atomic, prepare
from datamodules.sampling import fps_order
from datamodules.scannet import IGNORE, Scan, read_scan, write_scan
from perf.common import surface_room


def make_scans(root: Path, count: int, n: int, seed: int = 0) -> list[Path]:
    rng = np.random.default_rng(seed)
    dirs = []
    for i in range(count):
        sid = f"scene{i:04d}_00"
        sem = rng.integers(-1, 20, n)
        sem[sem < 0] = IGNORE
        scan = Scan(sid, surface_room(rng, n), rng.integers(0, 256, (n, 3), dtype=np.uint8), sem, 1 + i % 21)
        write_scan(root / sid, scan, faces=rng.integers(0, n, (2 * n, 3)).astype(np.int32))
        dirs.append(root / sid)
    return dirs


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scans", type=int, default=6)
    p.add_argument("--points", type=int, default=150_000)
    p.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    a = p.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)  # per core, as prepare's workers do
    tmp = Path(tempfile.mkdtemp(prefix="bench_prepare_"))
    try:
        dirs = make_scans(tmp / "scans", a.scans, a.points)
        stages = {"read": [], "fps": [], "write": []}
        cpu = []
        for d in dirs:
            c0, t0 = time.process_time(), time.perf_counter()
            scan = read_scan(d)
            t1 = time.perf_counter()
            order = fps_order(scan.xyz, FPS_K)
            t2 = time.perf_counter()
            _write_npz_atomic(tmp / "one.npz", {"xyz": scan.xyz, "rgb": scan.rgb, "sem": scan.sem.astype(np.int16),
                                                "fps": order})
            t3 = time.perf_counter()
            cpu.append(time.process_time() - c0)
            for key, dt in zip(stages, (t1 - t0, t2 - t1, t3 - t2)):
                stages[key].append(dt)
        print(f"{a.scans} scans of {a.points} points, fps_k {FPS_K}; load average {os.getloadavg()[0]:.1f} "
              f"on {os.cpu_count()} cores")
        print("one scan in this process, median wall: " + ", ".join(f"{k} {np.median(v):.3f} s"
                                                                  for k, v in stages.items())
              + f"; total {np.median(np.sum(list(stages.values()), axis=0)):.3f} s wall, "
              f"{np.median(cpu):.3f} s CPU")
        for w in a.workers:
            out = tmp / f"cache_w{w}"
            t = time.perf_counter()
            report = prepare(tmp / "scans", out, workers=w, progress=False)
            wall = time.perf_counter() - t
            assert report.ok and len(report.built) == a.scans, report.summary()
            t = time.perf_counter()
            prepare(tmp / "scans", out, workers=w, progress=False)
            rerun = time.perf_counter() - t
            print(f"prepare workers={w}: {wall:.2f} s wall = {wall * w / a.scans:.3f} s per scan per core "
                  f"(worker start-up included); re-run, all cached: {rerun:.2f} s; "
                  f"load average {os.getloadavg()[0]:.1f}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()

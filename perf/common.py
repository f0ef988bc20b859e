"""What every benchmark shares: timers, the machine's matmul rate, and one synthetic room."""
from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import torch

ROOM = (5.5, 5.1, 2.4)  # metres: a typical ScanNet scan's extent (docs/facts.md section 1)


def best_time(fn: Callable[[], object], repeats: int, warmup: int = 1) -> float:
    """Wall seconds of the fastest of ``repeats`` calls (the least disturbed one)."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def best_of(fns: dict, repeats: int) -> dict[str, tuple[float, float]]:
    """(wall s, CPU s per thread) of the fastest repeat of each callable, repeats interleaved."""
    for fn in fns.values():
        fn()  # warm-up: allocator, thread pool, lazy initialisation
    best = {k: (float("inf"), float("inf")) for k in fns}
    threads = torch.get_num_threads()
    for _ in range(repeats):
        for k, fn in fns.items():
            w, c = time.perf_counter(), time.process_time()
            fn()
            w, c = time.perf_counter() - w, (time.process_time() - c) / threads
            best[k] = (min(best[k][0], w), min(best[k][1], c))
    return best


def matmul_peak(n: int = 4096, repeats: int = 5) -> float:
    """fp32 FLOP/s of a large square torch.mm: the machine's attainable matmul rate."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    return 2 * n**3 / best_time(lambda: torch.mm(a, b), repeats)


def mm_rates(repeats: int) -> dict[str, float]:
    """GFLOP/s (wall) of a large square fp32 product and of a thin (16k x 32) @ (32 x 32) one."""
    a, b = torch.randn(2048, 2048), torch.randn(2048, 2048)
    t, w = torch.randn(16384, 32), torch.randn(32, 32)
    secs = best_of({"square": lambda: a @ b, "thin": lambda: t @ w}, repeats)
    return {"square": 2 * 2048**3 / secs["square"][0] / 1e9, "thin": 2 * 16384 * 32 * 32 / secs["thin"][0] / 1e9}


def room_points(n: int, g: torch.Generator, furniture: int = 6) -> torch.Tensor:
    """n points (float32) on the surfaces of a ROOM-sized box (floor, walls, ceiling) and of a few
    furniture boxes standing in it: the density pattern of a scan, at any size."""
    room = torch.tensor(ROOM)
    boxes = [(torch.zeros(3), room)]
    for _ in range(furniture):
        size = torch.rand(3, generator=g) * torch.tensor([1.5, 1.5, 1.0]) + 0.3
        lo = torch.rand(3, generator=g) * (room - size)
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


def room_cloud(b: int, n: int, seed: int = 0) -> torch.Tensor:
    """(b, n, 3): b rooms of n points each."""
    g = torch.Generator().manual_seed(seed)
    return torch.stack([room_points(n, g) for _ in range(b)])


def surface_room(rng: np.random.Generator, n: int) -> np.ndarray:
    """One room of n points as a numpy array (for the scan writers), drawn from ``rng``."""
    return room_points(n, torch.Generator().manual_seed(int(rng.integers(2**31)))).numpy()

"""Shared fixtures: small real data written in ScanNet's exact on-disk format by the tests."""
from __future__ import annotations

import os

import numpy as np
import pytest

from datamodules.scannet import NYU40_TRAIN_IDS, Scan, write_scan

os.environ.setdefault("MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR", "false")


def make_room(rng: np.random.Generator, scene_type: int, n: int = 3000) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A box room whose size depends on the type, with a floor, walls and one labelled object."""
    size = np.array([2.0 + scene_type, 2.0 + 0.5 * scene_type, 2.5])
    pts = rng.uniform(0, 1, (n, 3)) * size
    face = rng.integers(0, 3, n)  # 0 floor, 1 wall x, 2 wall y
    pts[face == 0, 2] = 0.0
    pts[face == 1, 0] = rng.choice([0.0, size[0]], int((face == 1).sum()))
    pts[face == 2, 1] = rng.choice([0.0, size[1]], int((face == 2).sum()))
    nyu = np.where(face == 0, 2, 1).astype(np.uint16)
    obj = rng.uniform(0, 1, n) < 0.2
    pts[obj] = rng.uniform(0.3, 0.8, (int(obj.sum()), 3)) * size
    nyu[obj] = NYU40_TRAIN_IDS[(scene_type * 3) % 20]
    rgb = rng.integers(0, 255, (n, 3)).astype(np.uint8)
    return pts.astype(np.float32), rgb, nyu


def write_tiny_dataset(root, num_spaces: int = 12, rescans: int = 2, types=(2, 3, 13, 18), n: int = 3000,
                       seed: int = 0) -> dict[str, int]:
    rng = np.random.default_rng(seed)
    out = {}
    for s in range(num_spaces):
        t = types[s % len(types)]
        for r in range(rescans):
            sid = f"scene{s:04d}_{r:02d}"
            xyz, rgb, nyu = make_room(rng, t, n)
            write_scan(root / "scans" / sid, Scan(sid, xyz, rgb, np.zeros(n, np.int64), t),
                       labels_nyu40=nyu)
            out[sid] = t
    return out


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory):
    """A prepared 24-scan dataset: (root, {scene_id: scene_type})."""
    from datamodules.prepare import prepare

    root = tmp_path_factory.mktemp("tiny")
    types = write_tiny_dataset(root)
    prepare(root / "scans", root / "cache", workers=1)
    return root, types

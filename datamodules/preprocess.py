"""The one way a scan becomes a network's input: sampling, centring, augmentation, voxelisation,
features.

Training, evaluation (``datamodules.datamodule.SceneDataset``), the predicted-label baseline and
``scenebench classify`` all call these two functions, so a model never sees at inference an input
built differently from the one it was trained on.

A scene is a dict with ``xyz`` (float32, N x 3, metres), ``rgb`` (uint8, N x 3), ``sem`` (int64,
N), ``scene_type`` (ScanNet id, 0 = unknown) and optionally ``fps`` (the cached farthest-point
order of its first points).
"""
from __future__ import annotations

import zlib
from collections.abc import Callable

import numpy as np

from datamodules.sampling import fps_order
from datamodules.scannet import IGNORE

POINT_KEYS = ("xyz", "rgb", "sem")


def voxelize_random(xyz: np.ndarray, voxel_size: float, rng: np.random.Generator) -> np.ndarray:
    """Indices of one random point per occupied voxel (the paper's voxelisation)."""
    grid = np.floor(xyz / voxel_size).astype(np.int64)
    grid -= grid.min(0)
    dims = grid.max(0) + 1
    key = (grid[:, 0] * dims[1] + grid[:, 1]) * dims[2] + grid[:, 2]
    perm = rng.permutation(len(xyz))  # the first point of each voxel after a shuffle is a random one
    _, first = np.unique(key[perm], return_index=True)
    return np.sort(perm[first])


def centre_xy(xyz: np.ndarray) -> np.ndarray:
    """Move the xy bounding-box centre to the origin (z untouched: the floor stays at 0).

    ScanNet's aligned frame has its origin at a room corner; centred, a rotation about z turns
    the room in place, and networks that see absolute xyz see the same room wherever it was.
    """
    lo, hi = xyz[:, :2].min(0), xyz[:, :2].max(0)
    out = xyz.copy()
    out[:, :2] -= (lo + hi) / 2
    return out


def evaluation_rng(seed: int, scene_id: str) -> np.random.Generator:
    """The random draws of an evaluation input (voxel representatives, extra points): fixed by the
    run's seed and the scene's id, so a scene is the same input whichever others are evaluated
    with it, in whatever order, and ``classify`` of that scan draws the same."""
    return np.random.default_rng([int(seed), zlib.crc32(scene_id.encode())])


def select_points(scene: dict, num_points: int | None, rng: np.random.Generator) -> dict:
    """The first ``num_points`` of the farthest-point order (None: all points).

    The cached order (``scene['fps']``) is used when present; asked for more points than it holds,
    all of it and then random others; a scene without one (a new scan) gets its order computed
    here, with the start index ``prepare`` uses.
    """
    n = len(scene["xyz"])
    if num_points is None or num_points >= n:
        idx = None
    elif "fps" not in scene:
        idx = fps_order(scene["xyz"], int(num_points), start=0)
    elif num_points <= len(scene["fps"]):
        idx = scene["fps"][:num_points]
    else:
        rest = np.setdiff1d(np.arange(n), scene["fps"], assume_unique=False)
        idx = np.concatenate([scene["fps"], rng.choice(rest, num_points - len(scene["fps"]), replace=False)])
    out = {k: v for k, v in scene.items() if k != "fps"}
    if idx is not None:
        out.update({k: scene[k][idx] for k in POINT_KEYS})
    return out


def network_input(scene: dict, scene_id: str, *, voxel_size: float | None, use_color: bool,
                  rng: np.random.Generator, transform: Callable | None = None) -> dict:
    """Centre xy, augment (``transform(scene, rng)``, training only), keep one random point per
    voxel (sparse networks), and build the sample dict that ``datamodules.batch.collate`` takes."""
    scene = {**scene, "xyz": centre_xy(scene["xyz"])}
    if transform is not None:
        scene = transform(scene, rng)
    if voxel_size is not None:
        keep = voxelize_random(scene["xyz"], voxel_size, rng)
        scene = {**scene, **{k: scene[k][keep] for k in POINT_KEYS}}
    feats = (scene["rgb"].astype(np.float32) / 255.0 - 0.5) if use_color \
        else np.zeros((len(scene["xyz"]), 0), np.float32)
    t = int(scene["scene_type"])
    return {"xyz": scene["xyz"].astype(np.float32), "feats": feats, "sem": np.asarray(scene["sem"], np.int64),
            "label": t - 1 if t > 0 else IGNORE, "scene_id": scene_id, "voxel_size": voxel_size}

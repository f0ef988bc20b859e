"""``scenebench classify SCAN --checkpoint CKPT``: the scene type of one new scan (robot use).

The checkpoint is read by benchmark.train.checkpoints (plain data, ``weights_only=True``); the scan goes
through the evaluation's own preprocessing (datamodules.preprocess).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from benchmark.errors import UsageError
from benchmark.train.checkpoints import load_model
from datamodules.batch import collate
from datamodules.preprocess import evaluation_rng, network_input, select_points
from datamodules.scannet import IGNORE, SCENE_TYPES, ScanError, read_scan


def read_any(path: Path) -> tuple[np.ndarray, np.ndarray | None, str]:
    """(xyz, rgb or None, name) from a ScanNet scan folder, a ScanNet mesh inside one, or any PLY."""
    if path.is_dir():
        scan = read_scan(path)
        return scan.xyz, scan.rgb, scan.scene_id
    if not path.is_file():
        raise UsageError(f"{path}: no such file")
    if path.name == f"{path.parent.name}_vh_clean_2.ply":  # inside a ScanNet folder: use its .txt too
        scan = read_scan(path.parent)
        return scan.xyz, scan.rgb, scan.scene_id
    from plyfile import PlyData

    try:
        v = PlyData.read(str(path))["vertex"].data
    except Exception as e:  # noqa: BLE001
        raise ScanError(f"{path}: not a readable PLY file ({type(e).__name__}: {e})") from None
    names = v.dtype.names
    if not {"x", "y", "z"} <= set(names):
        raise ScanError(f"{path}: vertex properties x, y, z missing")
    xyz = np.stack([v["x"], v["y"], v["z"]], 1).astype(np.float32)
    rgb = np.stack([v[c] for c in ("red", "green", "blue")], 1).astype(np.uint8) \
        if {"red", "green", "blue"} <= set(names) else None
    if len(xyz) == 0 or not np.isfinite(xyz).all():
        raise ScanError(f"{path}: empty cloud or non-finite coordinates")
    return xyz, rgb, path.stem


def model_input(xyz: np.ndarray, rgb: np.ndarray | None, data: dict, name: str) -> dict:
    """The sample the model's evaluation would build from this scan (datamodules.preprocess)."""
    if data.get("use_color") and rgb is None:
        raise UsageError(f"{name}: the model needs colour, the scan has none (use an xyz model)")
    voxels = data.get("input") == "voxels"
    scene = {"xyz": xyz, "rgb": rgb if rgb is not None else np.zeros((len(xyz), 3), np.uint8),
             "sem": np.full(len(xyz), IGNORE, np.int64), "scene_type": 0}
    rng = evaluation_rng(int(data.get("seed") or 0), name)
    scene = select_points(scene, data.get("voxel_num_points") if voxels else data.get("num_points"), rng)
    return network_input(scene, name, voxel_size=float(data["voxel_size"]) if voxels else None,
                         use_color=bool(data.get("use_color")), rng=rng)


def scan_probabilities(path: Path, checkpoint: Path) -> tuple[str, torch.Tensor]:
    """(scan name, 21 scene-type probabilities) of one scan, as the model's evaluation computes them."""
    model, data = load_model(checkpoint)
    xyz, rgb, name = read_any(path)
    batch = collate([model_input(xyz, rgb, data, name)])
    with torch.no_grad():
        out = model(batch)
        logits = out[0] if isinstance(out, tuple) else out
    return name, logits.float().softmax(1)[0]


def classify_scan(path: Path, checkpoint: Path, top: int = 3) -> list[str]:
    """The scene type, then the ``top`` most probable types with rank and probability."""
    name, probs = scan_probabilities(path, checkpoint)
    order = torch.argsort(probs, descending=True)[:top].tolist()
    lines = [f"{name}: {SCENE_TYPES[order[0]]}"]
    lines += [f"  {rank}. {SCENE_TYPES[i]:<26s} {probs[i]:.3f}" for rank, i in enumerate(order, 1)]
    return lines

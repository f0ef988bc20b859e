"""Your own backbone as a row of Table 1 (``scenebench run table1 --extra-rows my_rows.yaml``).

A rows file (docs/own_model.md) names, per row, a backbone class of the user's own module: an
``nn.Module`` with an ``out_dim`` attribute whose ``forward(batch)`` maps the suite's
:class:`datamodules.batch.SceneBatch` to (B, out_dim) features. The suite puts its own head on
it (:class:`models.lit.SceneClassifier`) and trains it like every other row: same profile, seeds,
splits, augmentation, metrics and MLflow records. Each row is checked before anything trains:
the module imports, the class is an ``nn.Module`` with ``out_dim``, and a forward pass on a
two-scene batch gives the right shape; each fault is one line naming the file and the row.

    python_path: [.]              # folders (relative to this file) holding your modules
    rows:
      - row: mynet_xyz            # the row's id in Table 1 (letters, digits, _)
        method: MyNet             # the Method column
        input: XYZ only           # the Input column
        backbone: {class_path: mynet.MyNet, init_args: {width: 64}}
        data: {input: points, use_color: false}   # or input: voxels (the profile's voxel size)
        head: {hidden: [512, 256], dropout: 0.5}  # optional: the classifier's MLP (this default)
        lr: 0.001                                   # optional: Adam's learning rate (this default)

A row's runs are keyed by its settings and by a digest of the Python source under ``python_path``
(:func:`source_digest`): after an edit of the module, ``run`` trains the row again.
"""
from __future__ import annotations

import contextlib
import hashlib
import importlib
import json
import os
import re
import sys
from pathlib import Path

import yaml

from benchmark.errors import UsageError

_ROW = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
_KEYS = {"row", "method", "input", "backbone", "data", "head", "lr", "scheduler"}


def load_user_rows(path: Path, overrides: list[str] | None = None) -> list[dict]:
    """The rows of a user's rows file in the experiment format (training rows with their model
    given as overrides), each checked (module docstring). ``overrides`` are appended to each row
    (an experiment's own, such as the by-scan split)."""
    path = Path(path).resolve()
    if not path.is_file():
        raise UsageError(f"{path}: no such rows file")
    try:
        spec = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as e:
        raise UsageError(f"{path}: not valid YAML ({str(e).splitlines()[0]})") from None
    folders = [str((path.parent / p).resolve()) for p in spec.get("python_path", ["."])]
    rows = spec.get("rows")
    if not isinstance(rows, list) or not rows:
        raise UsageError(f"{path}: no `rows:` list")
    out = []
    for r in rows:
        out.append(_row(path, r, folders, list(overrides or [])))
    return out


def _row(path: Path, r: dict, folders: list[str], overrides: list[str]) -> dict:
    where = f"{path}: row {r.get('row')!r}"
    if not isinstance(r, dict) or not _ROW.match(str(r.get("row", ""))):
        raise UsageError(f"{where}: `row` must be an identifier (letters, digits, _)")
    unknown = set(r) - _KEYS
    if unknown:
        raise UsageError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}; a row has {', '.join(sorted(_KEYS))}")
    backbone = r.get("backbone")
    if not isinstance(backbone, dict) or "class_path" not in backbone:
        raise UsageError(f"{where}: `backbone` needs a class_path (module.Class) and optional init_args")
    data = {"input": "points", "use_color": False, **(r.get("data") or {})}
    if data["input"] not in ("points", "voxels"):
        raise UsageError(f"{where}: data.input must be points or voxels, got {data['input']!r}")
    check_backbone(where, backbone, folders, bool(data["use_color"]), data["input"] == "voxels")
    model = {"class_path": "models.lit.SceneClassifier",
             "init_args": {"backbone": backbone, "head": r.get("head", {"hidden": [512, 256], "dropout": 0.5}),
                           "lr": float(r.get("lr", 1e-3)), "scheduler": r.get("scheduler", "none")}}
    return {"row": r["row"], "method": str(r.get("method", r["row"])), "input": str(r.get("input", "")),
            "configs": [], "python_path": folders, "user_row": True, "source_digest": source_digest(folders),
            "overrides": ["--model", json.dumps(model, sort_keys=True), "--data.input", data["input"],
                          "--data.use_color", json.dumps(bool(data["use_color"])), *overrides]}


_SKIP_DIRS = ("__pycache__", "site-packages", "node_modules")


def source_digest(folders: list[str]) -> str:
    """A hash of every ``.py`` file under the row's ``python_path`` folders (names relative to
    their folder, and contents), so that an edit of the user's module makes its runs new ones (the
    run key holds it, benchmark.experiments.specs.RunSpec). Hidden folders, ``__pycache__`` and installed
    packages are skipped."""
    h = hashlib.sha256()
    for folder in folders:
        root = Path(folder)
        for dirpath, dirnames, filenames in os.walk(root):
            dirnames[:] = sorted(d for d in dirnames if not d.startswith(".") and d not in _SKIP_DIRS)
            for name in sorted(f for f in filenames if f.endswith(".py")):
                f = Path(dirpath) / name
                h.update(f"{f.relative_to(root)}\0".encode())
                with contextlib.suppress(OSError):  # vanished meanwhile: its name still counts
                    h.update(hashlib.sha256(f.read_bytes()).digest())
    return h.hexdigest()[:16]


def check_backbone(where: str, spec: dict, folders: list[str], use_color: bool, voxels: bool) -> None:
    """Import, build and run the backbone once on a two-scene batch; one UsageError per fault."""
    import torch
    from torch import nn

    module, _, name = str(spec["class_path"]).rpartition(".")
    saved = list(sys.path)
    sys.path[:0] = folders
    try:
        try:
            cls = getattr(importlib.import_module(module), name)
        except (ImportError, AttributeError) as e:
            raise UsageError(f"{where}: cannot import {spec['class_path']} ({type(e).__name__}: {e})") from None
        except Exception as e:  # noqa: BLE001 - the user's module failed while importing
            raise UsageError(f"{where}: importing {module} failed ({type(e).__name__}: {e})") from None
    finally:
        sys.path[:] = saved
    if not (isinstance(cls, type) and issubclass(cls, nn.Module)):
        raise UsageError(f"{where}: {spec['class_path']} is not an nn.Module class")
    try:
        net = cls(**(spec.get("init_args") or {}))
    except Exception as e:  # noqa: BLE001
        raise UsageError(f"{where}: {spec['class_path']}(**init_args) failed ({type(e).__name__}: {e})") from None
    out_dim = getattr(net, "out_dim", None)
    if not isinstance(out_dim, int) or out_dim < 1:
        raise UsageError(f"{where}: {spec['class_path']} needs an integer attribute out_dim (its feature size)")
    batch = _probe_batch(use_color, voxels)
    try:
        with torch.no_grad():
            feats = net.eval()(batch)
    except Exception as e:  # noqa: BLE001
        raise UsageError(f"{where}: forward on a two-scene batch failed ({type(e).__name__}: {e})") from None
    if not torch.is_tensor(feats) or tuple(feats.shape) != (2, out_dim):
        got = tuple(feats.shape) if torch.is_tensor(feats) else type(feats).__name__
        raise UsageError(f"{where}: forward must return (batch, out_dim) = (2, {out_dim}) features, got {got}")


def _probe_batch(use_color: bool, voxels: bool):
    import numpy as np

    from datamodules.batch import collate

    rng = np.random.default_rng(0)
    samples = []
    for i in range(2):
        n = 256
        xyz = rng.uniform(-2, 2, (n, 3)).astype(np.float32)
        xyz[:, 2] += 2
        feats = rng.uniform(-0.5, 0.5, (n, 3)).astype(np.float32) if use_color else np.zeros((n, 0), np.float32)
        samples.append({"xyz": xyz, "feats": feats, "sem": np.full(n, -100), "label": i, "scene_id": f"probe{i}",
                        "voxel_size": 0.1 if voxels else None})
    return collate(samples)

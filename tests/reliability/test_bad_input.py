"""Bad and unusual input beyond the reader's own tests (tests/datamodules/test_scannet.py,
test_prepare.py): big-endian PLY, stray files, degenerate clouds through every model, scans
without colour, and a 2-million-point scan in bounded memory."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import torch
import yaml
from plyfile import PlyData, PlyElement

from benchmark.cli import main
from benchmark.store.config import configs_dir
from datamodules.batch import collate
from datamodules.datamodule import SceneDataset
from datamodules.prepare import cache_path, load_cached, prepare
from datamodules.scannet import IGNORE, Scan, ScanError, read_scan, write_scan
from tests.datamodules.test_prepare import make_scan
from tests.reliability.conftest import REPO

SID = "scene0007_00"


def _scan(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    xyz = (rng.random((n, 3)) * [5.0, 4.0, 2.5]).astype(np.float32)
    rgb = rng.integers(0, 256, (n, 3), dtype=np.uint8)
    nyu = rng.integers(0, 41, n).astype(np.uint16)
    return xyz, rgb, nyu


def _write_ply(path, xyz, rgb=None, labels=None, byte_order="<", faces=None):
    props = [("x", f"{byte_order}f4"), ("y", f"{byte_order}f4"), ("z", f"{byte_order}f4")]
    if rgb is not None:
        props += [("red", "u1"), ("green", "u1"), ("blue", "u1"), ("alpha", "u1")]
    if labels is not None:
        props += [("label", f"{byte_order}u2")]
    v = np.empty(len(xyz), dtype=props)
    v["x"], v["y"], v["z"] = xyz.T
    if rgb is not None:
        v["red"], v["green"], v["blue"], v["alpha"] = *rgb.T, 255
    if labels is not None:
        v["label"] = labels
    elements = [PlyElement.describe(v, "vertex")]
    if faces is not None:
        f = np.empty(len(faces), dtype=[("vertex_indices", f"{byte_order}i4", (3,))])
        f["vertex_indices"] = faces
        elements.append(PlyElement.describe(f, "face"))
    path.parent.mkdir(parents=True, exist_ok=True)
    PlyData(elements, text=False, byte_order=byte_order).write(str(path))


def test_big_endian_ply_reads_like_little_endian(tmp_path):
    xyz, rgb, nyu = _scan(700)
    faces = np.random.default_rng(1).integers(0, 700, (900, 3))
    for order, root in (("<", tmp_path / "le"), (">", tmp_path / "be")):
        d = root / "scans" / SID
        _write_ply(d / f"{SID}_vh_clean_2.ply", xyz, rgb, byte_order=order, faces=faces)
        _write_ply(d / f"{SID}_vh_clean_2.labels.ply", xyz, rgb, nyu, byte_order=order, faces=faces)
        (d / f"{SID}.txt").write_bytes(b"sceneType = Kitchen\r\n")
    assert b"binary_big_endian" in (tmp_path / "be/scans" / SID / f"{SID}_vh_clean_2.ply").read_bytes()[:100]
    le, be = read_scan(tmp_path / "le/scans" / SID), read_scan(tmp_path / "be/scans" / SID)
    np.testing.assert_array_equal(be.xyz, xyz)
    for key in ("xyz", "rgb", "sem"):
        np.testing.assert_array_equal(getattr(be, key), getattr(le, key))
        assert getattr(be, key).dtype.isnative
    assert be.scene_type == 14
    report = prepare(tmp_path / "be/scans", tmp_path / "be/cache", workers=1, progress=False)
    assert report.ok and report.built == [SID]


def test_stray_files_beside_and_inside_scan_folders(tmp_path):
    root = tmp_path / "scans"
    dirs = [make_scan(root, i) for i in range(2)]
    for d in dirs:  # the rest of a ScanNet scan folder, and clutter
        sid = d.name
        (d / f"{sid}_vh_clean.ply").write_bytes(b"ply\ngarbage")
        (d / f"{sid}.sens").write_bytes(b"\x00" * 64)
        (d / f"{sid}.aggregation.json").write_text("{}")
        (d / f"{sid}_vh_clean_2.0.010000.segs.json").write_text("{}")
        (d / "notes.txt").write_text("sceneType = Kitchen\r\n")  # not the scan's .txt: ignored
        (d / ".DS_Store").write_bytes(b"\x00\x01")
    (root / "README.md").write_text("scans")
    (root / ".DS_Store").write_bytes(b"\x00")
    (root / ".ipynb_checkpoints").mkdir()
    (root / "scene9999_00.zip").write_bytes(b"PK")
    report = prepare(root, tmp_path / "cache", workers=1, progress=False)
    assert report.ok and report.built == [d.name for d in dirs]
    for d in dirs:
        np.testing.assert_array_equal(load_cached(cache_path(tmp_path / "cache", d.name))["xyz"], read_scan(d).xyz)
    # a folder that is not a scan fails alone, with a one-line error naming it
    (root / "backup").mkdir()
    report = prepare(root, tmp_path / "cache", workers=1, progress=False)
    assert report.skipped == [d.name for d in dirs] and list(report.failed) == ["backup"]
    msg = report.failed["backup"]
    assert "\n" not in msg and str(root / "backup") in msg and "missing" in msg, msg


# --- degenerate clouds through the data path and every model ---------------------------------------------
def _model_configs():
    """Each model as the smoke profile resolves it (its cheaper PointNet++ sampling: same layers)."""
    from benchmark.store.config import resolve

    for path in sorted((configs_dir() / "model").glob("*.yaml")):
        yield path.stem, resolve("smoke", [f"model/{path.name}"])


@pytest.fixture(scope="module")
def degenerate_cache(tmp_path_factory):
    """One single-point scan, one of 700 copies of one point, one with every point twice, one normal."""
    root = tmp_path_factory.mktemp("degenerate")
    rng = np.random.default_rng(0)
    normal = rng.uniform(0, 4, (900, 3))
    clouds = {"scene0000_00": np.array([[1.0, 2.0, 0.5]]), "scene0001_00": np.tile([[1.0, 2.0, 0.5]], (700, 1)),
              "scene0002_00": np.concatenate([normal[:400], normal[:400]]), "scene0003_00": normal}
    for sid, xyz in clouds.items():
        n = len(xyz)
        write_scan(root / "scans" / sid, Scan(sid, xyz.astype(np.float32), rng.integers(0, 256, (n, 3), dtype=np.uint8),
                                              np.full(n, IGNORE), 3))
    report = prepare(root / "scans", root / "cache", workers=1, progress=False)
    assert report.ok, report.summary()
    assert len(load_cached(cache_path(root / "cache", "scene0000_00"))["fps"]) == 1
    fps = load_cached(cache_path(root / "cache", "scene0001_00"))["fps"]
    assert sorted(fps.tolist()) == list(range(700))  # all duplicates: still a permutation
    return root / "cache", sorted(clouds)


@pytest.mark.parametrize("name, cfg", list(_model_configs()), ids=lambda v: v if isinstance(v, str) else "")
def test_single_point_and_duplicate_scans_run_through_every_model(degenerate_cache, name, cfg):
    from benchmark.train.checkpoints import instantiate as _instantiate

    cache, ids = degenerate_cache
    augment = yaml.safe_load((configs_dir() / "profile" / "smoke.yaml").read_text())["data"]["augment"]
    torch.manual_seed(0)
    model = _instantiate(cfg["model"])
    voxels = cfg["data"]["input"] == "voxels"
    for train in (True, False):
        ds = SceneDataset(ids, cache, num_points=None if voxels else 512, voxel_size=0.1 if voxels else None,
                          use_color=cfg["data"]["use_color"], augment=augment, seed=0, train=train)
        groups = [[0, 3], [1, 2], [0, 1, 2]] if train else [[0], [1], [2], [0, 1, 2, 3]]
        model.train(train)
        for group in groups:  # BatchNorm in training needs two scenes; evaluation takes one alone
            batch = collate([ds[(0, i)] for i in group])
            assert (batch.counts > 0).all()
            with torch.set_grad_enabled(train):
                out = model(batch)
            logits = out[0] if isinstance(out, tuple) else out
            assert logits.shape == (len(group), 21) and torch.isfinite(logits).all(), (name, train, group)


# --- no colour -------------------------------------------------------------------------------------------
def test_scannet_folder_without_colour_is_one_clear_error(tmp_path):
    xyz, _, nyu = _scan(300)
    d = tmp_path / "scans" / SID
    _write_ply(d / f"{SID}_vh_clean_2.ply", xyz)
    _write_ply(d / f"{SID}_vh_clean_2.labels.ply", xyz, labels=nyu)
    with pytest.raises(ScanError) as e:
        read_scan(d)
    msg = str(e.value)
    assert "\n" not in msg and f"{SID}_vh_clean_2.ply" in msg and "red, green, blue" in msg, msg
    report = prepare(tmp_path / "scans", tmp_path / "cache", workers=1, progress=False)
    assert report.failed == {SID: msg}


def _checkpoint(path, config: str):
    """A checkpoint as `scenebench fit` writes it (weights plus the model and input settings)."""
    from benchmark.train.checkpoints import instantiate as _instantiate

    cfg = yaml.safe_load((configs_dir() / "model" / config).read_text())
    model = _instantiate(cfg["model"])
    data = {"input": cfg["data"]["input"], "num_points": 256, "voxel_size": 0.1,
            "use_color": cfg["data"]["use_color"], "voxel_num_points": None}
    torch.save({"state_dict": model.state_dict(), "scenebench": {"model": cfg["model"], "data": data}}, path)
    return path


@pytest.mark.parametrize("config", ["pointnet_xyz.yaml", "pointnet_color.yaml", "resnet14_xyz.yaml",
                                    "resnet14_color.yaml"])
def test_xyz_only_cloud_runs_xyz_models_and_colour_models_refuse(tmp_path, capsys, config):
    ply = tmp_path / "cloud.ply"
    _write_ply(ply, _scan(2000)[0])
    ckpt = _checkpoint(tmp_path / "model.ckpt", config)
    with pytest.raises(SystemExit) as e:
        main(["classify", str(ply), "--checkpoint", str(ckpt)])
    out, err = capsys.readouterr()
    if "color" in config:
        assert e.value.code == 2 and out == ""
        assert err.startswith("scenebench: error:") and len(err.strip().splitlines()) == 1, err
        assert "colour" in err and "xyz model" in err, err
    else:
        assert e.value.code == 0, err
        lines = out.strip().splitlines()
        assert lines[0].startswith("cloud: ") and len(lines) == 4


# --- a 2-million-point scan --------------------------------------------------------------------------------
BIG = """
import json, sys, time
import numpy as np, torch
from pathlib import Path
from benchmark.train.classify import model_input
from datamodules.batch import collate
from datamodules.datamodule import SceneDataset
from datamodules.prepare import prepare
from datamodules.scannet import Scan, read_scan, write_scan
from models.pointnet import PointNet
root, n = Path(sys.argv[1]), int(sys.argv[2])
rng = np.random.default_rng(0)
xyz = (rng.random((n, 3)) * [12.0, 9.0, 3.0]).astype(np.float32)
write_scan(root / "scans" / "scene0000_00", Scan("scene0000_00", xyz, rng.integers(0, 256, (n, 3), dtype=np.uint8),
           rng.integers(0, 20, n), 5))
del xyz
t = time.time()
report = prepare(root / "scans", root / "cache", workers=1, progress=False)
assert report.ok, report.summary()
out = {"prepare_s": time.time() - t}
for kw in ({"num_points": 4096, "voxel_size": None}, {"num_points": 20000, "voxel_size": None},
           {"num_points": None, "voxel_size": 0.05}):
    ds = SceneDataset(["scene0000_00"], root / "cache", use_color=True, augment={"rotation": True, "dropout": True},
                      seed=0, train=True, **kw)
    s = ds[(0, 0)]
    assert len(s["xyz"]) > 0 and np.isfinite(s["xyz"]).all()
    if kw["num_points"] == 4096:
        with torch.no_grad():
            PointNet(in_channels=3)(collate([s]))
scan = read_scan(root / "scans" / "scene0000_00")
for data in ({"input": "points", "num_points": 4096}, {"input": "voxels", "voxel_size": 0.05}):
    assert len(model_input(scan.xyz, scan.rgb, data, "big")["xyz"]) > 0
out["points"] = len(scan.xyz)
# VmHWM: ru_maxrss would include the RSS of the pytest process that forked this one
out["peak_rss_mb"] = next(int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmHWM")) / 1024
print(json.dumps(out))
"""


@pytest.mark.slow
def test_two_million_point_scan_in_bounded_memory(tmp_path):
    n = 2_000_000
    p = subprocess.run([sys.executable, "-c", BIG, str(tmp_path), str(n)], capture_output=True, text=True,
                       check=False, timeout=600, env={"PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"})
    assert p.returncode == 0, p.stderr[-3000:]
    got = json.loads(p.stdout.strip().splitlines()[-1])
    assert got["points"] == n
    # the arrays of one 2M-point scan take ~100 MB; one N x N float matrix would take 16 TB
    assert got["peak_rss_mb"] < 2000, got

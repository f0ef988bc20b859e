"""`scenebench classify` on a checkpoint from a real run: a scan folder, a bare PLY, bad input."""
import numpy as np
import pytest
from plyfile import PlyData, PlyElement

from tests.conftest import run_cli

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def checkpoint(pointnet_checkpoint):
    return pointnet_checkpoint


def test_classify_a_scan_folder_prints_type_and_top3(checkpoint, train_dataset):
    ckpt, cwd = checkpoint
    scan = next((train_dataset / "scans").iterdir())
    p = run_cli(["classify", str(scan), "--checkpoint", str(ckpt)], cwd, cwd / "m.db")
    assert p.returncode == 0, p.stderr
    lines = p.stdout.strip().splitlines()
    assert lines[0].startswith(scan.name + ": ") and len(lines) == 4
    probs = [float(line.split()[-1]) for line in lines[1:]]
    assert probs == sorted(probs, reverse=True) and 0 < sum(probs) <= 1.0001


def test_classify_a_bare_xyz_ply(checkpoint, tmp_path):
    ckpt, cwd = checkpoint
    xyz = np.random.default_rng(0).uniform(0, 4, (500, 3)).astype("<f4")
    v = np.empty(500, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4")])
    v["x"], v["y"], v["z"] = xyz.T
    path = tmp_path / "cloud.ply"
    PlyData([PlyElement.describe(v, "vertex")]).write(str(path))
    p = run_cli(["classify", str(path), "--checkpoint", str(ckpt)], cwd, cwd / "m.db")
    assert p.returncode == 0, p.stderr
    assert p.stdout.startswith("cloud: ")


@pytest.mark.parametrize("what", ["missing checkpoint", "not a ply", "not a checkpoint"])
def test_classify_bad_input_is_one_line(checkpoint, tmp_path, what):
    ckpt, cwd = checkpoint
    junk = tmp_path / "junk.ply"
    junk.write_bytes(b"hello")
    args = {"missing checkpoint": [str(junk), "--checkpoint", str(tmp_path / "none.ckpt")],
            "not a ply": [str(junk), "--checkpoint", str(ckpt)],
            "not a checkpoint": [str(junk), "--checkpoint", str(junk)]}[what]
    p = run_cli(["classify", *args], cwd, cwd / "m.db")
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and p.stderr.startswith("scenebench: error:")

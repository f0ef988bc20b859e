"""`scenebench classify` on a checkpoint from a real run: a scan folder, a bare PLY, bad input."""
import numpy as np
import pytest
from plyfile import PlyData, PlyElement

from tests.conftest import fork_cli, run_cli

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
    p = fork_cli(["classify", str(path), "--checkpoint", str(ckpt)], cwd, cwd / "m.db")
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
    p = fork_cli(["classify", *args], cwd, cwd / "m.db")
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and p.stderr.startswith("scenebench: error:")


def _evaluated(ckpt, root) -> dict:
    """scene id -> probabilities of the checkpoint's evaluation (the path Table 1 takes)."""
    from benchmark.train.evaluate import evaluate_checkpoint

    [(_, rows, _)] = evaluate_checkpoint(ckpt, {"data_root": str(root), "num_workers": 0}, [{}])
    return {sid: np.array(p) for sid, _, p in rows}


def _voxel_checkpoint(tmp_path, seed: int = 3):
    """A ResNet14 (colour) checkpoint in the format the CLI writes (model settings as plain data)."""
    import torch

    from benchmark.train.checkpoints import instantiate as _instantiate

    spec = {"class_path": "models.lit.SceneClassifier",
            "init_args": {"backbone": {"class_path": "models.resnet14.ResNet14", "init_args": {"in_channels": 3}}}}
    torch.manual_seed(0)
    model = _instantiate(spec)
    path = tmp_path / "resnet14.ckpt"
    torch.save({"state_dict": model.state_dict(),
                "scenebench": {"model": spec, "data": {"input": "voxels", "voxel_size": 0.2, "use_color": True,
                                                       "num_points": None, "voxel_num_points": None, "seed": seed}}},
               path)
    return path


@pytest.mark.parametrize("kind", ["points", "voxels"])
def test_classify_gives_the_probabilities_of_the_evaluation(checkpoint, train_dataset, tmp_path, kind):
    """classify builds its input through the evaluation's own preprocessing (centred xy, the
    cached FPS prefix or the same voxel draw): same checkpoint, same scan, same probabilities."""
    from benchmark.train.classify import scan_probabilities

    ckpt = checkpoint[0] if kind == "points" else _voxel_checkpoint(tmp_path)
    evaluated = _evaluated(ckpt, train_dataset)
    assert len(evaluated) >= 10
    for sid in sorted(evaluated)[:6]:
        name, probs = scan_probabilities(train_dataset / "scans" / sid, ckpt)
        assert name == sid
        np.testing.assert_allclose(probs.numpy(), evaluated[sid], atol=2e-6, err_msg=sid)


def test_classify_input_is_centred_like_training(train_dataset):
    """The defect this guards against: a 6 x 4 m room reached the network shifted by (3, 2) m."""
    from benchmark.train.classify import model_input
    from datamodules.scannet import read_scan

    scan = read_scan(next(p for p in sorted((train_dataset / "scans").iterdir()) if p.is_dir()))
    sample = model_input(scan.xyz, scan.rgb, {"input": "points", "num_points": 256}, scan.scene_id)
    lo, hi = sample["xyz"][:, :2].min(0), sample["xyz"][:, :2].max(0)
    np.testing.assert_allclose((lo + hi) / 2, 0, atol=1e-5)
    assert sample["xyz"][:, 2].min() >= scan.xyz[:, 2].min() - 1e-6, "z untouched"

"""Evaluation-only runs: a trained checkpoint on edited evaluation scenes, and the test scans of a
split (labels withheld) in ScanNet's benchmark submission format."""
import shutil

import numpy as np
import pytest

from benchmark.train.evaluate import evaluate_checkpoint, submission_text
from datamodules.prepare import prepare
from datamodules.scannet import Scan, write_scan
from tests.conftest import make_room

pytestmark = pytest.mark.slow


def test_test_scans_are_predicted_in_submission_format(pointnet_checkpoint, train_dataset, tmp_path):
    ckpt, _ = pointnet_checkpoint
    root = tmp_path / "data"
    shutil.copytree(train_dataset / "scans", root / "scans")
    rng = np.random.default_rng(5)
    hidden = [f"scene09{i:02d}_00" for i in range(3)]
    for sid in hidden:  # ScanNet's test scans: no sceneType, no labels
        xyz, rgb, _ = make_room(rng, 13, 1200, size_class=0)
        write_scan(root / "scans" / sid, Scan(sid, xyz, rgb, np.zeros(len(xyz), np.int64), 0))
    assert prepare(root / "scans", root / "cache", workers=1, progress=False).ok
    data = {"data_root": str(root), "split": "rooms", "num_points": 256, "batch_size": 8}
    [(metrics, rows, test_rows)] = evaluate_checkpoint(ckpt, data, [{"crop_ratio": 1.0}], test=True)
    assert 0 <= metrics["val/acc"] <= 1 and rows
    assert sorted(r[0] for r in test_rows) == hidden and all(r[1] == 0 for r in test_rows)
    lines = submission_text(test_rows).splitlines()
    assert [ln.split()[0] for ln in lines] == hidden
    for ln, (_, _, p) in zip(lines, sorted(test_rows)):
        assert 1 <= int(ln.split()[1]) <= 21 and int(ln.split()[1]) == 1 + int(np.argmax(p))
    # without the flag (every study but Table 2) the test scans are left alone
    [(_, _, none)] = evaluate_checkpoint(ckpt, data, [{"crop_ratio": 1.0}])
    assert none == []

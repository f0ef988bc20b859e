"""`scenebench fit` under faults: SIGKILL mid-epoch and mid-checkpoint-write; each re-run continues,
and the run ends with the metrics and the predictions.csv of an uninterrupted one. Two
uninterrupted processes agree exactly too. (A full disk during a checkpoint write:
test_disk_full.py.)"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import mlflow
import pandas as pd
import pytest
import torch

from tests.conftest import fork_cli

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]
FIT = ["fit", "--profile", "smoke", "--config", "model/pointnet_xyz.yaml", "--data.num_points", "128",
       "--data.batch_size", "16", "--trainer.max_epochs", "2", "--experiment", "faults"]
FAULTS = "tests.reliability.faults"


def _args(root) -> list[str]:
    return FIT + ["--data.data_root", str(root)]


@pytest.fixture
def tmpdir_elsewhere(tmp_path):
    """TMPDIR on another file system than the run folder where there is one (/dev/shm), as on
    hosts whose /tmp is a tmpfs: a checkpoint staged there reaches the run folder by a copy."""
    shm = Path("/dev/shm")
    if not (shm.is_dir() and os.access(shm, os.W_OK) and shm.stat().st_dev != tmp_path.stat().st_dev):
        yield {}
        return
    d = Path(tempfile.mkdtemp(prefix="scenebench-test-", dir=shm))
    try:
        yield {"TMPDIR": str(d)}
    finally:
        shutil.rmtree(d, ignore_errors=True)


def _run(store: Path):
    mlflow.set_tracking_uri(f"sqlite:///{store}")
    runs = mlflow.search_runs(experiment_names=["faults"])
    assert len(runs) == 1, "every attempt continues the same MLflow run"
    return runs.iloc[0]


def _predictions(store: Path, dst: Path) -> bytes:
    run = _run(store)
    client = mlflow.tracking.MlflowClient(f"sqlite:///{store}")
    dst.mkdir(parents=True, exist_ok=True)
    return Path(client.download_artifacts(run["run_id"], "predictions.csv", str(dst))).read_bytes()


def _final(run) -> dict:
    return {k: (None if pd.isna(v) else v) for k, v in run.items()
            if k.startswith(("metrics.val/", "metrics.val_best/", "metrics.val_last/"))}


def _checkpoints_whole(run_dir: Path) -> dict[str, int]:
    """name -> epoch of every checkpoint; each must load completely."""
    out = {}
    for p in sorted(run_dir.glob("*.ckpt")):
        out[p.name] = torch.load(p, map_location="cpu", weights_only=True)["epoch"]
    return out


def _popen(root, cwd: Path, extra=()):
    env = dict(os.environ, MLFLOW_TRACKING_URI=f"sqlite:///{cwd / 'm.db'}", OMP_NUM_THREADS="1",
               PYTHONPATH=str(REPO))
    return subprocess.Popen([sys.executable, "-m", "benchmark.cli", *_args(root), *extra], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_kills_mid_epoch_and_mid_checkpoint_write_change_nothing(train_dataset, tmp_path, tmpdir_elsewhere):
    a, b, c = (tmp_path / n for n in "abc")
    for d in (a, b, c):
        d.mkdir()
    # two uninterrupted runs and the first faulty attempt, side by side
    procs = {"a": _popen(train_dataset, a), "c": _popen(train_dataset, c),
             "b": _popen(train_dataset, b, [f"--trainer.callbacks+={FAULTS}.KillMidEpoch"])}
    out = {k: p.communicate(timeout=600) for k, p in procs.items()}
    assert procs["a"].returncode == 0 and procs["c"].returncode == 0, out["a"][1][-3000:] + out["c"][1][-3000:]
    assert procs["b"].returncode == -9, out["b"][1][-3000:]
    run_dir = next(b.glob("runs/faults/*"))
    assert _checkpoints_whole(run_dir)["last.ckpt"] == 0, "killed in epoch 1: epoch 0's checkpoint remains"

    # killed half-way through writing epoch 1's checkpoints into the run folder
    killed = fork_cli(_args(train_dataset) + [f"--trainer.callbacks+={FAULTS}.KillMidCheckpointWrite"], b,
                      b / "m.db", extra_env=tmpdir_elsewhere)
    assert killed.returncode == -9, killed.stderr[-3000:]
    assert _checkpoints_whole(run_dir)["last.ckpt"] == 0, "the previous good checkpoint is intact"

    done = fork_cli(_args(train_dataset), b, b / "m.db")
    assert done.returncode == 0, done.stderr[-3000:]
    assert not [p for p in run_dir.iterdir() if p.name.endswith(".tmp")]
    assert _checkpoints_whole(run_dir)["last.ckpt"] > 0

    ra, rb, rc = _run(a / "m.db"), _run(b / "m.db"), _run(c / "m.db")
    assert rb["status"] == "FINISHED"
    assert _final(ra) == _final(rc), "same config and seed, two processes: identical metrics"
    assert _final(ra) == _final(rb), "killed twice: identical to the uninterrupted run"
    pa = _predictions(a / "m.db", tmp_path / "pa")
    assert pa == _predictions(c / "m.db", tmp_path / "pc"), "identical predictions.csv across processes"
    assert pa == _predictions(b / "m.db", tmp_path / "pb")

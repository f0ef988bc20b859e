"""Shared fixtures: small real data written in ScanNet's exact on-disk format by the tests."""
from __future__ import annotations

import os
import sys

import numpy as np
import pytest

from datamodules.scannet import NYU40_TRAIN_IDS, Scan, write_scan

os.environ.setdefault("MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR", "false")


def pytest_configure(config):
    """Each xdist worker gets its share of the cores, and so does every process it starts: torch's
    default (a thread per core in every worker) oversubscribes them, and an oversubscribed OpenMP
    pool spins (a multi-task test: 90 s instead of 40 beside one busy process). Before the test
    modules import torch; a thread count the caller set is kept."""
    if hasattr(config, "workerinput"):
        workers = int(config.workerinput["workercount"])
    elif getattr(config.option, "numprocesses", None):
        return  # the xdist controller, which runs no test (its workers inherit its environment)
    else:
        workers = 1
    os.environ.setdefault("OMP_NUM_THREADS", str(max(1, (os.cpu_count() or 1) // workers)))
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(int(os.environ["OMP_NUM_THREADS"]))


# The longest modules first (`make test` prints the slowest tests), the longest-processing-time
# rule: with --dist loadfile --no-loadscope-reorder xdist hands whole modules to the workers in
# collection order. By default it starts the modules with the most tests first, so the two-test
# smoke end-to-end module (about 10 minutes) started last and ran alone on one core at the end.
LONGEST_FIRST = ["tests/benchmark/test_table1_smoke.py", "tests/benchmark/train/test_training.py",
                 "tests/reliability/test_team_server.py", "tests/reliability/test_cluster.py",
                 "tests/perf/test_bench.py", "tests/reliability/test_concurrency.py",
                 "tests/models/test_multitask.py", "tests/reliability/test_runner_faults.py",
                 "tests/reliability/test_ui_browser.py", "tests/benchmark/report/test_dryrun.py",
                 "tests/reliability/test_fit_faults.py"]


def pytest_collection_modifyitems(session, config, items):
    def rank(item):
        path = item.nodeid.split("::")[0]
        return LONGEST_FIRST.index(path) if path in LONGEST_FIRST else len(LONGEST_FIRST)

    items.sort(key=rank)  # stable: the order within a module and among the others is kept


def make_room(rng: np.random.Generator, scene_type: int, n: int = 3000, size_class: int = 0):
    """A box room whose shape depends on its size class, with a floor, walls and one labelled object."""
    size = np.array([3.0 * 1.8 ** size_class, 3.0 * 1.3 ** size_class, 2.5])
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
            xyz, rgb, nyu = make_room(rng, t, n, size_class=s % len(types))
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


@pytest.fixture(scope="session")
def train_dataset(tmp_path_factory):
    """A prepared 96-scan, 4-type dataset that a model can learn in a few epochs."""
    from datamodules.prepare import prepare

    root = tmp_path_factory.mktemp("train")
    write_tiny_dataset(root, num_spaces=48, rescans=2, n=1200, seed=1)
    prepare(root / "scans", root / "cache", workers=1, progress=False)
    return root


@pytest.fixture(scope="session")
def pointnet_checkpoint(train_dataset, tmp_path_factory):
    """(best.ckpt, working dir) of a one-epoch PointNet (xyz) run on ``train_dataset``."""
    cwd = tmp_path_factory.mktemp("pointnet_run")
    p = fork_cli(["fit", "--profile", "smoke", "--config", "model/pointnet_xyz.yaml", "--data.data_root",
                  str(train_dataset), "--data.num_points", "256", "--trainer.max_epochs", "1", "--experiment", "c"],
                 cwd, cwd / "m.db")
    assert p.returncode == 0, p.stderr[-2000:]
    return next(cwd.glob("runs/c/*/best.ckpt")), cwd


def _cli_env(store, extra_env) -> dict[str, str]:
    """What a test's `scenebench` process runs with: its own MLflow store, one thread."""
    return {"MLFLOW_TRACKING_URI": f"sqlite:///{store}", "OMP_NUM_THREADS": "1", **(extra_env or {})}


def fork_cli(args, cwd, store, extra_env=None):
    """`scenebench ARGS` (fit, validate, report, classify) the way a runner starts its training
    runs: forked from this worker's forkserver (benchmark/run/fit_process.py), which imported
    Lightning, MLflow and pandas once, instead of about 11 s of imports in a new process.
    Returns CompletedProcess, like ``run_cli``."""
    import subprocess
    import tempfile
    from pathlib import Path

    from benchmark.run.fit_process import FitProcess

    fd, out = tempfile.mkstemp(suffix=".out")
    os.close(fd)
    try:
        proc = FitProcess(args, env=_cli_env(store, extra_env), cwd=cwd, stdout=out)
        err = "".join(proc.stderr)
        code = proc.wait()
        return subprocess.CompletedProcess(args, code, Path(out).read_text(errors="replace"), err)
    finally:
        os.unlink(out)


def run_cli(args, cwd, store, timeout=600, extra_env=None):
    """`scenebench ARGS` in a subprocess, with its own MLflow store; returns CompletedProcess."""
    import subprocess
    import sys
    from pathlib import Path

    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1]), **_cli_env(store, extra_env)}
    return subprocess.run([sys.executable, "-m", "benchmark.cli", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout, check=False)

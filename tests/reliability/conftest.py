"""A working directory that `scenebench run EXPERIMENT --profile smoke` accepts as is: a small
prepared dataset at the profile's data root, marked complete so it is not regenerated."""
from __future__ import annotations

import os
import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from tests.conftest import write_tiny_dataset

REPO = Path(__file__).resolve().parents[2]
PROFILE = "smoke"
# Four quick baseline rows (two runners share them in the concurrency and team-server tests).
BASELINES = [
    {"row": "oracle_10", "method": "oracle", "baseline": "class_histogram_oracle", "params": {"n_estimators": 10}},
    {"row": "oracle_20", "method": "oracle", "baseline": "class_histogram_oracle", "params": {"n_estimators": 20}},
    {"row": "colour_1nn", "method": "colour", "baseline": "colour_histogram"},
    {"row": "colour_3nn", "method": "colour", "baseline": "colour_histogram", "params": {"k": 3}},
]



def complete_marker() -> str:
    """The text benchmark.store.dataset.ensure_data writes once the profile's synthetic set is complete."""
    from benchmark.store.config import profile_settings
    from benchmark.store.dataset import complete_marker as marker
    from datamodules.synthetic import GENERATOR_VERSION

    return marker(profile_settings(PROFILE).get("synth") or {}, GENERATOR_VERSION)


@pytest.fixture(scope="session")
def smoke_data(tmp_path_factory) -> Path:
    from benchmark.store.config import profile_settings
    from datamodules.prepare import prepare

    root = tmp_path_factory.mktemp("smoke_data") / profile_settings(PROFILE)["data"]["data_root"]
    write_tiny_dataset(root, num_spaces=16, rescans=2, n=800, seed=2)
    (root / "scans" / ".complete").write_text(complete_marker())
    prepare(root / "scans", root / "cache", workers=1, progress=False)
    return root


@pytest.fixture
def smoke_cwd(smoke_data, tmp_path) -> Path:
    """A fresh working directory holding a copy of the dataset (mtimes kept: the cache stays valid)."""
    from benchmark.store.config import profile_settings

    cwd = tmp_path / "work"
    shutil.copytree(smoke_data, cwd / profile_settings(PROFILE)["data"]["data_root"])
    return cwd


def write_experiment(path: Path, name: str, rows: list[dict]) -> Path:
    path.write_text(yaml.safe_dump({"name": name, "rows": rows}, sort_keys=False))
    return path


def runner_env(tracking_uri: str, **extra) -> dict:
    return dict(os.environ, MLFLOW_TRACKING_URI=tracking_uri, OMP_NUM_THREADS="1", PYTHONPATH=str(REPO), **extra)


def start_runner(experiment: Path, cwd: Path, tracking_uri: str, prelude: str = "", args: tuple = (),
                 **env) -> subprocess.Popen:
    """`scenebench run EXPERIMENT --profile smoke [ARGS]` as its own process; ``prelude`` is Python run
    first (to inject a fault into the runner itself)."""
    code = f"{prelude}\nimport sys\nfrom benchmark.cli import main\nmain(sys.argv[1:])\n"
    return subprocess.Popen([sys.executable, "-c", code, "run", str(experiment), "--profile", PROFILE, *args], cwd=cwd,
                            env=runner_env(tracking_uri, **env), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def runs_in_store(db: Path) -> list[dict]:
    """Every run of a SQLite MLflow store with its row tag, status and metric keys (read directly),
    claims left out."""
    con = sqlite3.connect(db)
    try:
        # the runs that record work, not the runners' claims on it (benchmark/run/claims.py)
        rows = con.execute("select r.run_uuid, r.status, t.value from runs r left join tags t "
                           "on t.run_uuid = r.run_uuid and t.key = 'row' join experiments e "
                           "on e.experiment_id = r.experiment_id where e.name != 'scenebench-claims'").fetchall()
        metrics = con.execute("select run_uuid, key from latest_metrics").fetchall()
    finally:
        con.close()
    keys: dict[str, set] = {}
    for run_id, key in metrics:
        keys.setdefault(run_id, set()).add(key)
    return [{"run_id": r, "status": s, "row": row, "metrics": keys.get(r, set())} for r, s, row in rows]

"""The dry run (``--dry-run``, ``make table1 DRYRUN=1``): Table 1's rows through the real code path
for a few batches on a small set at the profile's density, in an MLflow experiment of their own,
and a table whose projections follow from the logged workload."""
from __future__ import annotations

import math
import subprocess
import sys

import pandas as pd
import pytest

from tests.reliability.conftest import runner_env

pytestmark = pytest.mark.slow

RUN = """
from benchmark.run.runner import run_experiment
raise SystemExit(run_experiment("table1", "smoke", only_rows={"colour_hist", "pointnet_xyz", "resnet14_xyz"}))
"""


def test_dry_run_of_table1_rows_and_its_projection(tmp_path):
    env = runner_env(f"sqlite:///{tmp_path / 'mlflow.db'}", SCENEBENCH_DRY_RUN="1")
    p = subprocess.run([sys.executable, "-c", RUN], cwd=tmp_path, env=env, capture_output=True, text=True,
                       timeout=900, check=False)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-3000:]
    assert "[table1-dryrun]" in p.stdout
    # the baselines on the dry run's handful of scans: said once, not at every classifier fit
    assert "unique classes is greater than 50%" not in p.stderr and p.stdout.count("note: the baselines train on") == 1
    from benchmark.store.config import dry_run_settings, profile_settings

    root = tmp_path / (profile_settings("smoke")["data"]["data_root"] + "-dryrun")
    scans = [d for d in (root / "scans").iterdir() if d.is_dir()]
    synth = dry_run_settings()["synth"]
    assert len(scans) == synth["scans"] + synth["test_scans"]  # the dry run's own small set, its test rooms too

    rep = subprocess.run([sys.executable, "-m", "benchmark.cli", "report", "table1", "--profile", "smoke",
                          "--dry-run"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300,
                         check=False)
    assert rep.returncode == 1 and "not finished:" in rep.stdout, rep.stdout[-2000:] + rep.stderr[-2000:]
    df = pd.read_csv(tmp_path / "results" / "smoke" / "table1_dryrun.csv").set_index("row")
    assert df.loc[["colour_hist", "pointnet_xyz", "resnet14_xyz"], "status"].eq("finished").all()
    assert df.loc["dgcnn_xyz", "status"] == "not run"
    md = (tmp_path / "results" / "smoke" / "table1_dryrun.md").read_text()
    assert "DRY RUN" in md.splitlines()[0]

    from mlflow.tracking import MlflowClient

    client = MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}")
    [run] = client.search_runs([client.get_experiment_by_name("table1-dryrun").experiment_id],
                               "tags.row = 'pointnet_xyz'")
    assert float(run.data.params["trainer.limit_train_batches"]) == 3 and run.data.params["trainer.max_epochs"] == "1"
    m = run.data.metrics
    assert m["workload/batches"] <= 3 and m["workload/batch_s"] > 0 and m["workload/peak_rss_gib"] > 0.1
    row = df.loc["pointnet_xyz"]
    smoke = profile_settings("smoke")
    batch, epochs = smoke["data"]["batch_size"], smoke["trainer"]["max_epochs"]
    val_every = smoke["trainer"].get("check_val_every_n_epoch", 1)
    epoch_s = (math.ceil(1201 / batch) * batch * m["workload/batch_s"] / m["workload/scenes_per_batch"]
               + 312 * m["workload/val_s_per_scene"] / val_every)
    assert row["epoch_h"] == pytest.approx(epoch_s / 3600, rel=1e-3, abs=1e-4)
    assert row["full_run_days"] == pytest.approx(epochs * epoch_s / 86400, rel=1e-3, abs=1e-4)
    assert df.loc["resnet14_xyz", "inputs"] == "voxels" and df.loc["resnet14_xyz", "inputs_per_scene"] > 0

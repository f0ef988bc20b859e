"""perf/budget.py: the projected cost of `make all-results` at this checkout's epochs, or at a
choice not made yet (``--times``), from a costs file written here."""
from __future__ import annotations

import gzip
import json

import pandas as pd
import pytest

from benchmark.experiments import costs
from benchmark.store.config import resolve
from benchmark.store.dataset import data_ref
from perf import budget


@pytest.fixture
def checkout(tmp_path, monkeypatch):
    """A working directory with a costs file for the two ResNet14 rows of Table 1, measured at
    the quick epochs: 100 s a run, of which 60 s training steps and 20 s validation."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")  # an empty store
    monkeypatch.setattr(budget.config, "configs_dir", budget.config.configs_dir)  # --times replaces it
    monkeypatch.setattr(budget.specs_module, "configs_dir", budget.specs_module.configs_dir)
    fingerprint = data_ref("quick").identity()["fingerprint"]
    epochs = float(resolve("quick", ["model/resnet14_xyz.yaml"])["trainer"]["max_epochs"])
    lines = [{"experiment": "table1", "row": row, "runs": 2, "seconds": 100.0, "device": costs.device_kind(),
              "matmul_gflops": float("nan"), "data": fingerprint, "train_steps_s": 60.0, "validation_s": 20.0,
              "epochs": epochs} for row in ("resnet14_xyz", "resnet14_color")]
    path = tmp_path / "results" / "quick" / "costs.csv"
    path.parent.mkdir(parents=True)
    pd.DataFrame(lines, columns=costs.COLUMNS).to_csv(path, index=False)
    return path


def test_the_projection_scales_training_and_validation_to_the_epochs_and_borrows_table1_for_the_doubling_test(
        checkout):
    quick = budget.project("quick", jobs=2)
    epochs = resolve("quick", ["model/resnet14_xyz.yaml"])["trainer"]["max_epochs"]
    assert quick["epochs"]["resnet14_xyz"] == epochs, "the measured epochs: nothing scaled"
    t1 = quick["experiments"]["table1"]
    assert t1["run_h"] == pytest.approx(4 * 100.0 / 3600), "2 rows x 2 seeds as measured"
    conv = quick["experiments"]["convergence"]  # twice the epochs; both seeds: no Table 1 runs to spread yet
    assert conv["runs"] == quick["experiments"]["table1"]["runs"] - 2 * 3, "the trained rows (not the 3 baselines), 2 seeds"
    assert conv["run_h"] == pytest.approx(4 * (100.0 + 80.0) / 3600)
    assert "resnet14_xyz" not in conv["no_estimate"] and "pointnet_xyz" in conv["no_estimate"]

    budget.with_epochs_times("quick", {"resnet14": 4}, checkout.parents[2])
    longer = budget.project("quick", jobs=2)
    assert longer["epochs"]["resnet14_xyz"] == 4 * epochs
    assert longer["experiments"]["table1"]["run_h"] == pytest.approx(4 * (100.0 + 3 * 80.0) / 3600)
    assert longer["experiments"]["convergence"]["run_h"] == pytest.approx(4 * (100.0 + 7 * 80.0) / 3600)
    assert longer["epochs"]["multitask_color"] == quick["epochs"]["multitask_color"], "only the network named"


def test_a_costs_file_without_epochs_takes_them_from_the_committed_records(checkout):
    table = pd.read_csv(checkout).drop(columns=["epochs"])
    table.to_csv(checkout, index=False)

    def record(name, epochs, run_s):
        path = checkout.parent / "records" / "table1" / "resnet14_xyz" / f"{name}.json.gz"
        path.parent.mkdir(parents=True, exist_ok=True)
        metrics = {costs.MAX_EPOCHS: {"value": [epochs]}, costs.RUN_S: {"value": [run_s]}}
        path.write_bytes(gzip.compress(json.dumps({"metrics": metrics}).encode()))

    record("seed0-0123", 8.0, 100.0)  # the runs costs.csv's 100 s were measured on
    filled = budget.cost_table("quick").set_index(["experiment", "row"])["epochs"]
    assert filled[("table1", "resnet14_xyz")] == 8.0
    assert pd.isna(filled[("table1", "resnet14_color")]), "no record: no scaling"
    record("seed0-4567", 32.0, 390.0)  # a regeneration's run at other epochs, beside the old one
    record("seed1-89ab", 32.0, 410.0)
    filled = budget.cost_table("quick").set_index(["experiment", "row"])["epochs"]
    assert filled[("table1", "resnet14_xyz")] == 8.0, "the epochs of the runs the line's cost is from"

"""The training system end to end: real Lightning Trainers, real MLflow stores, real kills."""
import json
import math

import mlflow
import pytest

from tests.conftest import run_cli

pytestmark = pytest.mark.slow

FIT = ["fit", "--profile", "smoke", "--config", "model/pointnet_xyz.yaml", "--data.num_points", "256",
       "--data.batch_size", "16", "--experiment", "unit"]


def _fit(root, cwd, store, epochs, *extra, **kw):
    return run_cli(FIT + ["--data.data_root", str(root), "--trainer.max_epochs", str(epochs), *extra], cwd, store, **kw)


def _runs(store, experiment="unit"):
    mlflow.set_tracking_uri(f"sqlite:///{store}")
    return mlflow.search_runs(experiment_names=[experiment], order_by=["attributes.start_time ASC"])


def _val_metrics(run):
    """Evaluation metrics with NaN (a class absent from val) made comparable."""
    return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in run.items()
            if k.startswith(("metrics.val/", "metrics.best/", "metrics.last/"))}


def test_fit_learns_and_records_everything(train_dataset, tmp_path):
    store = tmp_path / "mlflow.db"
    p = _fit(train_dataset, tmp_path, store, 10)
    assert p.returncode == 0, p.stderr[-3000:]
    runs = _runs(store)
    assert len(runs) == 1
    r = runs.iloc[0]
    assert r["status"] == "FINISHED"
    assert r["metrics.best/acc"] >= 0.6, "4 classes: chance is 0.25"  # trained, not just run
    for key in ("val/acc", "val/miou", "val/mrecall", "val/miou_authors", "last/acc", "best/epoch", "train/loss"):
        assert f"metrics.{key}" in r
    assert r["metrics.val/num_scans"] > 0
    for tag in ("experiment", "row", "profile", "seed", "config_hash", "git_commit", "git_dirty", "data_fingerprint",
                "torch_version", "lightning_version", "device", "params_m"):
        assert f"tags.{tag}" in r and r[f"tags.{tag}"] is not None, tag
    assert r["tags.profile"] == "smoke" and r["tags.seed"] == "0"
    assert abs(float(r["tags.params_m"]) - 0.68) / 0.68 < 0.01
    assert json.loads(r["params.data.augment.dropout.ratio"]) == 0.125
    client = mlflow.tracking.MlflowClient()
    arts = {a.path for a in client.list_artifacts(r["run_id"])}
    assert {"predictions.csv", "config.yaml", "confusion.png"} <= arts
    assert any(a.startswith(("best", "last")) for a in arts), arts
    import pandas as pd

    pred = pd.read_csv(client.download_artifacts(r["run_id"], "predictions.csv", str(tmp_path)))
    assert list(pred.columns[:3]) == ["scene_id", "target", "prediction"]
    assert [f"prob_{i}" for i in range(1, 22)] == list(pred.columns[3:])
    assert abs(pred[[f"prob_{i}" for i in range(1, 22)]].sum(axis=1) - 1).max() < 1e-4
    assert len(pred) == r["metrics.val/num_scans"]


def test_same_seed_same_numbers_and_kill_resume_equals_straight(train_dataset, tmp_path):
    a, b, c = (tmp_path / n for n in "abc")
    for d in (a, b, c):
        d.mkdir()
    assert _fit(train_dataset, a, a / "m.db", 2).returncode == 0
    assert _fit(train_dataset, c, c / "m.db", 2).returncode == 0
    # b: killed (SIGKILL) at the start of epoch 2, then resumed by the same command
    killed = _fit(train_dataset, b, b / "m.db", 2, "--trainer.callbacks+=tests.helpers.kill.KillAtEpochStart")
    assert killed.returncode != 0
    assert _runs(b / "m.db").iloc[0]["status"] == "RUNNING"
    resumed = _fit(train_dataset, b, b / "m.db", 2)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    ra, rb, rc = (_runs(d / "m.db") for d in (a, b, c))
    assert len(rb) == 1, "the resumed fit continues the same MLflow run"
    assert rb.iloc[0]["status"] == "FINISHED"
    ma, mb, mc = (_val_metrics(r.iloc[0]) for r in (ra, rb, rc))
    assert ma == mc, "same config and seed: identical metrics"
    assert ma == mb, "kill + resume: identical to the uninterrupted run"


def test_ddp_two_processes_evaluate_every_scan_once(train_dataset, tmp_path):
    store = tmp_path / "m.db"
    p = _fit(train_dataset, tmp_path, store, 1, "--trainer.strategy", "ddp", "--trainer.devices", "2",
             "--data.batch_size", "8")
    assert p.returncode == 0, p.stderr[-3000:]
    from datamodules.datamodule import ScanNetDataModule

    dm = ScanNetDataModule(data_root=str(train_dataset))
    dm.setup()
    r = _runs(store).iloc[0]
    assert r["metrics.val/num_scans"] == len(dm.splits["val"])
    assert r["status"] == "FINISHED"


@pytest.mark.parametrize("args, message", [
    (["--model.init_args.nonsense", "1"], "nonsense"),
    (["--trainer.max_epochs", "many"], "max_epochs"),
    (["--data.data_root", "/nonexistent/place"], "no scans/ folder"),
])
def test_bad_config_or_data_is_one_clear_error(train_dataset, tmp_path, args, message):
    store = tmp_path / "m.db"
    base = [a for a in FIT] + ["--data.data_root", str(train_dataset), "--trainer.max_epochs", "1"]
    p = run_cli(base + args, tmp_path, store)
    assert p.returncode != 0
    assert message in p.stderr
    assert "Traceback" not in p.stderr
    if store.exists():
        runs = _runs(store)
        assert (runs["status"] != "RUNNING").all() if len(runs) else True


def test_checkpoint_of_another_architecture_is_refused(train_dataset, tmp_path):
    store = tmp_path / "m.db"
    assert _fit(train_dataset, tmp_path, store, 1).returncode == 0
    ckpt = next(tmp_path.glob("runs/unit/*/last.ckpt"))
    p = run_cli(["validate", "--profile", "smoke", "--config", "model/pointnet_color.yaml", "--data.data_root",
                 str(train_dataset), "--ckpt_path", str(ckpt), "--experiment", "unit"], tmp_path, store)
    assert p.returncode == 2 and "another architecture" in p.stderr and "Traceback" not in p.stderr


@pytest.mark.parametrize("config, extra, epochs", [
    ("model/dgcnn_xyz.yaml", [], 8),
    # BatchNorm's running statistics (momentum 0.1) need about 60 steps to catch up with the
    # weights of a fast-learning PointNet++: before that, evaluation lags training by far.
    ("model/pointnet2_xyz.yaml", ["--config", "profile/smoke/pointnet2.yaml"], 16),
    ("model/resnet14_xyz.yaml", ["--data.voxel_size", "0.25"], 8),
    ("model/multitask_color.yaml", ["--config", "profile/smoke/multitask.yaml", "--data.voxel_size", "0.25"], 8),
])
def test_every_backbone_learns_on_small_data(train_dataset, tmp_path, config, extra, epochs):
    """A short smoke-sized fit of each network ends far above chance (4 room types: 0.25)."""
    store = tmp_path / "m.db"
    p = run_cli(["fit", "--profile", "smoke", "--config", config, *extra, "--data.data_root", str(train_dataset),
                 "--data.num_points", "256", "--trainer.max_epochs", str(epochs), "--experiment", "unit"],
                tmp_path, store)
    assert p.returncode == 0, p.stderr[-3000:]
    r = _runs(store).iloc[0]
    assert r["status"] == "FINISHED"
    assert r["metrics.best/acc"] >= 0.5, r["metrics.best/acc"]

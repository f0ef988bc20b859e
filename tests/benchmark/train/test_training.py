"""The training system end to end: real Lightning Trainers, real MLflow stores, real kills."""
import json
import math

import mlflow
import pytest

from tests.conftest import fork_cli, run_cli

pytestmark = pytest.mark.slow

FIT = ["fit", "--profile", "smoke", "--config", "model/pointnet_xyz.yaml", "--data.num_points", "256",
       "--data.batch_size", "16", "--experiment", "unit"]


def _fit(root, cwd, store, epochs, *extra, cli=fork_cli, **kw):
    """A fit forked as the runner forks it; ``cli=run_cli``: a new ``scenebench`` process, as a user types it."""
    return cli(FIT + ["--data.data_root", str(root), "--trainer.max_epochs", str(epochs), *extra], cwd, store, **kw)


def _runs(store, experiment="unit"):
    mlflow.set_tracking_uri(f"sqlite:///{store}")
    return mlflow.search_runs(experiment_names=[experiment], order_by=["attributes.start_time ASC"])


def _val_metrics(run):
    """Evaluation metrics with NaN (a class absent from val) made comparable."""
    return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in run.items()
            if k.startswith(("metrics.val/", "metrics.val_best/", "metrics.val_last/"))}


HELD = [f"scene{s:04d}_{r:02d}" for s in range(44, 48) for r in range(2)]  # a labelled test list: a room a type


def test_fit_learns_and_records_everything(train_dataset, tmp_path):
    listed = tmp_path / "held.txt"
    listed.write_text("\n".join(HELD) + "\n")
    store = tmp_path / "mlflow.db"
    p = _fit(train_dataset, tmp_path, store, 10, "--data.test_list", str(listed), cli=run_cli)
    assert p.returncode == 0, p.stderr[-3000:]
    runs = _runs(store)
    assert len(runs) == 1
    r = runs.iloc[0]
    assert r["status"] == "FINISHED"
    assert r["metrics.val_best/acc"] >= 0.6, "4 classes: chance is 0.25"  # trained, not just run
    for key in ("val/acc", "val/miou", "val/mrecall", "val/miou_authors", "val_last/acc", "val_best/epoch", "train/loss"):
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

    assert r["tags.run_dir"] == f"runs/unit/{r['tags.run_key']}-s0", "relative to the checkout: no machine's path"
    run_dir = tmp_path / r["tags.run_dir"]  # the fit ran in tmp_path
    assert (run_dir / "best.ckpt").is_file() and (run_dir / "last.ckpt").is_file()
    assert not any(a.endswith(".ckpt") or a.startswith(("best", "last", "model", "checkpoints")) for a in arts), \
        "checkpoints are stored once, in the run folder"
    # the headline numbers at top level, for MLflow's runs table; an experiment for model training
    assert r["metrics.acc"] == r["metrics.val_best/acc"] and r["metrics.best_epoch"] == r["metrics.val_best/epoch"] + 1
    assert abs(r["metrics.params_m"] - 0.68) / 0.68 < 0.01
    exp = client.get_experiment_by_name("unit")
    assert exp.tags.get("mlflow.experimentKind") == "custom_model_development"
    history = client.get_metric_history(r["run_id"], "val/acc")
    assert sorted(m.step for m in history) == list(range(len(history))), "per-epoch metrics at step = epoch"
    import pandas as pd

    from datamodules.scannet import SCENE_TYPES

    pred = pd.read_csv(client.download_artifacts(r["run_id"], "predictions.csv", str(tmp_path)))
    assert list(pred.columns[:3]) == ["scene_id", "target", "prediction"]
    assert [f"prob_{i}" for i in range(1, 22)] == list(pred.columns[3:24])
    assert list(pred.columns[24:]) == ["target_name", "prediction_name"]
    assert (pred["prediction_name"] == [SCENE_TYPES[p - 1] for p in pred["prediction"]]).all()
    assert abs(pred[[f"prob_{i}" for i in range(1, 22)]].sum(axis=1) - 1).max() < 1e-4
    assert len(pred) == r["metrics.val/num_scans"]
    # where the fit's time went (benchmark/train/timing.py): every part measured, together within the fit
    parts = {p: r[f"metrics.workload/time/{p}"] for p in ("train_steps", "validation", "test", "checkpoint",
                                                          "tracking", "other")}
    assert parts["train_steps"] > 0 and parts["validation"] > 0 and parts["checkpoint"] > 0 and parts["tracking"] > 0
    assert parts["test"] > 0, "the held-out test after the last epoch"
    assert sum(parts.values()) == pytest.approx(r["metrics.workload/time/fit"], rel=1e-6)
    assert r["metrics.workload/time/finalize"] >= 0
    assert "metrics.workload/time/startup" not in r, "a fit started by hand, not by a runner"
    _scored_once_at_the_best_checkpoint(r, client, train_dataset, listed, pred, tmp_path)


def _scored_once_at_the_best_checkpoint(r, client, root, listed, val, tmp_path):
    """The scans of the test list are neither trained nor validated on; after the last epoch the
    run scores them once with best.ckpt: test/* metrics, test_predictions.csv."""
    import pandas as pd
    import torch

    from benchmark.report.predictions import scores
    from benchmark.train.evaluate import evaluate_checkpoint
    from datamodules.datamodule import ScanNetDataModule

    assert r["metrics.test/num_scans"] == 8 and r["metrics.test_acc"] == r["metrics.test/acc"]
    test = pd.read_csv(client.download_artifacts(r["run_id"], "test_predictions.csv", str(tmp_path)))
    assert sorted(test["scene_id"]) == HELD and not set(HELD) & set(val["scene_id"])
    assert scores(test)[0] == pytest.approx(100 * r["metrics.test/acc"], abs=1e-4)
    dm = ScanNetDataModule(data_root=str(root), test_list=str(listed))
    dm.setup()
    assert not set(HELD) & set(dm.splits["train"])
    best = tmp_path / r["tags.run_dir"] / "best.ckpt"
    [(metrics, rows, _)] = evaluate_checkpoint(best, {"data_root": str(root), "test_list": str(listed),
                                                      "batch_size": 16}, [{}])
    again = {sid: p for sid, _, p in rows}
    probs = test[[f"prob_{i}" for i in range(1, 22)]].to_numpy()
    assert torch.allclose(torch.tensor([again[s] for s in test["scene_id"]], dtype=torch.float64),
                          torch.tensor(probs), atol=1e-6), "the test scores are the best checkpoint's"
    assert metrics["test/acc"] == pytest.approx(r["metrics.test/acc"])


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


@pytest.fixture(scope="module")
def odd_dataset(tmp_path_factory):
    """31 training and 9 validation scans (rooms split, val_fraction 0.2): odd for two processes."""
    from datamodules.prepare import prepare
    from tests.conftest import write_tiny_dataset

    root = tmp_path_factory.mktemp("odd")
    write_tiny_dataset(root, num_spaces=40, rescans=1, types=(2, 3, 13), n=800, seed=4)
    prepare(root / "scans", root / "cache", workers=1, progress=False)
    return root


def test_ddp_on_an_odd_split_finishes_and_evaluates_like_one_process(odd_dataset, tmp_path):
    """31 training scans, batch 16 on 2 processes: unpadded shards gave one rank 2 batches and the
    other 1 (a hang at the first gradient all-reduce the short rank never joins)."""
    import pandas as pd

    from datamodules.datamodule import ScanNetDataModule

    dm = ScanNetDataModule(data_root=str(odd_dataset), val_fraction=0.2)
    dm.setup()
    assert (len(dm.splits["train"]), len(dm.splits["val"])) == (31, 9)
    store = tmp_path / "m.db"
    split = ["--data.val_fraction", "0.2"]
    p = _fit(odd_dataset, tmp_path, store, 2, "--trainer.strategy", "ddp", "--trainer.devices", "2", *split,
             cli=run_cli, timeout=420)  # Lightning starts the second process by re-running the command line
    assert p.returncode == 0, p.stderr[-3000:]
    r = _runs(store).iloc[0]
    assert r["status"] == "FINISHED" and r["metrics.val/num_scans"] == 9
    client = mlflow.tracking.MlflowClient()
    pred = pd.read_csv(client.download_artifacts(r["run_id"], "predictions_last.csv", str(tmp_path)))
    assert sorted(pred["scene_id"]) == sorted(dm.splits["val"]), "every val scan once, no padding row"
    # the same weights evaluated by one process: the same numbers
    ckpt = next(tmp_path.glob("runs/unit/*/last.ckpt"))
    v = fork_cli(["validate", *FIT[1:], "--data.data_root", str(odd_dataset), *split, "--ckpt_path", str(ckpt)],
                 tmp_path, store)
    assert v.returncode == 0, v.stderr[-3000:]
    one = _runs(store).iloc[-1]
    assert one["tags.stage"] == "validate"
    for k in ("acc", "miou", "mrecall", "num_scans"):
        assert one[f"metrics.val/{k}"] == r[f"metrics.val_last/{k}"], k


@pytest.mark.parametrize("args, message", [
    (["--model.init_args.nonsense", "1"], "nonsense"),
    (["--trainer.max_epochs", "many"], "max_epochs"),
    (["--trainer.max_epochs", "-5"], "max_epochs must be"),
    (["--data.data_root", "/nonexistent/place"], "no scans/ folder"),
    (["--data.batch_size", "-3"], "batch_size must be"),
    (["--data.batch_size", "abc"], "batch_size"),
    (["--data.voxel_size", "0"], "voxel_size must be"),
    (["--data.val_fraction", "1.5"], "val_fraction must be"),
    (["--data.augment.dropout.ratio", "2"], "dropout.ratio must be"),
    (["--config", "model/nope.yaml"], "model/pointnet_xyz.yaml"),
    (["--effective_batch_size", "20"], "not a multiple of data.batch_size 16"),
])
def test_bad_config_or_data_is_one_clear_error(train_dataset, tmp_path, args, message, monkeypatch, capsys):
    """In this process (the entry point calls the same ``main``; a process start costs about 11 s
    of imports), except the first case, which goes through a real ``scenebench`` process."""
    store = tmp_path / "m.db"
    base = [a for a in FIT] + ["--data.data_root", str(train_dataset), "--trainer.max_epochs", "1"]
    if args[0] == "--model.init_args.nonsense":
        p = run_cli(base + args, tmp_path, store)
        code, stderr = p.returncode, p.stderr
    else:
        from benchmark.cli import main

        monkeypatch.chdir(tmp_path)
        monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{store}")
        with pytest.raises(SystemExit) as e:
            main(base + args)
        code, stderr = e.value.code, capsys.readouterr().err
    assert code == 2, stderr[-2000:]
    assert message in stderr
    assert "Traceback" not in stderr
    errors = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(errors) == 1 and errors[0].startswith("scenebench: error:"), errors
    if store.exists():
        assert len(_runs(store)) == 0, "checked before anything runs: no MLflow run left behind"


def test_effective_batch_size_accumulates_gradients(train_dataset, tmp_path):
    """The paper's batch of 16 on a device that holds 4: four batches per optimiser step."""
    store = tmp_path / "mlflow.db"
    p = _fit(train_dataset, tmp_path, store, 2, "--data.batch_size", "4", "--effective_batch_size", "16")
    assert p.returncode == 0, p.stderr[-3000:]
    r = _runs(store).iloc[0]
    assert r["params.trainer.accumulate_grad_batches"] == "4"
    assert r["metrics.workload/accumulate"] == 4 and r["metrics.workload/scenes_per_batch"] <= 4
    batches = r["metrics.workload/batches"]  # two epochs of batches of 4
    ckpt = __import__("torch").load(tmp_path / r["tags.run_dir"] / "last.ckpt", weights_only=False)
    assert ckpt["global_step"] == 2 * math.ceil(batches / 2 / 4), (ckpt["global_step"], batches)


def test_checkpoint_of_another_architecture_is_refused(train_dataset, tmp_path):
    store = tmp_path / "m.db"
    assert _fit(train_dataset, tmp_path, store, 1).returncode == 0
    ckpt = next(tmp_path.glob("runs/unit/*/last.ckpt"))
    p = fork_cli(["validate", "--profile", "smoke", "--config", "model/pointnet_color.yaml", "--data.data_root",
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
    p = fork_cli(["fit", "--profile", "smoke", "--config", config, *extra, "--data.data_root", str(train_dataset),
                  "--data.num_points", "256", "--trainer.max_epochs", str(epochs), "--experiment", "unit"],
                 tmp_path, store)
    assert p.returncode == 0, p.stderr[-3000:]
    r = _runs(store).iloc[0]
    assert r["status"] == "FINISHED"
    assert r["metrics.val_best/acc"] >= 0.5, r["metrics.val_best/acc"]

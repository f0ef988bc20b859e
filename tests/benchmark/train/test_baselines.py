"""Geometry-free baselines: features against hand-computed values, every baseline on a small
synthetic set (deterministic, above chance, oracle above colour), and the MLflow record."""
from __future__ import annotations

import argparse
import json

import lightning
import numpy as np
import pandas as pd
import pytest
import torch
from lightning import LightningModule

from benchmark.experiments.specs import RunSpec, finished_run
from benchmark.store.tracking import experiment_id
from benchmark.train import baselines as B
from benchmark.train import checkpoints
from datamodules.scannet import IGNORE, NUM_SCENE_TYPES, NUM_SEMANTIC_CLASSES, Scan, write_scan
from tests.conftest import make_room

TYPES = (2, 3, 13, 18)  # chance = 1/4 on the balanced val split
# Bathroom and bedroom share one colour distribution: colour can tell only three groups apart,
# the oracle's object labels (one class per type in make_room) tell all four.
PALETTE = {2: (200, 120, 60), 3: (200, 120, 60), 13: (60, 180, 90), 18: (70, 90, 210)}
CHANCE = 1 / len(TYPES)


def _write_dataset(root, num_spaces: int = 12, rescans: int = 2, n: int = 1500, seed: int = 0) -> dict[str, int]:
    rng = np.random.default_rng(seed)
    out = {}
    for s in range(num_spaces):
        t = TYPES[s % len(TYPES)]
        for r in range(rescans):
            sid = f"scene{s:04d}_{r:02d}"
            xyz, _, nyu = make_room(rng, t, n)
            rgb = np.clip(rng.normal(PALETTE[t], 40.0, (n, 3)), 0, 255).astype(np.uint8)
            write_scan(root / "scans" / sid, Scan(sid, xyz, rgb, np.zeros(n, np.int64), t), labels_nyu40=nyu)
            out[sid] = t
    return out


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    from datamodules.prepare import prepare

    root = tmp_path_factory.mktemp("baselines")
    types = _write_dataset(root)
    prepare(root / "scans", root / "cache", workers=1, progress=False)
    return root, types


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    """A temporary MLflow sqlite store; the working directory moves there so artifacts do too."""
    tmp = tmp_path_factory.mktemp("mlflow")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp}/mlflow.db")
        mp.chdir(tmp)
        yield tmp


def _data(root) -> dict:
    return B.data_settings("smoke", root)


# --- features ----------------------------------------------------------------------------------
def test_colour_histogram_matches_hand_computed_bins():
    # 10 bins of width 25.6 per channel: 25 -> bin 0, 26 -> 1, 51 -> 1, 52 -> 2, 128 -> 5, 200 -> 7.
    rgb = np.array([[0, 0, 0], [255, 255, 255], [25, 26, 128], [51, 52, 200]], dtype=np.uint8)
    expected = np.zeros(30)
    expected[[0, 9, 1]] = [2, 1, 1]  # red
    expected[[10, 19, 11, 12]] = 1  # green
    expected[[20, 29, 25, 27]] = 1  # blue
    h = B.colour_histogram(rgb)
    np.testing.assert_allclose(h, expected / 12)
    assert h.shape == (B.COLOUR_FEATURES,) and h.sum() == pytest.approx(1.0)


def test_class_histogram_skips_ignored_points_and_normalises():
    h = B.class_histogram(np.array([0, 0, 1, 19, IGNORE, 5], dtype=np.int16))
    expected = np.zeros(NUM_SEMANTIC_CLASSES)
    expected[[0, 1, 5, 19]] = [2 / 5, 1 / 5, 1 / 5, 1 / 5]
    np.testing.assert_allclose(h, expected)
    np.testing.assert_array_equal(B.class_histogram(np.full(4, IGNORE)), np.zeros(NUM_SEMANTIC_CLASSES))


def test_every_point_takes_its_voxels_label():
    xyz = np.array([[0.01, 0.01, 0.0], [0.09, 0.05, 0.02], [0.15, 0.0, 0.0], [0.31, 0.2, 0.0]], np.float32)
    reps = xyz[[1, 2, 3]]  # one representative per occupied 0.1 m voxel
    np.testing.assert_array_equal(B._label_by_voxel(xyz, reps, np.array([7, 3, 11]), 0.1), [7, 7, 3, 11])


def test_data_overrides_are_parsed_and_others_refused(tmp_path):
    data = B.data_settings("smoke", tmp_path, ["--data.split=paper", "--data.val_fraction", "0.5"])
    assert data["split"] == "paper" and data["val_fraction"] == 0.5 and data["data_root"] == str(tmp_path)
    assert data["num_points"] == B.data_settings("smoke", tmp_path)["num_points"], "the profile's other settings"
    with pytest.raises(B.BaselineError):
        B.data_settings("smoke", tmp_path, ["--model.lr=0.1"])


# --- the baselines on the synthetic set ------------------------------------------------------------
def test_split_is_the_datamodules(dataset):
    from datamodules.datamodule import ScanNetDataModule
    from datamodules.splits import shared_space_count

    root, types = dataset
    _cache, train, val, _test = B.make_split(_data(root))
    dm = ScanNetDataModule(data_root=str(root), split="rooms")
    dm.setup()
    assert (train, val) == (dm.splits["train"], dm.splits["val"])
    assert shared_space_count(train, val) == 0 and sorted(train + val) == sorted(types)
    assert {types[s] for s in val} == set(TYPES)


def test_a_labelled_test_list_is_scored_beside_validation(dataset, tmp_path):
    """The classifier fit on train scores val (the paper's protocol) and the held-out test scans."""
    root, types = dataset
    held = sorted(types)[-6:]
    listed = tmp_path / "held.txt"
    listed.write_text("\n".join(held) + "\n")
    data = {**_data(root), "test_list": str(listed)}
    _cache, train, val, test = B.make_split(data)
    assert test == held and not set(held) & set(train + val)
    r = B.evaluate_baseline("class_histogram_oracle", data, seed=3)
    assert [sid for sid, _, _ in r.test.rows] == held and r.settings["n_test"] == 6
    assert r.test.metrics["acc"] == pytest.approx(np.mean([int(np.argmax(p)) + 1 == t for _, t, p in r.test.rows]))
    assert B.evaluate_baseline("class_histogram_oracle", _data(root), seed=3).test is None


@pytest.mark.parametrize("name", ["colour_histogram", "class_histogram_oracle", "class_histogram_oracle_128"])
def test_baseline_is_deterministic_and_beats_chance(dataset, name):
    root, types = dataset
    a = B.evaluate_baseline(name, _data(root), seed=3)
    b = B.evaluate_baseline(name, _data(root), seed=3)
    np.testing.assert_equal(a.main.metrics, b.main.metrics)  # NaN (classes absent here) equals NaN
    assert a.main.rows == b.main.rows
    assert a.main.metrics["acc"] >= 2 * CHANCE
    n_val = a.settings["n_eval"]
    assert len(a.main.rows) == n_val and int(a.main.confusion.sum()) == n_val
    for sid, target, probs in a.main.rows:
        assert target == types[sid] and len(probs) == NUM_SCENE_TYPES and sum(probs) == pytest.approx(1.0)
    # accuracy from the rows agrees with the shared metric
    hits = np.mean([int(np.argmax(p)) + 1 == t for _, t, p in a.main.rows])
    assert a.main.metrics["acc"] == pytest.approx(hits)


def test_colour_is_compared_with_a_forest_and_the_oracle_beats_colour(dataset):
    root, _ = dataset
    colour = B.evaluate_baseline("colour_histogram", _data(root), seed=0)
    oracle = B.evaluate_baseline("class_histogram_oracle", _data(root), seed=0)
    assert colour.main.classifier == "knn" and set(colour.others) == {"rf"}
    assert colour.others["rf"].metrics["acc"] >= 2 * CHANCE
    assert oracle.main.classifier == "rf"
    # colour cannot separate the two types sharing a palette; the labels can
    assert colour.main.metrics["acc"] <= 0.8 < oracle.main.metrics["acc"]


def test_oracle_128_uses_the_fps_prefix(dataset):
    from datamodules.prepare import load_cached

    root, _ = dataset
    d = load_cached(root / "cache" / "scene0000_00.npz")
    full = B.class_histogram(d["sem"])
    sparse = B.class_histogram(d["sem"][d["fps"][:128]])
    assert not np.allclose(full, sparse)  # the prefix is a different sample of the labels
    r = B.evaluate_baseline("class_histogram_oracle_128", _data(root), seed=0)
    assert r.settings["num_points"] == 128


# --- predicted labels, with a stand-in for the multi-task network --------------------------------------
class OracleSegNet(LightningModule):
    """Same interface as MultiTaskSceneNet: forward(batch) -> (scene logits, per-point sem logits).
    It 'predicts' each point's ground truth (IGNORE -> class 0), so the mapping of voxel
    predictions back to the scan's points can be checked exactly."""

    def __init__(self, margin: float = 5.0):
        super().__init__()
        self.save_hyperparameters()
        self.bias = torch.nn.Parameter(torch.zeros(NUM_SEMANTIC_CLASSES))

    def forward(self, batch):
        sem = batch.sem.clamp(min=0)
        logits = torch.nn.functional.one_hot(sem, NUM_SEMANTIC_CLASSES).float() * self.hparams.margin + self.bias
        return torch.zeros(batch.batch_size, NUM_SCENE_TYPES), logits


def _save(model: LightningModule, path, hyper=None):
    torch.save({"state_dict": model.state_dict(), "hyper_parameters": hyper or dict(model.hparams),
                "pytorch-lightning_version": lightning.__version__}, path)
    return path


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    return _save(OracleSegNet(), tmp_path_factory.mktemp("ckpt") / "best.ckpt")


def test_predicted_labels_cover_every_point_by_voxel(dataset, checkpoint):
    from datamodules.prepare import load_cached

    root, _ = dataset
    ids = ["scene0000_00", "scene0001_01", "scene0002_00"]
    kw = {"data_root": str(root), "input": "voxels", "voxel_size": 0.1, "use_color": True, "batch_size": 2}
    labels = B.predict_semantic_labels(checkpoint, kw, ids, model_cls=OracleSegNet, device="cpu")
    assert sorted(labels) == sorted(ids)
    for sid in ids:
        d = load_cached(root / "cache" / f"{sid}.npz")
        truth = np.maximum(d["sem"].astype(np.int64), 0)
        assert labels[sid].shape == truth.shape
        assert np.mean(labels[sid] == truth) > 0.9  # voxels mix classes only where surfaces meet
    again = B.predict_semantic_labels(checkpoint, kw, ids[::-1], model_cls=OracleSegNet, device="cpu")
    assert all(np.array_equal(labels[s], again[s]) for s in ids)  # independent of order and batching

    sparse = B.predict_semantic_labels(checkpoint, {**kw, "input": "points"}, ids[:1], num_points=128,
                                       model_cls=OracleSegNet, device="cpu")
    d = load_cached(root / "cache" / f"{ids[0]}.npz")
    np.testing.assert_array_equal(sparse[ids[0]], np.maximum(d["sem"][d["fps"][:128]], 0))

    # a network trained on the first N FPS points (data.voxel_num_points) labels those N points
    prefix = B.predict_semantic_labels(checkpoint, {**kw, "voxel_num_points": 256}, ids[:1], model_cls=OracleSegNet,
                                       device="cpu")
    assert prefix[ids[0]].shape == (256,)
    assert np.mean(prefix[ids[0]] == np.maximum(d["sem"][d["fps"][:256]], 0)) > 0.9


def test_untrusted_checkpoint_with_pickled_objects_is_refused(tmp_path):
    path = _save(OracleSegNet(), tmp_path / "odd.ckpt", hyper={"margin": 5.0, "ns": argparse.Namespace(a=1)})
    with pytest.raises(B.BaselineError, match="trusted"):
        B.load_segmentation_model(path, OracleSegNet)
    assert isinstance(B.load_segmentation_model(path, OracleSegNet, trusted=True), OracleSegNet)


def test_segmentation_checkpoints_load_as_the_multitask_module():
    from models.multitask import MultiTaskSceneNet

    assert checkpoints._multitask_class() is MultiTaskSceneNet and issubclass(MultiTaskSceneNet, LightningModule)


# --- MLflow record -------------------------------------------------------------------------------
def _spec(row: str, baseline: str, experiment: str = "table1", **kw) -> RunSpec:
    return RunSpec(experiment=experiment, row=row, method=row, input="", seed=0, profile="smoke",
                   baseline=baseline, **kw)


def _predictions(client, run_id, tmp_path, name="predictions.csv") -> pd.DataFrame:
    return pd.read_csv(client.download_artifacts(run_id, name, str(tmp_path)))


def test_run_baseline_records_metrics_tags_and_predictions(dataset, store, tmp_path):
    from mlflow.tracking import MlflowClient

    root, types = dataset
    spec = _spec("colour_hist", "colour_histogram")
    run_id = B.run_baseline(spec, root)
    client = MlflowClient(f"sqlite:///{store}/mlflow.db")
    run = client.get_run(run_id)
    assert run.info.status == "FINISHED" and run.info.run_name == "colour_hist"
    assert finished_run(spec).info.run_id == run_id  # `scenebench run` will skip it
    tags = run.data.tags
    for k, v in {"experiment": "table1", "row": "colour_hist", "profile": "smoke", "seed": "0",
                 "run_key": spec.run_key, "params_m": "-", "baseline": "colour_histogram"}.items():
        assert tags[k] == v
    for k in ("config_hash", "git_commit", "git_dirty", "data_fingerprint", "torch_version"):
        assert tags[k] not in ("", None)
    assert tags["data_fingerprint"] != "none"
    m = run.data.metrics
    for k in ("acc", "miou", "mrecall", "miou_authors"):
        assert m[f"val_best/{k}"] == m[f"val_last/{k}"] == m[f"val/{k}"]
    assert m["val_best/acc"] >= 2 * CHANCE and "rf/acc" in m
    expected = B.evaluate_baseline("colour_histogram", _data(root), seed=0)
    assert m["val_best/acc"] == pytest.approx(expected.main.metrics["acc"])
    assert m["rf/acc"] == pytest.approx(expected.others["rf"].metrics["acc"])

    df = _predictions(client, run_id, tmp_path)
    assert list(df.columns) == ["scene_id", "target", "prediction"] + [f"prob_{i}" for i in range(1, 22)] + \
        ["target_name", "prediction_name"]
    assert len(df) == expected.settings["n_eval"]
    assert all(types[s] == t for s, t in zip(df.scene_id, df.target))
    assert (df.prediction == df[[f"prob_{i}" for i in range(1, 22)]].to_numpy().argmax(1) + 1).all()
    assert np.mean(df.prediction == df.target) == pytest.approx(m["val_best/acc"])
    names = {a.path for a in client.list_artifacts(run_id)}
    assert {"predictions.csv", "predictions_last.csv", "predictions_rf.csv", "config.yaml"} <= names
    assert "confusion.png" in names


def test_failing_baseline_is_marked_failed(dataset, store):
    from benchmark.store.tracking import find_runs

    root, _ = dataset
    spec = _spec("class_hist_pred", "class_histogram_predicted", experiment="no_multitask",
                 after=["multitask_color"])
    with pytest.raises(B.BaselineError, match="multitask_color"):
        B.run_baseline(spec, root)  # no finished multi-task run in this experiment
    runs = find_runs("no_multitask", run_key=spec.run_key)
    assert runs and runs[0].info.status == "FAILED" and finished_run(spec) is None



def test_predicted_baseline_reads_the_source_run_of_the_current_config(dataset, store, checkpoint, monkeypatch):
    """A row from run_specs knows its source's run key: an older finished run of the same row and
    seed (another config) is never read."""
    from mlflow.tracking import MlflowClient

    root, _ = dataset
    client = MlflowClient(f"sqlite:///{store}/mlflow.db")
    src = client.create_run(experiment_id(client, "table1"), run_name="multitask_color", tags={
        "row": "multitask_color", "profile": "smoke", "seed": "0", "run_key": "older0000000000",
        "run_dir": str(checkpoint.parent)})
    client.log_param(src.info.run_id, "data.input", "voxels")
    client.set_terminated(src.info.run_id, "FINISHED")
    monkeypatch.setattr(checkpoints, "_multitask_class", lambda: OracleSegNet)
    spec = _spec("class_hist_pred", "class_histogram_predicted", after=["multitask_color"],
                 after_keys={"multitask_color": "current00000000"})
    with pytest.raises(B.BaselineError, match="multitask_color"):
        B.run_baseline(spec, root)
    client.set_tag(src.info.run_id, "run_key", "current00000000")
    run = client.get_run(B.run_baseline(spec, root))
    assert run.info.status == "FINISHED" and run.data.tags["source_run_id"] == src.info.run_id

def test_predicted_baseline_uses_the_finished_multitask_run(dataset, store, checkpoint, monkeypatch, tmp_path):
    """A stand-in multi-task run (tags and config as the CLI logs them) feeds the predicted row."""
    from mlflow.tracking import MlflowClient

    root, _ = dataset
    client = MlflowClient(f"sqlite:///{store}/mlflow.db")
    exp = experiment_id(client, "table1")
    src = client.create_run(exp, run_name="multitask_color", tags={
        "row": "multitask_color", "profile": "smoke", "seed": "0", "run_dir": str(checkpoint.parent)})
    for k, v in {"input": "voxels", "voxel_size": 0.1, "use_color": True}.items():
        client.log_param(src.info.run_id, f"data.{k}", v if isinstance(v, str) else json.dumps(v))
    client.set_terminated(src.info.run_id, "FINISHED")
    monkeypatch.setattr(checkpoints, "_multitask_class", lambda: OracleSegNet)

    spec = _spec("class_hist_pred", "class_histogram_predicted", after=["multitask_color"])
    run = client.get_run(B.run_baseline(spec, root))
    assert run.info.status == "FINISHED" and finished_run(spec).info.run_id == run.info.run_id
    assert run.data.tags["source_run_id"] == src.info.run_id
    assert run.data.params["baseline.segmentation_input"] == "voxels"
    # labels from a (near) perfect segmentation: as good as the oracle
    oracle = B.evaluate_baseline("class_histogram_oracle", _data(root), seed=0)
    assert run.data.metrics["val_best/acc"] >= 2 * CHANCE
    assert run.data.metrics["val_best/acc"] >= oracle.main.metrics["acc"] - 0.15
    assert len(_predictions(client, run.info.run_id, tmp_path)) == oracle.settings["n_eval"]

    # the 128-point variant: same code path, a source row named in params, 128 FPS points
    spec128 = _spec("class_hist_pred_128", "class_histogram_predicted_128",
                    params={"source_row": "multitask_color"})
    run128 = client.get_run(B.run_baseline(spec128, root))
    assert run128.info.status == "FINISHED"
    assert run128.data.params["baseline.num_points"] == "128"
    assert run128.data.metrics["val_best/acc"] >= 2 * CHANCE


def test_a_baseline_whose_claim_was_lost_meanwhile_ends_failed_and_leaves_the_run_to_the_taker(dataset, store):
    from benchmark.run import claims
    from benchmark.run.runner import _baseline
    from benchmark.store.tracking import find_runs

    root, _ = dataset
    spec = _spec("colour_hist", "colour_histogram", experiment="lost_claim")
    held = claims.try_claim(spec.run_key)
    held.lost.set()  # as its heartbeat sets it on finding the claim expired and taken over
    assert not _baseline(spec, root, held=held)
    held.release(False)
    [run] = find_runs("lost_claim", run_key=spec.run_key)
    assert run.info.status == "FAILED" and finished_run(spec) is None
    taker = claims.try_claim(spec.run_key)
    assert _baseline(spec, root, held=taker)
    taker.release(True)
    assert finished_run(spec) is not None
    assert sorted(r.info.status for r in find_runs("lost_claim", run_key=spec.run_key)) == ["FAILED", "FINISHED"]

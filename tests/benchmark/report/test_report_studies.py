"""The reports (benchmark/report.py) on real MLflow SQLite stores filled with runs of known numbers:
Table 1's mean and std over seeds, the class-removal deltas, the sparsity table, and the crop study's
ratio 1.0 against the training run it evaluates."""
from __future__ import annotations

import math
import time

import numpy as np
import pandas as pd
import pytest
from mlflow.entities import Metric
from mlflow.tracking import MlflowClient

from benchmark.experiments.specs import run_specs
from benchmark.report import (
    PAPER_TABLE1,
    PAPER_TABLE2_RECALL,
    report_class_removal,
    report_convergence,
    report_sparsity,
    report_table1,
    study_frame,
    table1_frame,
)
from benchmark.store import tracking
from benchmark.store.dataset import DataRef
from datamodules.scannet import BENCHMARK_SCENE_TYPES, SHORT_NAMES

CLASSES = list(PAPER_TABLE2_RECALL)  # the 13 benchmark scene types, as the reports name them


@pytest.fixture
def store(tmp_path, monkeypatch):
    """A fresh SQLite store in tmp_path (artifacts under tmp_path/mlruns); returns its client."""
    monkeypatch.chdir(tmp_path)
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    return MlflowClient(uri)


def experiment_id(client, name: str) -> str:
    exp = client.get_experiment_by_name(name)
    return exp.experiment_id if exp is not None else client.create_experiment(name)


def log_run(client, spec, metrics: dict, *, status="FINISHED", start_time=None, params_m="-",
            predictions: pd.DataFrame | None = None, tmp=None) -> str:
    """One run of ``spec`` as `scenebench run` leaves it: its tags, metrics, predictions.csv, status."""
    run = client.create_run(experiment_id(client, spec.experiment), start_time=start_time, run_name=spec.row,
                            tags={"run_key": spec.run_key, "row": spec.row, "seed": str(spec.seed),
                                  "profile": spec.profile, "params_m": params_m})
    rid = run.info.run_id
    now = int(time.time() * 1000)
    client.log_batch(rid, metrics=[Metric(k, float(v), now, 0) for k, v in metrics.items()])
    if predictions is not None:
        path = tmp / f"{rid}" / "predictions.csv"
        path.parent.mkdir(parents=True)
        predictions.to_csv(path, index=False)
        client.log_artifact(rid, str(path))
    client.set_terminated(rid, status)
    return rid


def predictions(scene_ids: list[str], targets: list[int]) -> pd.DataFrame:
    df = pd.DataFrame({"scene_id": scene_ids, "target": targets, "prediction": targets})
    for j in range(1, 22):
        df[f"prob_{j}"] = [1.0 if j == t else 0.0 for t in targets]
    return df


# --- Table 1 -------------------------------------------------------------------------------------
TABLE1_YAML = """name: t1
rows:
  - {row: pointnet_xyz, method: PointNet, input: XYZ only, configs: [model/pointnet_xyz.yaml]}
  - {row: my_hist, method: My histogram, input: colour, baseline: colour_histogram}
  - {row: pointnet_color, method: PointNet, input: XYZ+colour, configs: [model/pointnet_color.yaml]}
seeds: {smoke: [0, 1, 2]}
"""
# pointnet_xyz, seeds 0, 1, 2: acc 52/61/73 %, mIoU 30/36/39 %, last-epoch acc 50/60/67 %
ACC, MIOU, LAST = [0.52, 0.61, 0.73], [0.30, 0.36, 0.39], [0.50, 0.60, 0.67]


@pytest.fixture
def table1_store(store, tmp_path):
    """pointnet_xyz: three seeds (plus an older superseded run, a newer FAILED run and the runs of
    another data set); my_hist: seed 1 only; pointnet_color: no run at all."""
    exp = tmp_path / "t1.yaml"
    exp.write_text(TABLE1_YAML)
    ref = DataRef("synthetic", tmp_path / "data")
    specs = {(s.row, s.seed): s for s in run_specs(str(exp), "smoke", data=ref.identity())}
    assert len(specs) == 9
    t0 = int(time.time() * 1000)
    ids = {}
    for seed in (0, 1, 2):
        spec = specs[("pointnet_xyz", seed)]
        if seed == 2:  # trained twice: the older run is superseded by the newer one
            log_run(store, spec, {"val_best/acc": 0.99, "val_best/miou": 0.99, "val_last/acc": 0.99}, start_time=t0 - 60_000,
                    params_m="0.68")
        ids[seed] = log_run(store, spec, {"val_best/acc": ACC[seed], "val_best/miou": MIOU[seed], "val_last/acc": LAST[seed]},
                            start_time=t0 + seed, params_m="0.68",
                            predictions=predictions([f"scene000{seed}_00", "scene0100_00"], [2, 18]) if seed == 0
                            else None, tmp=tmp_path / "art")
    log_run(store, specs[("pointnet_xyz", 0)], {"val_best/acc": 0.01, "val_best/miou": 0.01, "val_last/acc": 0.01},
            status="FAILED", start_time=t0 + 60_000, params_m="0.68")  # newest of its key, but failed
    ids["hist"] = log_run(store, specs[("my_hist", 1)], {"val_best/acc": 0.40, "val_best/miou": 0.25, "val_last/acc": 0.40},
                          start_time=t0)
    other = DataRef("scannet", tmp_path / "scannet").identity()  # the same rows on other data
    for s in run_specs(str(exp), "smoke", data=other):
        assert s.run_key != specs[(s.row, s.seed)].run_key, "the data's identity is part of the run key"
        log_run(store, s, {"val_best/acc": 0.05, "val_best/miou": 0.05, "val_last/acc": 0.05}, start_time=t0 + 1000,
                params_m="9.99")
    return exp, ref, ids


def test_table1_frame_mean_and_sample_std_over_seeds_in_percent(table1_store):
    exp, ref, ids = table1_store
    df = table1_frame(str(exp), "smoke", data=ref).set_index("row")
    assert list(df.index) == ["pointnet_xyz", "my_hist", "pointnet_color"], "the experiment's row order"
    pn = df.loc["pointnet_xyz"]
    assert pn["seeds"] == 3
    assert pn["acc"] == pytest.approx(62.0) and pn["miou"] == pytest.approx(35.0)
    assert pn["acc_std"] == pytest.approx(math.sqrt((10 ** 2 + 1 ** 2 + 11 ** 2) / 2))  # ddof=1: sqrt(111)
    assert pn["miou_std"] == pytest.approx(math.sqrt((5 ** 2 + 1 ** 2 + 4 ** 2) / 2))  # sqrt(21)
    assert pn["acc_last"] == pytest.approx(59.0)
    assert pn["params_m"] == pytest.approx(0.68)
    assert pn["run_ids"] == f"{ids[0]} {ids[1]} {ids[2]}", "one run per seed, in seed order, newest FINISHED"
    assert (pn["paper_acc"], pn["paper_miou"], pn["paper_params_m"]) == PAPER_TABLE1["pointnet_xyz"]
    assert (pn["method"], pn["input"]) == ("PointNet", "XYZ only")

    hist = df.loc["my_hist"]
    assert hist["seeds"] == 1 and hist["run_ids"] == ids["hist"]
    assert hist["acc"] == pytest.approx(40.0) and hist["miou"] == pytest.approx(25.0)
    assert math.isnan(hist["acc_std"]) and math.isnan(hist["miou_std"]), "no std of one seed"
    assert math.isnan(hist["params_m"]), "params_m '-' (a baseline) is no number"
    assert math.isnan(hist["paper_acc"]), "a row the paper does not have"

    none = df.loc["pointnet_color"]
    assert none["seeds"] == 0 and none["run_ids"] == ""
    assert all(math.isnan(none[c]) for c in ("acc", "miou", "acc_std", "miou_std", "acc_last", "params_m"))
    assert none["paper_acc"] == PAPER_TABLE1["pointnet_color"][0]


def test_table1_frame_reads_only_the_given_seeds(table1_store):
    exp, ref, ids = table1_store
    pn = table1_frame(str(exp), "smoke", seeds="0,2", data=ref).set_index("row").loc["pointnet_xyz"]
    assert pn["seeds"] == 2 and pn["run_ids"] == f"{ids[0]} {ids[2]}"
    assert pn["acc"] == pytest.approx(62.5) and pn["acc_std"] == pytest.approx(math.sqrt(2 * 10.5 ** 2))


def test_a_report_of_fewer_seeds_says_which_finished_seeds_it_leaves_out_and_how_to_keep_them(table1_store, tmp_path,
                                                                                              capsys):
    exp, ref, _ = table1_store
    assert report_table1(str(exp), "smoke", tmp_path / "results", seeds="0,2", data=ref) == 0
    out = capsys.readouterr().out
    assert ("note: t1: the finished runs of seed 1 (2 rows: my_hist, pointnet_xyz) are left out: this report reads "
            "seeds 0,2, and their prediction files are removed; `SEEDS=0,1,2` (--seeds 0,1,2) keeps them") in out, out
    assert report_table1(str(exp), "smoke", tmp_path / "results", data=ref) == 0
    assert "left out" not in capsys.readouterr().out, "the profile's seeds: nothing left out"


def test_table1_frame_of_other_data_reads_only_its_runs(table1_store, tmp_path):
    exp, _, _ = table1_store
    df = table1_frame(str(exp), "smoke", data=DataRef("scannet", tmp_path / "scannet")).set_index("row")
    assert list(df["seeds"]) == [3, 3, 3]
    assert np.allclose(df["acc"], 5.0) and np.allclose(df["params_m"], 9.99)


def test_report_table1_writes_the_tables_and_every_seeds_predictions(table1_store, tmp_path, capsys):
    exp, ref, ids = table1_store
    assert report_table1(str(exp), "smoke", tmp_path / "results", data=ref) == 0
    out = tmp_path / "results" / "smoke"
    csv = pd.read_csv(out / "table1.csv").set_index("row")
    assert list(csv.columns[:10]) == ["method", "input", "acc", "miou", "params_m", "acc_std", "miou_std",
                                      "seeds", "scored_on", "acc_last"], "no test scores: no val_* columns"
    assert csv.loc["pointnet_xyz", "scored_on"] == "val" and "validation, not test" in (out / "table1.md").read_text()
    assert csv.loc["pointnet_xyz", "acc"] == pytest.approx(62.0, abs=1e-4)
    assert csv.loc["pointnet_xyz", "acc_std"] == pytest.approx(math.sqrt(111), abs=1e-4)
    keys = " ".join(tracking.client().get_run(ids[k]).data.tags["run_key"] for k in range(3))
    assert "run_ids" not in csv and csv.loc["pointnet_xyz", "run_keys"] == keys, "runs by key: the same in every store"
    assert list(csv["seeds"]) == [3, 1, 0]
    assert csv.loc["pointnet_color", ["acc", "miou", "run_keys"]].isna().all(), "a row without runs: empty cells"
    md = (out / "table1.md").read_text()
    assert "62.0" in md and "10.5" in md and ids[0] not in md
    tex = (out / "table1.tex").read_text()
    assert "62.0" in tex and "\\begin{tabular}" in tex
    seeds = sorted(p.name for p in (out / "predictions" / "val" / "pointnet_xyz").iterdir())
    assert seeds == ["seed0.csv.gz"], "every seed's predictions: only seed 0's run logged a file"
    pred = pd.read_csv(out / "predictions" / "val" / "pointnet_xyz" / "seed0.csv.gz")
    pd.testing.assert_frame_equal(pred, predictions(["scene0000_00", "scene0100_00"], [2, 18]))
    assert not (out / "predictions" / "val" / "my_hist").exists(), "its run logged no predictions"
    printed = capsys.readouterr().out
    assert "my_hist: no predictions.csv" in printed and "rows without runs: pointnet_color" in printed
    assert printed.count("pointnet_xyz: no predictions.csv") == 2, "seeds 1 and 2 are named"


# --- class removal -------------------------------------------------------------------------------
SOURCE_YAML = """name: src
rows:
  - {row: pointnet_xyz, method: PointNet, input: XYZ only, configs: [model/pointnet_xyz.yaml]}
  - {row: resnet14_color, method: ResNet14, input: XYZ+colour, configs: [model/resnet14_color.yaml]}
  - {row: dgcnn_xyz, method: DGCNN, input: XYZ only, configs: [model/dgcnn_xyz.yaml]}
seeds: {smoke: [0, 1]}
"""
REMOVAL_YAML = """name: cr
source: {source}
rows:
  - {{row: pointnet_xyz, method: PointNet, input: XYZ only}}
  - {{row: resnet14_color, method: ResNet14, input: XYZ+colour}}
  - {{row: dgcnn_xyz, method: DGCNN, input: XYZ only}}
evaluate:
  key: data.remove_class
  values: {{smoke: [null, 0, 3], quick: [null, 1]}}
"""
# (model, removed class) -> per seed (acc, {class: recall}); every other class has recall 0.5
REMOVAL = {
    ("pointnet_xyz", None): [(0.80, {}), (0.70, {})],
    ("pointnet_xyz", 0): [(0.60, {"bathroom": 0.25}), (0.50, {"bathroom": 0.35})],
    ("pointnet_xyz", 3): [(0.85, {"kitchen": 0.60}), (0.75, {"kitchen": 0.60})],
    ("resnet14_color", None): [(0.90, {}), (0.90, {})],
    ("resnet14_color", 0): [(0.70, {"office": 0.0}), (0.80, {"office": 0.0})],
    ("resnet14_color", 3): [(0.90, {}), (0.80, {})],
    ("dgcnn_xyz", 0): [(0.30, {}), (0.30, {})],  # no run without removal: no delta to report
    ("dgcnn_xyz", 3): [(0.30, {}), (0.30, {})],
}


def test_class_removal_deltas_against_the_run_without_removal(store, tmp_path, capsys):
    (tmp_path / "src.yaml").write_text(SOURCE_YAML)
    exp = tmp_path / "cr.yaml"
    exp.write_text(REMOVAL_YAML.format(source=tmp_path / "src.yaml"))
    ref = DataRef("synthetic", tmp_path / "data")
    specs = run_specs(str(exp), "smoke", data=ref.identity())
    assert len(specs) == 3 * 2 * 3 and all(s.is_evaluation for s in specs)
    for s in specs:
        key = (s.params["source_row"], s.params["value"])
        if key not in REMOVAL:
            continue
        acc, recall = REMOVAL[key][s.seed]
        metrics = {"val/acc": acc, "val/miou": acc / 2, "val/iou/bathroom": 0.1,
                   **{f"val/recall/{c}": recall.get(c, 0.5) for c in CLASSES}}
        log_run(store, s, dict(sorted(metrics.items())))  # by name, as a store rebuilt by `import` holds them
    assert report_class_removal(str(exp), "smoke", tmp_path / "results", data=ref) == 0
    out = tmp_path / "results" / "smoke"
    res = pd.read_csv(out / "class_removal.csv")
    assert list(res.columns[:3]) == ["model", "removed_class", "acc_change"]
    assert list(res.columns[3:]) == [SHORT_NAMES[i] for i in BENCHMARK_SCENE_TYPES], "one recall change per scene type, in the benchmark's order; no IoU"
    assert list(zip(res["model"], res["removed_class"])) == [
        ("pointnet_xyz", "wall"), ("pointnet_xyz", "bed"), ("resnet14_color", "wall"), ("resnet14_color", "bed")]
    res = res.set_index(["model", "removed_class"])
    # acc: mean over the two seeds, minus that of the run without removal, in percentage points
    assert res["acc_change"].to_dict() == pytest.approx({
        ("pointnet_xyz", "wall"): 55 - 75, ("pointnet_xyz", "bed"): 80 - 75,
        ("resnet14_color", "wall"): 75 - 90, ("resnet14_color", "bed"): 85 - 90}, abs=1e-3)
    expected = pd.DataFrame(0.0, index=res.index, columns=CLASSES)
    expected.loc[("pointnet_xyz", "wall"), "bathroom"] = 100 * (0.30 - 0.5)
    expected.loc[("pointnet_xyz", "bed"), "kitchen"] = 100 * (0.60 - 0.5)
    expected.loc[("resnet14_color", "wall"), "office"] = 100 * (0.0 - 0.5)
    pd.testing.assert_frame_equal(res[CLASSES], expected, atol=1e-3)
    # heatmap cells: mean over the models; printed: mean |cell| = (10 + 25 + 5) / (2 x 13)
    assert f"mean absolute recall change: {40 / 26:.2f} pp" in capsys.readouterr().out
    assert (out / "class_removal.png").stat().st_size > 0
    report = store.get_experiment_by_name(f"{exp}-report")
    [run] = store.search_runs([report.experiment_id])
    assert run.info.status == "FINISHED"
    assert {a.path for a in store.list_artifacts(run.info.run_id)} == {"class_removal.csv", "class_removal.png",
                                                                         "findings.csv", "findings.md"}


# --- sparsity ------------------------------------------------------------------------------------
SPARSITY_YAML = """name: sp
rows:
  - {{row: pointnet2_xyz, method: PointNet++, input: XYZ only, configs: [model/pointnet2_xyz.yaml], vary_key: data.num_points}}
  - {{row: resnet14_xyz, method: ResNet14, input: XYZ only, configs: [model/resnet14_xyz.yaml], vary_key: data.voxel_num_points}}
vary: {{smoke: {values}}}
seeds: {{smoke: [0]}}
"""
# (row, points) -> val_best/acc, val_best/miou; None = all points
SPARSITY = {("pointnet2_xyz", 32): (0.40, 0.20), ("pointnet2_xyz", 128): (0.60, 0.45),
            ("pointnet2_xyz", None): (0.90, 0.70), ("resnet14_xyz", 32): (0.30, 0.10),
            ("resnet14_xyz", 128): (0.55, 0.40), ("resnet14_xyz", None): (0.80, 0.65)}


def _sparsity_store(client, tmp_path, data_root, values: str):
    exp = tmp_path / "sp.yaml"
    exp.write_text(SPARSITY_YAML.format(values=values))
    ref = DataRef("synthetic", data_root)
    ids = {}
    for s in run_specs(str(exp), "smoke", data=ref.identity()):
        acc, miou = SPARSITY[(s.params["base_row"], s.params["value"])]
        ids[(s.params["base_row"], s.params["value"])] = log_run(
            client, s, {"val_best/acc": acc, "val_best/miou": miou, "val_last/acc": acc / 2,
                        **{f"val_best/recall/{c}": acc for c in CLASSES}})
    return exp, ref, ids


def test_sparsity_table_by_model_then_points_with_full_for_all_points(store, tmp_path, tiny_dataset, capsys):
    exp, ref, ids = _sparsity_store(store, tmp_path, tiny_dataset[0], "[32, 128, null]")
    assert report_sparsity(str(exp), "smoke", tmp_path / "results", data=ref) == 0
    out = tmp_path / "results" / "smoke"
    sp = pd.read_csv(out / "sparsity.csv", dtype={"num_points": str})
    assert list(sp.columns) == ["method", "input", "num_points", "acc", "miou", "seeds", "run_keys"]
    assert list(zip(sp["method"], sp["num_points"])) == [
        ("PointNet++", "32"), ("PointNet++", "128"), ("PointNet++", "full"),
        ("ResNet14", "32"), ("ResNet14", "128"), ("ResNet14", "full")]
    for _, r in sp.iterrows():
        row = {"PointNet++": "pointnet2_xyz", "ResNet14": "resnet14_xyz"}[r["method"]]
        value = None if r["num_points"] == "full" else int(r["num_points"])
        acc, miou = SPARSITY[(row, value)]
        assert (r["acc"], r["miou"]) == pytest.approx((100 * acc, 100 * miou), abs=1e-4), (row, value)
        assert r["seeds"] == 1 and r["run_keys"] == store.get_run(ids[(row, value)]).data.tags["run_key"]
    for png in ("sparsity_curve.png", "sparsity_per_class.png", "point_density.png"):
        assert (out / png).stat().st_size > 0, png
    report = store.get_experiment_by_name(f"{exp}-report")
    [run] = store.search_runs([report.experiment_id])
    assert {a.path for a in store.list_artifacts(run.info.run_id)} == {
        "sparsity.csv", "sparsity_curve.png", "sparsity_per_class.png", "point_density.png", "findings.csv",
        "findings.md"}


def test_study_frame_keeps_the_experiments_order_of_values_with_all_points_first(store, tmp_path):
    """The table follows the YAML's order of values, the all-points (NaN) group included."""
    exp, ref, ids = _sparsity_store(store, tmp_path, tmp_path / "data", "[null, 32, 128]")
    df = study_frame(str(exp), "smoke", data=ref)
    assert [(m, None if pd.isna(v) else int(v)) for m, v in zip(df["model"], df["value"])] == [
        ("pointnet2_xyz", None), ("pointnet2_xyz", 32), ("pointnet2_xyz", 128),
        ("resnet14_xyz", None), ("resnet14_xyz", 32), ("resnet14_xyz", 128)]
    assert list(df["run_ids"]) == [ids[("pointnet2_xyz", None)], ids[("pointnet2_xyz", 32)],
                                   ids[("pointnet2_xyz", 128)], ids[("resnet14_xyz", None)],
                                   ids[("resnet14_xyz", 32)], ids[("resnet14_xyz", 128)]]
    assert list(df["acc"]) == pytest.approx([90, 40, 60, 80, 30, 55])


# --- crop ratio 1.0 is the training run's own evaluation ------------------------------------------
@pytest.mark.slow
def test_crop_ratio_one_reproduces_the_source_runs_metrics_and_predictions(pointnet_checkpoint, train_dataset,
                                                                           monkeypatch, tmp_path):
    from benchmark.train.evaluate import evaluate_checkpoint

    ckpt, cwd = pointnet_checkpoint
    monkeypatch.chdir(cwd)
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{cwd / 'm.db'}")
    client = MlflowClient(f"sqlite:///{cwd / 'm.db'}")
    [fit] = client.search_runs([client.get_experiment_by_name("c").experiment_id])
    assert fit.info.status == "FINISHED"
    source = pd.read_csv(client.download_artifacts(fit.info.run_id, "predictions.csv", str(tmp_path)))
    [(full, rows, _), (half, half_rows, _)] = evaluate_checkpoint(
        ckpt, {"data_root": str(train_dataset)}, [{"crop_ratio": 1.0}, {"crop_ratio": 0.5}])
    assert full["val/acc"] == pytest.approx(fit.data.metrics["val_best/acc"], abs=1e-6)
    assert full["val/miou"] == pytest.approx(fit.data.metrics["val_best/miou"], abs=1e-6)
    assert [r[0] for r in rows] == list(source["scene_id"])
    assert [int(r[1]) for r in rows] == list(source["target"])
    probs = np.array([r[2] for r in rows], dtype=np.float64)
    assert np.abs(probs - source[[f"prob_{j}" for j in range(1, 22)]].to_numpy()).max() <= 1e-6
    # half the xy extent: the same scenes, other inputs, other outputs
    assert [r[0] for r in half_rows] == [r[0] for r in rows]
    assert np.abs(np.array([r[2] for r in half_rows], dtype=np.float64) - probs).max() > 1e-3
    assert half != full


# --- beyond the paper ----------------------------------------------------------------------------
def test_pointnext_is_compared_with_pointnet2_by_the_seed_aware_interval(store, tmp_path):
    from benchmark.report.findings import beyond_the_paper, table1_runs, write_findings

    ref = DataRef("synthetic", tmp_path / "data")
    specs = {(s.row, s.seed): s for s in run_specs("table1", "quick", data=ref.identity())}
    scans, targets = [f"scene00{i:02d}_00" for i in range(8)], [1, 2, 3, 4, 5, 6, 7, 8]
    for seed in (0, 1):
        right = predictions(scans, targets)
        half = right.assign(prediction=[t if i % 2 else 21 for i, t in enumerate(targets)])
        log_run(store, specs[("pointnext_xyz", seed)], {"val_best/acc": 1.0}, predictions=right, tmp=tmp_path / "a")
        log_run(store, specs[("pointnet2_xyz", seed)], {"val_best/acc": 0.5}, predictions=half, tmp=tmp_path / "a")
    df = beyond_the_paper(table1_runs("quick", data=ref))
    assert df["comparison"].tolist() == ["PointNeXt-S - PointNet++, XYZ only"], "colour rows have no runs"
    line = df.iloc[0]
    assert line["d"] == pytest.approx(50.0) and line["ci_low"] <= 50.0 <= line["ci_high"] < 100
    assert "pointnext_xyz 100.0 ± 0.0 (2 seeds)" in line["ours"]
    [skipped] = beyond_the_paper(table1_runs("quick", data=ref), {"pointnext_xyz"}).to_dict("records")
    assert np.isnan(skipped["d"]) and skipped["ours"].startswith("not compared: pointnext_xyz undertrained")
    write_findings(pd.DataFrame(columns=["claim", "statement", "paper", "test", "ours", "d", "ci_low", "ci_high",
                                         "verdict"]), tmp_path, "quick", beyond=df)
    assert "## Beyond the paper" in (tmp_path / "findings.md").read_text()


# --- the claims ----------------------------------------------------------------------------------
def test_c1_ranks_the_multitask_net_among_the_networks_not_the_baselines(store, tmp_path):
    """The paper's multi-task net is "the best among these models": the networks. The oracle class
    histogram reads the ground-truth labels of the scan it classifies (an upper bound), so a run of
    it above the multi-task net leaves C1 to the networks."""
    from benchmark.report.findings import findings

    ref = DataRef("synthetic", tmp_path / "data")
    specs = {(s.row, s.seed): s for s in run_specs("table1", "quick", data=ref.identity())}
    scans = [f"scene{i:04d}_00" for i in range(40)]
    targets = [1 + i % 13 for i in range(40)]
    right = {"class_hist_oracle": 40, "multitask_color": 30, "dgcnn_color": 20, "resnet14_color": 10}
    for row, n in right.items():
        pred = predictions(scans, targets).assign(prediction=[t if i < n else 21 for i, t in enumerate(targets)])
        for seed in (0, 1):
            log_run(store, specs[(row, seed)], {"val_best/acc": n / 40}, predictions=pred, tmp=tmp_path / "a")
    df = findings("quick", data=ref).query("protocol == 'rooms'").set_index("claim")
    assert df.loc["C1", "d"] == pytest.approx(25.0), "against DGCNN colour (50 %), not the oracle (100 %)"
    assert df.loc["C1", "verdict"] == "holds" and df.loc["C1", "ci_low"] > 0
    assert df.loc["C2", "d"] == pytest.approx(50.0) and df.loc["C2", "verdict"] == "holds"
    assert df.loc["C7", "verdict"] == "not run", "no colour histogram run"
    assert df.loc["C8", "verdict"] == "not run"


def test_c11_is_the_seed_aware_interval_of_the_benchmark_types_recall_change(store, tmp_path):
    """C11 from the per-scan predictions of the class-removal evaluations: recall per benchmark scene
    type for a model with and without a class, |change| averaged, with the scans' and the seeds'
    uncertainty (the evaluations of one model share its seeds)."""
    from benchmark.report.findings import findings
    from datamodules.scannet import BENCHMARK_SCENE_TYPES

    ref = DataRef("synthetic", tmp_path / "data")
    specs = {(s.params["base_row"], s.params["value"], s.seed): s
             for s in run_specs("class-removal", "quick", data=ref.identity())}
    targets = [t for t in BENCHMARK_SCENE_TYPES for _ in range(2)] + [5, 5]  # type 5: not a benchmark type
    scans = [f"scene{i:04d}_00" for i in range(len(targets))]
    bath, kitchen, closet = targets.index(1), targets.index(8), targets.index(5)
    wrong = {None: {0: [], 1: []},
             0: {0: [bath, bath + 1, closet], 1: [bath, bath + 1, closet]},  # bathroom recall 100 -> 0
             1: {0: [kitchen], 1: []}}  # one kitchen scan wrong in one seed: kitchen recall 100 -> 75
    for value, by_seed in wrong.items():
        for seed, bad in by_seed.items():
            pred = predictions(scans, targets).assign(prediction=[21 if i in bad else t for i, t in enumerate(targets)])
            log_run(store, specs[("pointnet2_xyz", value, seed)], {"val/acc": 1 - len(bad) / len(targets)},
                    predictions=pred, tmp=tmp_path / "a")
    c11 = findings("quick", data=ref).query("protocol == 'rooms'").set_index("claim").loc["C11"]
    # 13 types x 2 removed classes; the closet scans change acc, not the benchmark recall
    assert c11["d"] == pytest.approx((100 + 25) / 26)
    assert c11["ci_low"] < c11["d"] < c11["ci_high"], "the drawn scans make each recall uncertain"
    assert c11["ours"].startswith("2 evaluations (1 models x 2 classes)")
    assert c11["ci_high"] > 5 and c11["verdict"] == "inconclusive", "two scans a type: too few to tell"


def test_a_studys_report_writes_the_protocol_table_that_table1s_report_writes(store, tmp_path):
    """Every report rewrites findings.md: a study's must compare the same numbers as Table 1's (each
    protocol's best-epoch validation), for every row that ran under both, not only the rows it reads
    learning curves of."""
    from benchmark.report import update_findings
    from benchmark.report.findings import BY_SCAN

    ref = DataRef("synthetic", tmp_path / "data")
    val = {("table1", "pointnet_xyz"): 0.60, ("table1", "dgcnn_xyz"): 0.70,
           (BY_SCAN, "pointnet_xyz"): 0.66, (BY_SCAN, "dgcnn_xyz"): 0.79}
    for exp in ("table1", BY_SCAN):
        for s in run_specs(exp, "quick", data=ref.identity()):
            if (exp, s.row) in val:
                acc = val[(exp, s.row)] + 0.01 * s.seed
                scans = predictions([f"scene{i:04d}_00" for i in range(4)], [1, 2, 3, 8])
                rid = log_run(store, s, {"val_best/acc": acc, "val_best/miou": acc / 2, "val_last/acc": acc,
                                         "test/acc": acc - 0.1, "test/miou": acc / 3},
                              predictions=scans, tmp=tmp_path / "art" / exp)
                test = tmp_path / "art" / exp / rid / "test_predictions.csv"
                scans.to_csv(test, index=False)
                store.log_artifact(rid, str(test))
    assert report_table1("table1", "quick", tmp_path / "t1", data=ref) == 0
    update_findings("quick", tmp_path, None, ref)  # as sparsity's, crop's, ... reports call it
    from_table1 = (tmp_path / "t1" / "quick" / "findings.md").read_text()
    assert (tmp_path / "findings.md").read_text() == from_table1
    lines = [" ".join(x.split()) for x in from_table1.split("## Protocol")[1].split("##")[0].splitlines()]
    # rooms: the mean of seeds 0 and 1; scans: seed 0's validation (its test would read 10 lower)
    assert "| DGCNN | XYZ only | 70.5 | 0.7 | 79.0 | - | 8.5 |" in lines
    assert "| PointNet | XYZ only | 60.5 | 0.7 | 66.0 | - | 5.5 |" in lines


def test_the_doubling_test_gives_table1_its_gain_and_verdict_and_the_findings_name_what_rests_on_it(store, tmp_path):
    """Doubled runs 0.5 pp (PointNet) and 3 pp (DGCNN, both seeds: its seeds spread by 2 pp) above the
    rows' own runs of the same seed: PointNet converged, DGCNN not, and C3 (which reads DGCNN) says so."""
    ref = DataRef("synthetic", tmp_path / "data")
    own = {"pointnet_xyz": [0.600, 0.605], "dgcnn_xyz": [0.700, 0.720]}
    gain = {"pointnet_xyz": 0.005, "dgcnn_xyz": 0.03}

    def log(spec, acc, sub):
        scans = predictions([f"scene{i:04d}_00" for i in range(4)], [1, 2, 3, 8])
        rid = log_run(store, spec, {"val_best/acc": acc, "val_best/miou": acc / 2, "val_last/acc": acc,
                                    "test/acc": acc - 0.1, "test/miou": acc / 3}, predictions=scans,
                      tmp=tmp_path / "art" / sub)
        test = tmp_path / "art" / sub / rid / "test_predictions.csv"
        scans.to_csv(test, index=False)
        store.log_artifact(rid, str(test))

    for s in run_specs("table1", "quick", data=ref.identity()):
        if s.row in own:
            log(s, own[s.row][s.seed], "t1")
    doubled = run_specs("convergence", "quick", data=ref.identity())
    assert sorted((s.row, s.seed) for s in doubled if s.row in own) == [("dgcnn_xyz", 0), ("dgcnn_xyz", 1),
                                                                         ("pointnet_xyz", 0)], \
        "a second seed only where the row's own seeds spread by more than 1 pp"
    assert next(s for s in doubled if s.row == "dgcnn_xyz").config["trainer"]["max_epochs"] == 48, "24 doubled"
    for s in doubled:
        if s.row in own:
            log(s, own[s.row][s.seed] + gain[s.row], "conv")
    assert report_convergence("convergence", "quick", tmp_path / "r", data=ref) == 0
    out = tmp_path / "r" / "quick"
    df = pd.read_csv(out / "table1.csv").set_index("row")
    assert list(df.columns[list(df.columns).index("undertrained") + 1:][:3]) == ["doubling_gain", "doubling_seeds",
                                                                               "converged"]
    assert df.loc["pointnet_xyz", "doubling_gain"] == pytest.approx(0.5) and df.loc["pointnet_xyz", "converged"]
    assert df.loc["dgcnn_xyz", "doubling_gain"] == pytest.approx(3.0) and not df.loc["dgcnn_xyz", "converged"]
    assert df.loc["dgcnn_xyz", "doubling_seeds"] == 2 and df.loc["pointnet_xyz", "doubling_seeds"] == 1
    assert df["converged"].isna().sum() == len(df) - 2, "rows the test did not double: empty"
    assert "twice the epochs" in (out / "table1.md").read_text()
    md = (out / "findings.md").read_text()
    c3 = md.split("## C3")[1].split("## ")[0]
    assert "rests on rows not converged (the doubling test gained 1 pp or more): dgcnn_xyz" in c3
    assert "not converged" not in md.split("## C4")[1].split("## ")[0], "C4 reads PointNet only"
    for split in ("val", "test"):
        assert (out / "predictions" / split / "convergence" / "dgcnn_xyz" / "seed1.csv.gz").is_file()
    assert report_table1("table1", "quick", tmp_path / "r", data=ref) == 0
    assert (out / "predictions" / "val" / "convergence" / "pointnet_xyz" / "seed0.csv.gz").is_file(), \
        "Table 1's report keeps the doubling test's files"

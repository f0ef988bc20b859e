"""`make table1 PROFILE=smoke` end to end (the commands the Makefile runs, runners side by side as
its default JOBS=2) on a fresh data dir, then every other experiment and report on that store."""
import re
import sqlite3

import numpy as np
import pandas as pd
import pytest

from benchmark.experiments.costs import SPLIT
from benchmark.report import PAPER_TABLE1
from tests.conftest import fork_cli, run_cli

pytestmark = pytest.mark.slow

COLUMNS = ["row", "method", "input", "acc", "miou", "params_m", "acc_std", "miou_std", "seeds", "scored_on", "val_acc",
           "val_acc_std", "val_miou", "acc_last"]


@pytest.fixture(scope="module")
def smoke_table1(tmp_path_factory):
    """Table 1 trained once for this module: (working dir, store, output of the first `run`)."""
    cwd = tmp_path_factory.mktemp("e2e")
    store = cwd / "mlflow.db"
    first = run_cli(["run", "table1", "--profile", "smoke", "--jobs", "2"], cwd, store, timeout=1800)
    assert first.returncode == 0, first.stdout[-3000:] + first.stderr[-3000:]
    return cwd, store, first


def test_table1_smoke_end_to_end_then_nothing_to_train(smoke_table1):
    tmp_path, store, first = smoke_table1
    trained = [ln for ln in first.stdout.splitlines() if "] training " in ln]
    assert len(trained) == len(set(trained)) == 9, "each deep row trained once by the two runners"
    lines = first.stdout.splitlines()
    start = next(i for i, ln in enumerate(lines) if "] training " in ln or "] baseline " in ln)
    assert "[table1] 12 runs to train (0 finished): no estimate (no measured costs in results/smoke/costs.csv)" \
        in lines[:start], "the estimate's line comes before the first run, and says why there is none"
    assert "RuntimeWarning" not in first.stderr, first.stderr[-2000:]
    bars = first.stderr.count("prepare:   0%")  # a bar redraws itself with carriage returns
    assert bars <= 1, "the cache is built once; runners and runs that find it current show no bar"
    rep = run_cli(["report", "table1", "--profile", "smoke"], tmp_path, store)
    assert rep.returncode == 0, rep.stderr[-3000:]
    out = tmp_path / "results" / "smoke"
    df = pd.read_csv(out / "table1.csv")
    assert list(df.columns[: len(COLUMNS)]) == COLUMNS and "run_keys" in df.columns and "run_ids" not in df
    assert list(df["row"]) == list(PAPER_TABLE1), "the paper's rows, in the paper's order"
    assert (df["seeds"] == 1).all()
    assert (df["scored_on"] == "test").all(), "every row scored on the held-out test rooms"
    assert df["acc"].between(0, 100).all() and df["miou"].between(0, 100).all()
    assert df["val_acc"].between(0, 100).all() and (df["acc"] != df["val_acc"]).any()
    deep = df[df["params_m"].notna()]
    assert len(deep) == 9
    for _, r in deep.iterrows():
        assert abs(r["params_m"] - PAPER_TABLE1[r["row"]][2]) / PAPER_TABLE1[r["row"]][2] < 0.01, r["row"]
    test_ids = set((tmp_path / "data" / "smoke" / "test_scans.txt").read_text().split())
    assert len(test_ids) == 40
    for row in df["row"]:
        pred = pd.read_csv(out / "predictions" / "val" / row / "seed0.csv.gz")
        assert list(pred.columns[:3]) == ["scene_id", "target", "prediction"] and len(pred) > 0
        test = pd.read_csv(out / "predictions" / "test" / row / "seed0.csv.gz")
        assert set(test["scene_id"]) == test_ids and not test_ids & set(pred["scene_id"]), row
    md = (out / "table1.md").read_text()
    assert md.count("\n") >= 14 and "SMOKE PROFILE" in md and "pipeline check" in md, "smoke is not results"
    assert "\\begin{tabular}" in (out / "table1.tex").read_text()
    assert {"late_gain", "seg_miou"} <= set(df.columns) and df["seg_miou"].notna().sum() == 1, "multi-task only"
    assert (out / "learning_curves.png").stat().st_size > 0
    both = pd.read_csv(out / "findings.csv")
    assert list(both["claim"]) == [f"C{i}" for i in range(1, 12) for _ in range(2)], "a line per claim and protocol"
    assert list(both["protocol"][:2]) == ["rooms", "by_scan"]
    assert (both.query("protocol == 'by_scan'")["verdict"] == "not run").all(), "no by-scan runs yet"
    findings = both.query("protocol == 'rooms'")
    assert set(findings["verdict"]) <= {"holds", "does not hold", "inconclusive", "not run"}
    assert (findings.set_index("claim").loc[["C8", "C9", "C10", "C11"], "verdict"] == "not run").all()
    ran = findings.set_index("claim").loc[["C1", "C2", "C3", "C4", "C5", "C6", "C7"]]
    # smoke trains one seed a row: the seeds' part of the uncertainty is unknown, so no interval
    assert (ran["verdict"] == "inconclusive").all() and ran["d"].notna().all() and ran["ci_low"].isna().all()
    assert ran["ours"].str.endswith("(one seed a row: no seed variance, no interval)").all()
    pairs = pd.read_csv(out / "compare.csv")
    assert len(pairs) == 12 * 11 // 2 and (pairs["protocol"] == "rooms").all(), "every pair of rows once"
    assert list(pairs["a"][:2]) == [next(iter(PAPER_TABLE1))] * 2 and list(pairs["b"][:2]) == list(PAPER_TABLE1)[1:3]
    assert set(pairs["verdict"]) == {"no detectable difference"}, "one seed a row: no interval, no verdict"
    assert (out / "compare.png").stat().st_size > 0 and "## held-out test rooms" in (out / "compare.md").read_text()
    tables = {p.name: p.read_bytes() for p in out.glob("table1.*")}
    recorded = {p: p.read_bytes() for p in (out / "records").rglob("*.json.gz")}
    assert len(recorded) == 12, "a record of every finished run"
    _imported_elsewhere(tmp_path, out)

    runs_before = _all_runs(store)
    second = fork_cli(["run", "table1", "--profile", "smoke"], tmp_path, store)
    assert second.returncode == 0
    assert "training" not in second.stdout and "baseline " not in second.stdout, "all runs found finished"
    assert "prepare" not in second.stderr, second.stderr[-2000:]
    assert fork_cli(["report", "table1", "--profile", "smoke"], tmp_path, store).returncode == 0
    assert {p.name: p.read_bytes() for p in out.glob("table1.*")} == tables
    assert {p: p.read_bytes() for p in (out / "records").rglob("*.json.gz")} == recorded, "written once"
    assert _all_runs(store) == runs_before, "a rerun that trains nothing, and its report, add no MLflow run"
    assert _report_runs(store, "table1") == 1
    costs = pd.read_csv(out / "costs.csv")
    assert len(costs[costs["experiment"] == "table1"]) == 12 and (costs["seconds"] > 0).all()
    deep = costs.set_index("row").loc[["pointnet_xyz", "multitask_color"]]
    split = deep[[f"{p}_s" for p in SPLIT]]
    assert (deep["train_steps_s"] > 0).all() and (deep["startup_s"] > 0).all()
    assert (split.sum(axis=1) - deep["seconds"]).abs().max() < 1.0, "the parts add up to the run's seconds (0.1 s each)"
    assert costs["runner_startup_s"].notna().sum() == 2, "each of the two runners' first run records its start-up"

    by_scan = run_cli(["run", "table1-by-scan", "--profile", "smoke"], tmp_path, store, timeout=1800)
    assert by_scan.returncode == 0, by_scan.stdout[-2000:] + by_scan.stderr[-3000:]
    assert fork_cli(["report", "table1", "--profile", "smoke"], tmp_path, store).returncode == 0
    scans = pd.read_csv(out / "table1_by_scan.csv").set_index("row")
    assert scans.loc[["colour_hist", "pointnet_xyz"], "seeds"].tolist() == [1, 1]
    assert "by-scan split inflates" in (out / "findings.md").read_text()
    pairs = pd.read_csv(out / "compare.csv")
    assert (pairs["protocol"] == "by_scan").sum() == 1, "the by-scan protocol's pair of its two rows"
    assert (scans.loc[["colour_hist", "pointnet_xyz"], "scored_on"] == "val").all(), "its own validation"
    assert scans.loc[["colour_hist", "pointnet_xyz"], "test_acc"].notna().all()
    assert sorted(p.name for p in (out / "predictions" / "by_scan").iterdir()) == ["colour_hist", "pointnet_xyz"]
    both = pd.read_csv(out / "findings.csv").set_index(["claim", "protocol"])
    assert both.loc[("C4", "by_scan"), "verdict"] == "not run", "smoke's by-scan split has PointNet xyz only"
    assert both.loc[("C8", "by_scan"), "ours"] == "the studies run on the room-disjoint split only"


def _imported_elsewhere(cwd, out) -> None:
    """The records alone rebuild the benchmark: a bare working folder with results/ only (no data:
    a fresh clone), `import` into its new store, then the report (which makes the data, whose
    fingerprint the run keys hash) writes the same table1.csv and findings.csv, byte for byte,
    `status` finds every run, and `run` trains nothing; a second import adds nothing."""
    import shutil

    bare = cwd / "bare"
    shutil.copytree(out, bare / "results" / "smoke")
    store = bare / "mlflow.db"
    first = fork_cli(["import", "--profile", "smoke"], bare, store)
    assert first.returncode == 0 and "12 runs imported, 0 already in the store" in first.stdout, first.stderr[-2000:]
    again = fork_cli(["import", "--profile", "smoke"], bare, store)
    assert "0 runs imported, 12 already in the store" in again.stdout
    assert _all_runs(store) == 12
    assert not (bare / "data").exists()
    report = fork_cli(["report", "table1", "--profile", "smoke"], bare, store)
    assert report.returncode == 0, report.stderr[-2000:]
    for name in ("table1.csv", "findings.csv", "costs.csv"):
        assert (bare / "results" / "smoke" / name).read_bytes() == (out / name).read_bytes(), name
    status = fork_cli(["status", "table1", "--profile", "smoke"], bare, store)
    assert "table1 (smoke): 12 finished" in status.stdout, status.stdout[-1500:]
    run = fork_cli(["run", "table1", "--profile", "smoke"], bare, store)
    assert run.returncode == 0 and "12/12 runs already finished: nothing to train" in run.stdout, run.stdout
    con = sqlite3.connect(store)
    try:
        pct = con.execute("select count(*) from latest_metrics where key = 'acc_pct/test'").fetchone()[0]
    finally:
        con.close()
    assert pct == 12, "the runs table's test accuracy in %, for every run"


def _all_runs(store) -> int:
    con = sqlite3.connect(store)
    try:
        return con.execute("select count(*) from runs").fetchone()[0]
    finally:
        con.close()


def _report_runs(store, experiment: str) -> int:
    con = sqlite3.connect(store)
    try:
        return con.execute("select count(*) from runs r join experiments e on e.experiment_id = r.experiment_id "
                           "where e.name = ? and r.status = 'FINISHED'", (f"{experiment}-report",)).fetchone()[0]
    finally:
        con.close()


STUDIES = {
    "crop-curve": ["crop.csv", "crop_curve.png"],
    "class-removal": ["class_removal.csv", "class_removal.png"],
    "table2": ["table2.csv", "table2.md", "table2.tex"],
    "figures": ["confusion_matrix.png", "hard_samples.png", "scene_type_distribution.png", "example_scenes.png"],
    "sparsity-curve": ["sparsity.csv", "sparsity_curve.png", "sparsity_per_class.png", "point_density.png"],
    "class-histograms-128": ["class_histograms_128.csv", "class_histograms_128.md", "class_histograms_128.tex"],
}
TRAINS_ITS_OWN = ("sparsity-curve", "class-histograms-128")


def test_every_study_runs_and_reports_from_the_table1_store(smoke_table1):
    """The other make targets on Table 1's store: evaluation-only studies reuse its models (nothing
    retrained), the sparsity study trains its own; every output file is written and logged."""
    cwd, store, _ = smoke_table1
    out = cwd / "results" / "smoke"
    for name, files in STUDIES.items():
        if name in TRAINS_ITS_OWN:  # one runner, a process of its own (Table 1's run above had two)
            run = run_cli(["run", name, "--profile", "smoke"], cwd, store, timeout=1800)
        else:  # evaluation only: one process, forked (its imports done) as the reports are
            run = fork_cli(["run", name, "--profile", "smoke", "--jobs", "2"], cwd, store)
        assert run.returncode == 0, name + run.stdout[-2000:] + run.stderr[-3000:]
        if name not in TRAINS_ITS_OWN:
            assert "] training " not in run.stdout, f"{name} reuses Table 1's trained models"
        rep = fork_cli(["report", name, "--profile", "smoke"], cwd, store)
        assert rep.returncode == 0 and "Traceback" not in rep.stderr, name + rep.stderr[-3000:]
        for f in files:
            assert (out / f).stat().st_size > 0, f
        assert _report_runs(store, name) == 1, f"{name}: figures and tables logged to one MLflow report run"
    assert (out / "findings.md").stat().st_size > 0, "every study's report rewrites the findings"

    crop = pd.read_csv(out / "crop.csv")
    assert sorted(crop["crop_ratio"].unique()) == [0.5, 1.0] and crop["acc"].between(0, 100).all()
    assert set(crop["method"]) == {"PointNet++", "ResNet14"}
    removal = pd.read_csv(out / "class_removal.csv")
    assert set(removal["removed_class"]) == {"wall", "bed"} and len(removal) == 4  # 2 models x 2 classes
    assert removal["acc_change"].between(-100, 100).all()
    t2 = pd.read_csv(out / "table2.csv")
    assert len(t2) == 3 and {"bathroom", "kitchen", "avg recall", "mIoU"} <= set(t2.columns)
    assert t2.loc[0, ["bathroom", "kitchen", "office"]].between(0, 1).all()
    h128 = pd.read_csv(out / "class_histograms_128.csv")
    assert len(h128) == 3 and h128["acc"].between(0, 100).all()
    c9 = pd.read_csv(out / "findings.csv").query("protocol == 'rooms'").set_index("claim").loc["C9"]
    assert c9["verdict"] != "not run" and "class_hist_pred_128" in c9["ours"]
    sp = pd.read_csv(out / "sparsity.csv")
    assert len(sp) == 4 and sorted(sp["num_points"].astype(int).unique()) == [32, 128]
    assert sp["acc"].between(0, 100).all()
    _recomputed_from_files_alone(out)


RECOMPUTE = """
import sys
sys.modules["mlflow"] = None  # no store: any use of MLflow fails
from pathlib import Path
from benchmark.report.findings import findings
from benchmark.report.predictions import FilesSource, table1_from_files
out = Path(sys.argv[1])
table1_from_files(out).to_csv(out / "recomputed_table1.csv", index=False)
table1_from_files(out, split="val").to_csv(out / "recomputed_table1_val.csv", index=False)
findings("smoke", source=FilesSource(out)).to_csv(out / "recomputed_findings.csv", index=False, float_format="%.2f")
"""


def _recomputed_from_files_alone(out):
    """table1.csv's numbers and findings.csv, again from results/smoke/predictions/ with MLflow
    unimportable: the files under results/ are enough."""
    import subprocess
    import sys

    from tests.reliability.conftest import REPO

    done = subprocess.run([sys.executable, "-c", RECOMPUTE, str(out)], cwd=out, capture_output=True, text=True,
                          env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(REPO)}, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    table = pd.read_csv(out / "table1.csv").set_index("row")
    again = pd.read_csv(out / "recomputed_table1.csv").set_index("row")
    assert sorted(again.index) == sorted(table[table["seeds"] > 0].index)
    val = pd.read_csv(out / "recomputed_table1_val.csv").set_index("row")
    for ours, files, col in [*((c, again, c) for c in ("acc", "miou", "acc_std", "miou_std", "seeds")),
                             ("val_acc", val, "acc"), ("val_miou", val, "miou"), ("val_acc_std", val, "acc_std")]:
        a, b = table.loc[files.index, ours].to_numpy(float), files[col].to_numpy(float)
        assert np.allclose(a, b, atol=0.002, equal_nan=True), (ours, a, b)  # 4 decimals; the metrics are float32
    report = pd.read_csv(out / "findings.csv", dtype=str, keep_default_na=False)
    files = pd.read_csv(out / "recomputed_findings.csv", dtype=str, keep_default_na=False)
    cols = ["claim", "protocol", "ours", "d", "ci_low", "ci_high", "se_seed", "se_scan", "verdict"]
    assert report[cols].equals(files[cols]), pd.concat([report[cols], files[cols]], axis=1).to_string()


def test_a_committed_row_retrained_from_a_fresh_store_gives_the_same_bytes(smoke_table1):
    """`make reproduce ROW=pointnet_xyz SEED=0 PROFILE=smoke` against the files the report wrote:
    a new store, new run folders, the same data; identical predictions, exit 0, the store untouched.
    The estimate printed before the retraining is costs.csv's (the run's cost and the runner's
    start-up) rescaled by this machine's matmul probe: within a factor of two of that line. It is not
    held to the retraining's own wall time, which depends on what else shares the cores then and
    when the cost was measured (three test workers on two cores: 26 s against an estimate of 58)."""
    cwd, store, _ = smoke_table1
    before = _all_runs(store)
    done = run_cli(["reproduce", "pointnet_xyz", "--seed", "0", "--profile", "smoke"], cwd, store, timeout=900)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    lines = [ln for ln in done.stdout.splitlines() if ln.endswith(": identical")]
    assert {ln.split("/predictions/")[1].split("/")[0] for ln in lines} == {"test", "val"}, done.stdout[-2000:]
    took = re.search(r"reproduce: pointnet_xyz seed 0: identical after (\d+) s on .* cores", done.stdout)
    assert took, done.stdout[-2000:]
    [eta] = [ln for ln in done.stdout.splitlines() if "runs to train" in ln or "run to train" in ln]
    m = re.fullmatch(r"\[table1\] 1 run to train \(0 finished\): about (\d+) s with JOBS=1 on this machine", eta)
    assert m, eta
    costs = pd.read_csv(cwd / "results" / "smoke" / "costs.csv").query("experiment == 'table1'")
    committed = float(costs.loc[costs["row"] == "pointnet_xyz", "seconds"].iloc[0])
    committed += float(costs["runner_startup_s"].median())
    assert committed / 2 <= int(m.group(1)) <= 2 * committed, (eta, committed)
    assert _all_runs(store) == before, "the committed store is not written"

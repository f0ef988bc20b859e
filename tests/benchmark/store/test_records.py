"""Run records (benchmark/store/records.py) on real SQLite stores: a finished run written to a record and
imported into a fresh store comes back whole (params, tags, every metric point, artifacts, times),
once; bad records are one line each and import nothing of themselves."""
from __future__ import annotations

import gzip
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from mlflow.entities import Metric, Param
from mlflow.tracking import MlflowClient

from benchmark.experiments.specs import RunSpec
from benchmark.store import records, tracking
from models.metrics import plot_confusion
from tests.conftest import fork_cli

T0 = 1_700_000_000_000  # ms: the runs' start, kept by the import


def _predictions(n: int, seed: int) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    target = rng.integers(1, 22, n)
    pred = np.where(rng.random(n) < 0.5, target, rng.integers(1, 22, n))
    df = pd.DataFrame({"scene_id": [f"scene{i:04d}_00" for i in range(n)], "target": target, "prediction": pred})
    for j in range(1, 22):
        df[f"prob_{j}"] = np.round((pred == j) * 0.9 + 0.005, 6)
    return df


class Spec(RunSpec):
    """A RunSpec with a given run key (the records module reads only experiment, row, seed and key)."""

    key: str = ""

    @property
    def run_key(self) -> str:  # type: ignore[override]
        return self.key


def spec(row: str, key: str, seed: int = 0) -> Spec:
    s = Spec(experiment="exp", row=row, method=row, input="", seed=seed, profile="smoke")
    s.key = key
    return s


def log_trained_run(c: MlflowClient, tmp: Path, row: str, key: str, seed: int = 0, start: int = T0,
                    out_dir: Path | None = None, draw: int | None = None, scans: int = 30) -> str:
    """A run as a fit leaves it: tags, params, a metric history over epochs, predictions, a confusion
    PNG drawn from them, a config and a binary file; its predictions also under out_dir/predictions/."""
    exp = tracking.experiment_id(c, "exp")
    rid = c.create_run(exp, start_time=start, run_name=row, tags={
        "run_key": key, "row": row, "seed": str(seed), "profile": "smoke", "experiment": "exp",
        "data_fingerprint": "fp", "stage": "fit"}).info.run_id
    c.log_batch(rid, params=[Param("model.lr", "0.001"), Param("data.num_points", "128")])
    c.log_batch(rid, metrics=[Metric(k, v + e, start + 1000 * e, e) for e in range(3)
                              for k, v in (("val/acc", 0.25), ("train/loss", 2.5))]
                + [Metric("test/acc", 0.5, start + 5000, 2), Metric("odd", float("nan"), start, 0)])
    art = tmp / rid
    art.mkdir(parents=True)
    pred = _predictions(scans, seed + ord(row[0]) if draw is None else draw)
    pred.to_csv(art / "predictions.csv", index=False)
    pred.iloc[::-1].to_csv(art / "test_predictions.csv", index=False)
    cm = np.zeros((21, 21), dtype=np.int64)
    np.add.at(cm, (pred["target"] - 1, pred["prediction"] - 1), 1)
    plot_confusion(cm, art / "confusion.png")
    (art / "config.yaml").write_text("model:\n  lr: 0.001\n")
    (art / "weights.bin").write_bytes(bytes(range(256)))
    c.log_artifacts(rid, str(art))
    c.set_terminated(rid, "FINISHED", end_time=start + 60_000)
    if out_dir is not None:  # what the report's write_predictions leaves
        dest = out_dir / "predictions" / "val" / row / f"seed{seed}.csv.gz"
        dest.parent.mkdir(parents=True, exist_ok=True)
        dest.write_bytes(gzip.compress((art / "predictions.csv").read_bytes(), mtime=0))
    return rid


@pytest.fixture
def stores(tmp_path, monkeypatch):
    """(source client, target uri, results dir): a store with two trained runs and their records."""
    monkeypatch.chdir(tmp_path)
    src = f"sqlite:///{tmp_path / 'src.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", src)
    c = MlflowClient(src)
    out = tmp_path / "results" / "smoke"
    ids = {row: log_trained_run(c, tmp_path / "art", row, f"key{row}", out_dir=out) for row in ("a", "b")}
    written = records.write_records([spec("a", "keya"), spec("b", "keyb"), spec("c", "keyc")], out)
    assert len(written) == 2, "a record a finished run; none for a run not trained"
    return c, f"sqlite:///{tmp_path / 'dst.db'}", out, ids, written


def _history(c, rid, key):
    return [(m.step, m.value, m.timestamp) for m in c.get_metric_history(rid, key)]


def test_a_record_imports_into_a_fresh_store_whole_and_once(stores, monkeypatch, tmp_path):
    c, dst, out, ids, written = stores
    rec = json.loads(gzip.decompress(written[0].read_bytes()))
    kinds = {name: next(k for k in ("same_as", "figure", "text", "base64") if k in a)
             for name, a in rec["artifacts"].items()}
    assert kinds == {"predictions.csv": "same_as", "confusion.png": "figure", "test_predictions.csv": "text",
                     "config.yaml": "text", "weights.bin": "base64"}, "the same bytes are not stored twice"
    assert written[0] == out / "records" / "exp" / "a" / "seed0-keya.json.gz"

    monkeypatch.setenv("MLFLOW_TRACKING_URI", dst)
    first = records.import_records(out, "smoke")
    assert (first.imported, first.skipped, first.failed) == (2, 0, 0)
    d = MlflowClient(dst)
    [exp] = [e for e in d.search_experiments() if e.name == "exp"]
    assert tracking.VIEW_TAG in exp.tags, "the suite's runs-table view"
    runs = {r.data.tags["row"]: r for r in d.search_runs([exp.experiment_id])}
    for row, rid in ids.items():
        old, new = c.get_run(rid), runs[row]
        assert new.info.run_id != rid and new.info.status == "FINISHED"
        assert (new.info.start_time, new.info.end_time) == (old.info.start_time, old.info.end_time)
        assert new.data.params == old.data.params
        assert {k: v for k, v in new.data.tags.items() if k != records.IMPORTED_FROM} == old.data.tags
        assert new.data.tags[records.IMPORTED_FROM] == rid
        for key in old.data.metrics:
            got, want = _history(d, new.info.run_id, key), _history(c, rid, key)
            assert len(got) == len(want) and all(
                g[0] == w[0] and g[2] == w[2] and (g[1] == w[1] or np.isnan(g[1]) and np.isnan(w[1]))
                for g, w in zip(got, want, strict=True)), key
        for name in ("predictions.csv", "test_predictions.csv", "confusion.png", "config.yaml", "weights.bin"):
            a = Path(c.download_artifacts(rid, name, str(tmp_path / "o" / row)))
            b = Path(d.download_artifacts(new.info.run_id, name, str(tmp_path / "n" / row)))
            assert a.read_bytes() == b.read_bytes(), name
    again = records.import_records(out, "smoke")
    assert (again.imported, again.skipped) == (0, 2), "idempotent"
    assert len(d.search_runs([exp.experiment_id])) == 2


def test_records_are_written_once_and_one_per_run_key(stores, tmp_path):
    c, _, out, _, written = stores
    before = {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in written}
    log_trained_run(c, tmp_path / "art2", "a", "keya", start=T0 + 10**6)  # a retry of the same key, newer
    assert records.write_records([spec("a", "keya"), spec("b", "keyb")], out) == []
    assert {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in written} == before, "never rewritten"
    assert len(list((out / "records" / "exp" / "a").iterdir())) == 1


def test_bad_records_are_one_line_each_and_the_good_ones_import(stores, tmp_path):
    _, dst, _, _, written = stores
    good, victim = written
    corrupt = victim.with_name("seed1-keyx.json.gz")
    corrupt.write_bytes(b"\x1f\x8b not really gzip")
    truncated = victim.with_name("seed2-keyy.json.gz")
    truncated.write_bytes(victim.read_bytes()[: len(victim.read_bytes()) // 2])
    foreign = victim.with_name("seed3-keyz.json.gz")
    foreign.write_bytes(gzip.compress(json.dumps({"info": {"run_id": "x"}, "metrics": []}).encode()))
    edited = json.loads(gzip.decompress(victim.read_bytes()))
    edited["artifacts"]["config.yaml"]["text"] = "model:\n  lr: 1.0\n"
    victim.write_bytes(records.encode(edited))
    proc = fork_cli(["import", "--profile", "smoke"], tmp_path, Path(dst[len("sqlite:///"):]))
    assert proc.returncode == 1, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 4 and "Traceback" not in proc.stderr, proc.stderr
    for path, why in ((corrupt, "gzip"), (truncated, "gzip"), (foreign, "not a scenebench run record"),
                      (victim, "do not match its sha256")):
        assert any(str(path.relative_to(tmp_path)) in ln and why in ln for ln in lines), (path, why, lines)
    assert "1 run imported" in proc.stdout, proc.stdout
    d = MlflowClient(dst)
    runs = d.search_runs([d.get_experiment_by_name("exp").experiment_id])
    assert [r.data.tags["row"] for r in runs] == ["a"], "nothing of a bad record, all of the good one"
    assert good.exists()


def test_a_replaced_predictions_file_keeps_the_bytes_its_record_refers_to(stores, monkeypatch):
    c, dst, out, _, _ = stores
    from benchmark.report.predictions import write_predictions

    class Run:  # the one field write_predictions reads besides the artifact: the seed tag
        def __init__(self, rid):
            self.info, self.data = type("I", (), {"run_id": rid})(), type("D", (), {"tags": {"seed": "0"}})()

    newer = log_trained_run(c, out.parent.parent / "art3", "a", "keya2", start=T0 + 10**6, draw=99)
    records._REFERENCED.clear()
    write_predictions(out / "predictions" / "val", {"a": [Run(newer)], "b": []})
    assert not (out / "predictions" / "val" / "b").exists(), "a row without runs leaves no folder"
    assert len(list((out / "records" / "blobs").glob("*.gz"))) == 2, "both replaced files' bytes are kept"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", dst)
    assert records.import_records(out, "smoke").imported == 2


def test_a_run_recorded_before_its_report_keeps_its_large_files_once(tmp_path, monkeypatch):
    """A runner stopped at its deadline records runs before any report wrote predictions/: their
    large files go to records/blobs/ and import from there; once a report writes predictions/,
    the blobs it holds are dropped and the records import from predictions/."""
    from benchmark.report.predictions import file_bytes

    monkeypatch.chdir(tmp_path)
    src = f"sqlite:///{tmp_path / 'src.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", src)
    c = MlflowClient(src)
    out = tmp_path / "results" / "smoke"
    rid = log_trained_run(c, tmp_path / "art", "big", "keybig", scans=400)
    [path] = records.write_records([spec("big", "keybig")], out)
    rec = json.loads(gzip.decompress(path.read_bytes()))
    blobs = {n: a["same_as"] for n, a in rec["artifacts"].items() if "same_as" in a}
    assert set(blobs) == {"predictions.csv", "test_predictions.csv"} and all(
        v.startswith("records/blobs/") for v in blobs.values()), blobs
    raw = Path(c.download_artifacts(rid, "predictions.csv", str(tmp_path / "dl"))).read_bytes()
    dest = out / "predictions" / "val" / "big" / "seed0.csv.gz"  # what the report then writes
    dest.parent.mkdir(parents=True)
    dest.write_bytes(gzip.compress(raw, mtime=0))
    assert records.prune_blobs(out) == 1 and file_bytes(dest) == raw
    assert len(list((out / "records" / "blobs").glob("*.gz"))) == 1, "the test predictions stay a blob"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'dst.db'}")
    assert records.import_records(out, "smoke").imported == 1
    d = MlflowClient(f"sqlite:///{tmp_path / 'dst.db'}")
    [new] = d.search_runs([d.get_experiment_by_name("exp").experiment_id])
    got = Path(d.download_artifacts(new.info.run_id, "predictions.csv", str(tmp_path / "dl2"))).read_bytes()
    assert got == raw


def test_a_newer_run_of_the_same_row_and_seed_supersedes_the_older(stores, tmp_path):
    c, _, _, ids, _ = stores
    newer = log_trained_run(c, tmp_path / "art4", "a", "keya-edited", start=T0 + 10**6)
    tracking.mark_superseded("exp")
    old = c.get_run(ids["a"])
    assert old.data.tags[tracking.SUPERSEDED] == "keya-edited" and old.info.run_name == "a (superseded)"
    assert tracking.SUPERSEDED not in c.get_run(newer).data.tags and c.get_run(newer).info.run_name == "a"
    assert tracking.SUPERSEDED not in c.get_run(ids["b"]).data.tags
    c.delete_run(newer)
    tracking.mark_superseded("exp")
    assert tracking.SUPERSEDED not in c.get_run(ids["a"]).data.tags and c.get_run(ids["a"]).info.run_name == "a"


def test_headline_metrics_are_percent_for_the_runs_table(stores):
    c, _, _, ids, _ = stores
    tracking.headline(ids["a"])
    m = c.get_run(ids["a"]).data.metrics
    assert m["acc_pct/test"] == 50.0 and m["acc_pct/val"] == pytest.approx(100 * 2.25, abs=0.01)
    assert tracking.RUNS_VIEW["orderByKey"] == "metrics.`acc_pct/test`"
    cols = tracking.RUNS_VIEW["selectedColumns"]
    assert cols.index("metrics.`acc_pct/test`") < cols.index("metrics.`acc_pct/val`"), "test first"
    assert f"tags.`{tracking.SUPERSEDED}`" in cols


def test_an_old_view_is_replaced_by_the_current_one(tmp_path, monkeypatch):
    uri = f"sqlite:///{tmp_path / 'old.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    c = MlflowClient(uri)
    eid = c.create_experiment("old", tags={tracking.VIEW_TAG: json.dumps({"orderByKey": "metrics.`acc`"})})
    tracking.experiment_id(c, "old")
    assert json.loads(c.get_experiment(eid).tags[tracking.VIEW_TAG]) == tracking.RUNS_VIEW

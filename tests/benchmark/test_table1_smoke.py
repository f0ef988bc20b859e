"""`make table1 PROFILE=smoke` end to end: the commands the Makefile runs, on a fresh data dir."""
import pandas as pd
import pytest

from benchmark.report import PAPER_TABLE1
from tests.conftest import run_cli

pytestmark = pytest.mark.slow

COLUMNS = ["row", "method", "input", "acc", "miou", "params_m", "acc_std", "miou_std", "seeds", "acc_last"]


def test_table1_smoke_end_to_end_then_nothing_to_train(tmp_path):
    store = tmp_path / "mlflow.db"
    first = run_cli(["run", "table1", "--profile", "smoke"], tmp_path, store, timeout=1800)
    assert first.returncode == 0, first.stdout[-3000:] + first.stderr[-3000:]
    rep = run_cli(["report", "table1", "--profile", "smoke"], tmp_path, store)
    assert rep.returncode == 0, rep.stderr[-3000:]
    out = tmp_path / "results" / "smoke"
    df = pd.read_csv(out / "table1.csv")
    assert list(df.columns[: len(COLUMNS)]) == COLUMNS and "run_ids" in df.columns
    assert list(df["row"]) == list(PAPER_TABLE1), "the paper's rows, in the paper's order"
    assert (df["seeds"] == 1).all()
    assert df["acc"].between(0, 100).all() and df["miou"].between(0, 100).all()
    deep = df[df["params_m"].notna()]
    assert len(deep) == 9
    for _, r in deep.iterrows():
        assert abs(r["params_m"] - PAPER_TABLE1[r["row"]][2]) / PAPER_TABLE1[r["row"]][2] < 0.01, r["row"]
    for row in df["row"]:
        pred = pd.read_csv(out / "predictions" / f"{row}.csv")
        assert list(pred.columns[:3]) == ["scene_id", "target", "prediction"] and len(pred) > 0
    assert (out / "table1.md").read_text().count("\n") >= 14
    assert "\\begin{tabular}" in (out / "table1.tex").read_text()
    tables = {p.name: p.read_bytes() for p in out.glob("table1.*")}

    second = run_cli(["run", "table1", "--profile", "smoke"], tmp_path, store)
    assert second.returncode == 0
    assert "training" not in second.stdout and "baseline " not in second.stdout, "all runs found finished"
    assert run_cli(["report", "table1", "--profile", "smoke"], tmp_path, store).returncode == 0
    assert {p.name: p.read_bytes() for p in out.glob("table1.*")} == tables

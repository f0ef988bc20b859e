"""Run costs and time estimates (benchmark/experiments/costs.py): the layout of runs on runners, the rows that
get no estimate and why, the scaling by the machines' matmul rates, and resumed runs' costs. The
estimate printed before real runs, against the time they took, is checked on the end-to-end
smoke store (tests/benchmark/test_table1_smoke.py: the first run has none, a reproduce has one)."""
from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from benchmark.experiments import costs

DATA = {"source": "synthetic", "fingerprint": "f00d"}


def _spec(row: str, experiment: str = "table1", data=DATA):
    return SimpleNamespace(experiment=experiment, row=row, data=dict(data))


def _costs(rows, rate=None, device=None):
    rate = costs.matmul_gflops() if rate is None else rate
    return pd.DataFrame([{"experiment": "table1", "row": r, "runs": 1, "seconds": s, "device": device or costs.device_kind(),
                          "matmul_gflops": rate, "data": "f00d"} for r, s in rows.items()], columns=costs.COLUMNS)


def test_runs_are_laid_out_on_the_runners_in_order():
    table = _costs({"long": 100.0, "a": 30.0, "b": 30.0, "c": 40.0})
    specs = [_spec(r) for r in ("long", "a", "b", "c")]
    assert costs.estimate(specs, table, 1) == (pytest.approx(200.0), {})
    # two runners, the second started 2 s after the first: long | a, b, c -> 100 against 102
    assert costs.estimate(specs, table, 2)[0] == pytest.approx(102.0)
    assert costs.estimate(specs, table, 4)[0] == pytest.approx(100.0), "no faster than the longest run"
    # a running run that holds a runner for 50 s more
    assert costs.estimate([_spec("a")], table, 1, busy=[50.0])[0] == pytest.approx(80.0)
    # runners about to start: their measured start-up first, 2 s apart
    table["runner_startup_s"] = [10.0, float("nan"), float("nan"), float("nan")]
    assert costs.estimate(specs, table, 2)[0] == pytest.approx(112.0)  # long from 10 | a, b, c from 12
    assert costs.estimate(specs, table, 1)[0] == pytest.approx(210.0)


def test_a_slower_machine_scales_the_costs_by_the_matmul_rates():
    rate = costs.matmul_gflops()
    seconds, _ = costs.estimate([_spec("a")], _costs({"a": 60.0}, rate=2 * rate), 1)
    assert seconds == pytest.approx(120.0), "costs made on a machine twice as fast take twice as long here"


def test_rows_without_a_measured_cost_get_no_estimate_and_are_named():
    other = "cuda" if costs.device_kind() == "cpu" else "cpu"
    table = pd.concat([_costs({"a": 10.0}), _costs({"gpu_row": 5.0}, device=other)])
    specs = [_spec("a"), _spec("mine"), _spec("gpu_row"), _spec("a", data={"fingerprint": "beef"})]
    seconds, missing = costs.estimate(specs, table, 1)
    assert seconds == pytest.approx(10.0)
    assert missing == {"mine": "no measured cost", "gpu_row": f"measured on {other}, this machine is {costs.device_kind()}",
                       "a": "measured on other data"}
    text = costs.eta_text(specs[:3], table, 2, costs.costs_path("quick"))
    assert text.startswith("about 10 s with JOBS=2 on this machine for 1 of these; no estimate for 2 runs (mine: ")
    assert costs.eta_text(specs, None, 2, costs.costs_path("quick")) == \
        "no estimate (no measured costs in results/quick/costs.csv)"


def test_a_row_whose_epochs_changed_has_its_training_and_validation_scaled():
    table = _costs({"a": 100.0, "b": 100.0, "c": 100.0})
    table["epochs"] = [10.0, 10.0, float("nan")]
    table.loc[0, ["train_steps_s", "validation_s", "test_s"]] = [60.0, 20.0, 15.0]  # b: no split recorded

    def at(row, epochs):
        return costs.estimate([SimpleNamespace(**vars(_spec(row)), epochs=epochs)], table, 1)[0]

    assert at("a", 20) == pytest.approx(180.0), "the 80 s of steps and validation twice, the rest once"
    assert at("a", 5) == pytest.approx(60.0)
    assert at("a", 10) == pytest.approx(100.0)
    assert at("b", 40) == pytest.approx(400.0), "no split: the whole run scales"
    assert at("c", 40) == pytest.approx(100.0), "measured epochs unknown: as measured"
    assert at("a", None) == pytest.approx(100.0), "a baseline trains no epochs"


def test_a_doubled_run_not_measured_yet_costs_its_table1_rows_measurement_at_its_own_epochs():
    table = _costs({"a": 100.0, "b": 100.0})
    table["epochs"] = [10.0, 10.0]
    table.loc[0, ["train_steps_s", "validation_s", "test_s"]] = [60.0, 20.0, 15.0]
    table = pd.concat([table, _costs({"b": 500.0}).assign(experiment="convergence", epochs=20.0)], ignore_index=True)

    def doubled(row):
        return SimpleNamespace(**vars(_spec(row, experiment="convergence")), epochs=20, cost_of="table1")

    assert costs.run_seconds(doubled("a"), table) == pytest.approx(180.0), "Table 1's steps and validation twice"
    assert costs.run_seconds(doubled("b"), table) == pytest.approx(500.0), "measured: its own cost"
    assert costs.run_seconds(SimpleNamespace(**vars(_spec("a", experiment="convergence")), epochs=20), table) is None


def test_a_resumed_run_costs_its_last_attempt_plus_its_earlier_epochs(tmp_path, monkeypatch):
    from mlflow.entities import Metric

    from benchmark.store import tracking

    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")
    c = tracking.client()
    exp = c.create_experiment("costs")
    t0 = 1_800_000_000_000  # ms

    def run(metrics: dict, losses=()):
        run_id = c.create_run(exp, start_time=t0).info.run_id
        c.log_batch(run_id, metrics=[Metric(k, v, t0, 0) for k, v in metrics.items()] +
                    [Metric("train/loss", 1.0, t0 + ms, epoch) for epoch, ms in losses])
        return c.get_run(run_id)

    assert costs.run_cost(run({})) is None, "never measured (a run from before costs were recorded)"
    assert costs.run_cost(run({costs.RUN_S: 50.0})) == 50.0, "a baseline: no epochs"
    whole = {costs.RUN_S: 30.0, costs.EPOCHS_RUN: 12.0, costs.MAX_EPOCHS: 12.0}
    assert costs.run_cost(run(whole, [(e, 2500 * (e + 1)) for e in range(12)])) == 30.0
    # 10 epochs: 0-5 in a first attempt (10 s each), then a gap of an hour, then 6-9 in 50 s
    resumed = {costs.RUN_S: 50.0, costs.EPOCHS_RUN: 4.0, costs.MAX_EPOCHS: 10.0,
               "workload/time/train_steps": 40.0}
    losses = [(e, 10_000 * (e + 1)) for e in range(6)] + [(e, 3_600_000 + 12_500 * (e - 5)) for e in range(6, 10)]
    r = run(resumed, losses)
    assert costs.earlier_attempts_s(r) == pytest.approx(60.0)
    assert costs.run_cost(r) == pytest.approx(110.0), "the last attempt's 50 s and the first's 60, not the gap"
    assert costs.run_split(r)["train_steps"] == pytest.approx(40.0 * 110.0 / 50.0), "its parts scale as its cost"
    assert costs.run_cost(run(resumed)) == pytest.approx(125.0), "no epoch history: the last attempt scaled"
    assert costs.earlier_attempts_s(run(whole)) is None, "not resumed"


def test_the_matmul_probe_is_quick_and_plausible():
    costs._RATE.clear()
    t = time.perf_counter()
    rate = costs.matmul_gflops()
    assert time.perf_counter() - t < 5 and 0.5 < rate < 10_000
    assert costs.matmul_gflops() == rate, "measured once per process"


def _measured(specs):
    """cost_frame's stand-in: each spec measured at its data's ``s`` seconds."""
    return pd.DataFrame([{"experiment": s.experiment, "row": s.row, "runs": 1, "seconds": s.data["s"],
                          "device": "cpu", "matmul_gflops": 50.0, "data": "f00d"} for s in specs],
                        columns=costs.COLUMNS)


def test_a_report_rewrites_its_experiments_lines_and_keeps_the_others(tmp_path, monkeypatch):
    path = tmp_path / "costs.csv"

    monkeypatch.setattr(costs, "cost_frame", _measured)
    costs.write_costs([_spec("a", "table1", {"s": 10}), _spec("b", "table1", {"s": 20})], path)
    costs.write_costs([_spec("pn@128", "sparsity-curve", {"s": 5})], path)
    costs.write_costs([_spec("a", "table1", {"s": 11})], path)  # table1 again: b's run is gone
    df = costs.load_costs(path)
    assert sorted(zip(df["experiment"], df["row"], df["seconds"])) == [("sparsity-curve", "pn@128", 5.0),
                                                                       ("table1", "a", 11.0)]


def test_an_experiments_lines_keep_their_place_whichever_report_wrote_last(tmp_path, monkeypatch):
    path = tmp_path / "costs.csv"

    monkeypatch.setattr(costs, "cost_frame", _measured)
    costs.write_costs([_spec("a", "table1", {"s": 10}), _spec("b", "table1", {"s": 20})], path)
    costs.write_costs([_spec("pn@128", "sparsity-curve", {"s": 5})], path)
    before = path.read_bytes()
    costs.write_costs([_spec("a", "table1", {"s": 10}), _spec("b", "table1", {"s": 20})], path)
    assert path.read_bytes() == before, "table1's report again, as after an import: the same file"
    costs.write_costs([_spec("a", "table1", {"s": 11}), _spec("c", "table1", {"s": 3})], path,
                      keep_unmeasured=True)  # a runner's refresh: b keeps its line and its place
    df = costs.load_costs(path)
    assert list(zip(df["experiment"], df["row"], df["seconds"])) == [
        ("table1", "a", 11.0), ("table1", "b", 20.0), ("table1", "c", 3.0), ("sparsity-curve", "pn@128", 5.0)]
    costs.write_costs([_spec("x", "crop-curve", {"s": 1})], path)
    assert list(costs.load_costs(path)["experiment"])[-1] == "crop-curve", "a new experiment goes last"


def test_costs_md_gives_each_rows_time_split_and_flags_a_part_above_ten_percent(tmp_path):
    line = {"experiment": "table1", "row": "pn", "runs": 2, "seconds": 600.0, "device": "cpu", "matmul_gflops": 50.0,
            "data": "f00d", **{f"{p}_s": 0.0 for p in costs.SPLIT}}
    line.update(train_steps_s=480.0, validation_s=90.0, test_s=30.0)
    df = pd.DataFrame([line, {**line, "row": "rn", "validation_s": 30.0, "train_steps_s": 540.0}],
                      columns=costs.COLUMNS)
    split = costs.time_split(df).set_index("row")
    assert split.loc["pn", "minutes"] == 10.0 and split.loc["pn", "train_steps_%"] == 80.0
    assert split.loc["pn", "validation_%"] == 15.0 and split.loc["pn", "over"] == "validation"
    assert split.loc["rn", "over"] == "-", "5 % validation, 5 % test"
    md = costs.write_time_split(df, tmp_path / "costs.md").read_text()
    assert "| table1       | pn    |" in md and "above 10 %" in md
    evaluation = {**line, "experiment": "table2", "row": "pn@1.0", **{f"{p}_s": np.nan for p in costs.SPLIT}}
    md = costs.write_time_split(pd.DataFrame([line, evaluation], columns=costs.COLUMNS), tmp_path / "costs.md").read_text()
    assert "nan" not in md and "| table2       | pn@1.0 |" in md, "an evaluation-only row has no split: dashes"


def test_the_time_left_is_the_cost_models_and_nothing_where_a_run_has_no_estimate():
    table = _costs({"a": 600.0, "b": 1200.0})
    assert costs.left_text([_spec("a"), _spec("b")], table, 1) == "about 30 min"
    assert costs.left_text([_spec("a"), _spec("b")], table, 2) == "about 20 min", "b on a second runner, 2 s later"
    assert costs.left_text([_spec("a"), _spec("new")], table, 1) is None, "no number rather than a wrong one"
    assert costs.left_text([], table, 1) is None
    assert costs.run_seconds(_spec("b"), table) == pytest.approx(1200.0)
    assert costs.run_seconds(_spec("new"), table) is None


def test_the_cpu_kinds_of_a_costs_frame():
    table = _costs({"a": 1.0, "b": 2.0}).assign(cpu=["EPYC [avx2]", "EPYC [avx2] + Xeon [avx2 avx512f]"])
    assert costs.cpu_kinds(table) == ["EPYC [avx2]", "Xeon [avx2 avx512f]"]
    assert costs.cpu_kinds(table.drop(columns="cpu")) == []

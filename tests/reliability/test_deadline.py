"""`scenebench run --until`: a runner that keeps to a deadline starts no run whose measured cost
would end after it, starts a run without a measured cost only when no run with one fits, stops what
still trains at the deadline (interrupted, resumable), writes the finished runs' records, and ends
with one line of what is left."""
from __future__ import annotations

import datetime as dt
import re
import time

import pandas as pd
import pytest

from benchmark.experiments.costs import COLUMNS
from tests.reliability.conftest import runs_in_store, start_runner, write_experiment
from tests.reliability.test_runner_faults import DEEP

pytestmark = pytest.mark.slow

AHEAD_S = 60  # "a minute ahead": the runner's start-up and the short baseline fit well inside it


def _measured(cwd, experiment: str, seconds: dict[str, float]) -> None:
    """results/smoke/costs.csv with these rows' costs, as if measured on this machine and data."""
    from benchmark.store.dataset import data_ref

    fingerprint = data_ref("smoke").identity()["fingerprint"]
    costs = pd.DataFrame([{"experiment": experiment, "row": row, "runs": 1, "seconds": s, "device": "cpu",
                           "matmul_gflops": float("nan"), "data": fingerprint}
                          for row, s in seconds.items()], columns=COLUMNS)
    (cwd / "results" / "smoke").mkdir(parents=True)
    costs.to_csv(cwd / "results" / "smoke" / "costs.csv", index=False)


def test_a_runner_with_a_deadline_starts_only_what_fits_and_stops_at_it(smoke_cwd, monkeypatch):
    from benchmark.run.status import status_frame

    cwd = smoke_cwd
    rows = [{"row": "short", "method": "short", "baseline": "class_histogram_oracle", "params": {"n_estimators": 5}},
            {"row": "long", "method": "long", "baseline": "colour_histogram"},
            {**DEEP, "row": "unmeasured", "overrides": [*DEEP["overrides"], "--trainer.max_epochs", "20"]}]
    exp = write_experiment(cwd / "deadline.yaml", "deadline", rows)
    db = cwd / "mlflow.db"
    uri = f"sqlite:///{db}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    monkeypatch.chdir(cwd)
    _measured(cwd, "deadline", {"short": 5.0, "long": 7200.0})

    at = dt.datetime.now() + dt.timedelta(seconds=AHEAD_S)
    t0 = time.monotonic()
    runner = start_runner(exp, cwd, uri, args=("--until", at.isoformat(timespec="seconds")),
                          SCENEBENCH_TEST_STEP_SLEEP="30")  # the unmeasured run outlasts the deadline
    out, err = runner.communicate(timeout=AHEAD_S + 120)
    took = time.monotonic() - t0
    assert runner.returncode == 3, out[-2000:] + err[-3000:]
    assert "baseline short" in out and "baseline long" not in out, "a run that would end after the deadline waits"
    assert "training unmeasured" in out, "a run without a cost starts once nothing with one fits"
    assert out.index("baseline short") < out.index("training unmeasured")
    assert took < AHEAD_S + 60, "stopped at the deadline, not after the slow run"
    last = out.strip().splitlines()[-1]
    assert re.fullmatch(rf"\[deadline\] until {at:%H:%M}: 1 of 3 runs finished, 2 left: about 2\.0 h with JOBS=1 on "
                        r"this machine for 1 of these; no estimate for 1 run \(unmeasured: no measured cost\)", last), last
    assert "Traceback" not in err, err[-3000:]
    states = dict(zip(*status_frame(str(exp), "smoke")[["row", "state"]].T.values, strict=True))
    assert states == {"short": "finished", "long": "not started", "unmeasured": "interrupted"}, states
    # the stopped fit's run ends KILLED; on a busy machine the deadline can come while the fit still
    # starts, before it made a run: then there is none, and never one left RUNNING
    assert sorted(r["status"] for r in runs_in_store(db)) in (["FINISHED", "KILLED"], ["FINISHED"]), "none RUNNING"
    [record] = (cwd / "results" / "smoke" / "records" / "deadline").rglob("*.json.gz")
    assert record.parent.name == "short", "the finished run's record, written at the deadline"
    after = pd.read_csv(cwd / "results" / "smoke" / "costs.csv").set_index("row")
    assert after.loc["long", "seconds"] == 7200.0, "a row not measured again keeps its cost"
    assert after.loc["short", "seconds"] != 5.0 and after.loc["short", "runs"] == 1, "the finished run's own cost"


def test_a_runner_ends_before_its_deadline_once_what_is_left_waits_on_a_run_that_does_not_fit(smoke_cwd,
                                                                                                 monkeypatch):
    """A run that waits on a prerequisite left for the deadline is left too: the runner ends after
    what fits instead of waiting for the deadline with nothing to start."""
    cwd = smoke_cwd
    rows = [{"row": "short", "method": "short", "baseline": "class_histogram_oracle", "params": {"n_estimators": 5}},
            {"row": "long", "method": "long", "baseline": "colour_histogram"},
            {"row": "after_long", "method": "after long", "baseline": "class_histogram_oracle",
             "params": {"n_estimators": 5}, "after": ["long"]}]
    exp = write_experiment(cwd / "waits.yaml", "waits", rows)
    uri = f"sqlite:///{cwd / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    monkeypatch.chdir(cwd)
    _measured(cwd, "waits", {"short": 5.0, "long": 7200.0, "after_long": 5.0})

    at = dt.datetime.now() + dt.timedelta(hours=1)  # far enough that a runner waiting for it times the test out
    runner = start_runner(exp, cwd, uri, args=("--until", at.isoformat(timespec="seconds")))
    try:
        out, err = runner.communicate(timeout=300)
    finally:
        runner.kill()
    assert runner.returncode == 3, out[-2000:] + err[-3000:]
    assert "baseline short" in out and "baseline long" not in out and "baseline after_long" not in out, out[-2000:]
    last = out.strip().splitlines()[-1]
    assert re.fullmatch(rf"\[waits\] until {at:%H:%M}: 1 of 3 runs finished, 2 left: about 2\.0 h with JOBS=1 on "
                        r"this machine", last), last
    assert "Traceback" not in err, err[-3000:]

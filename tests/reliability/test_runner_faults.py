"""`scenebench run` killed (SIGKILL) between two runs and while its training child runs: the re-run
finishes every run exactly once, keeps what was finished, and no orphaned trainer keeps going."""
from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest

from benchmark.run import fit_process
from benchmark.run.runner import STOP_S
from tests.helpers.processes import alive
from tests.reliability.conftest import runs_in_store, start_runner, write_experiment

pytestmark = pytest.mark.slow

DEEP = {"row": "pn", "method": "pn", "configs": ["model/pointnet_xyz.yaml"],
        "overrides": ["--data.num_points", "128", "--trainer.max_epochs", "1",
                      "--trainer.callbacks+=tests.reliability.faults.SlowSteps"]}
ROWS = [{"row": "oracle", "method": "oracle", "baseline": "class_histogram_oracle", "params": {"n_estimators": 10}},
        DEEP,
        {"row": "colour", "method": "colour", "baseline": "colour_histogram"}]
# the runner SIGKILLs itself right after its first run is recorded FINISHED, before it claims the next
KILL_AFTER_FIRST_RUN = """
import os, signal
import benchmark.run.runner as E
_baseline = E._baseline
def _baseline_then_die(spec, data_root, *rest, **kw):
    ok = _baseline(spec, data_root, *rest, **kw)
    os.kill(os.getpid(), signal.SIGKILL)
E._baseline = _baseline_then_die
"""


def _children(pid: int) -> list[int]:
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        out += [int(c) for c in (task / "children").read_text().split()]
    return out


def _trainers(pid: int) -> list[int]:
    """The runner's training processes, forked by its forkserver (benchmark/run/fit_process.py) and
    named ``scenebench fit``; the runner also runs short-lived helpers (git, for provenance)."""
    out = []
    for c in [g for k in _children(pid) for g in _children_or_none(k)]:
        try:
            name = Path(f"/proc/{c}/comm").read_text().strip()
        except (FileNotFoundError, ProcessLookupError):
            continue
        if name == fit_process.NAME.decode():
            out.append(c)
    return out


def _children_or_none(pid: int) -> list[int]:
    try:
        return _children(pid)
    except (FileNotFoundError, ProcessLookupError):
        return []


def _wait_for(cond, timeout: float, what: str, proc=None) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"runner ended (rc {proc.returncode}) before {what}: {proc.stderr.read()[-3000:]}")
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.1)


def test_killed_runner_resumes_and_leaves_no_orphan(smoke_cwd):
    cwd = smoke_cwd
    exp = write_experiment(cwd / "killed.yaml", "killed", ROWS)
    db = cwd / "mlflow.db"
    uri = f"sqlite:///{db}"

    first = start_runner(exp, cwd, uri, prelude=KILL_AFTER_FIRST_RUN)
    out, err = first.communicate(timeout=300)
    assert first.returncode == -signal.SIGKILL, err[-3000:]
    runs = runs_in_store(db)
    assert [(r["row"], r["status"]) for r in runs] == [("oracle", "FINISHED")], runs
    oracle_id = runs[0]["run_id"]

    # killed while its training child runs (slowed down: left alone, it would train for a while)
    second = start_runner(exp, cwd, uri, SCENEBENCH_TEST_STEP_SLEEP="3")
    trainers: list[int] = []
    try:
        _wait_for(lambda: _trainers(second.pid), 240, "the training child to start", second)
        trainers = _trainers(second.pid)
        time.sleep(1)
        second.send_signal(signal.SIGKILL)
        second.wait(timeout=30)
        _wait_for(lambda: not any(alive(p) for p in trainers), 5, "the orphaned trainer to die with its runner")
    finally:
        second.kill()
        out, _ = second.communicate()
        for pid in trainers:  # an orphan this test made must not outlive it
            if alive(pid):
                os.kill(pid, signal.SIGKILL)
    assert "baseline oracle" not in out and "training pn" in out, out

    third = start_runner(exp, cwd, uri)
    out, err = third.communicate(timeout=300)
    assert third.returncode == 0, out[-2000:] + err[-3000:]
    assert "baseline oracle" not in out, "the run finished before the kill is not redone"
    runs = runs_in_store(db)
    assert sorted((r["row"], r["status"]) for r in runs) == [("colour", "FINISHED"), ("oracle", "FINISHED"),
                                                              ("pn", "FINISHED")], runs
    assert oracle_id in {r["run_id"] for r in runs}
    pn = next(r for r in runs if r["row"] == "pn")
    assert {"val/acc", "val_best/acc", "val_last/acc", "train/loss"} <= pn["metrics"]


def test_an_interrupted_runner_lets_go_of_its_runs_at_once(smoke_cwd, monkeypatch):
    """SIGINT to `run --jobs 2` while both runners train: before their training children are
    stopped `status` shows nothing running (the claims end `interrupted`), the training runs end
    KILLED, the runner exits 130,
    no process is left and nothing warns of leaked semaphores."""
    from benchmark.run.status import status_frame

    cwd = smoke_cwd
    rows = [{**DEEP, "row": f"pn{i}", "overrides": [*DEEP["overrides"], "--model.init_args.lr", str(1e-3 * (i + 1))]}
            for i in range(2)]
    exp = write_experiment(cwd / "stopped.yaml", "stopped", rows)
    db = cwd / "mlflow.db"
    uri = f"sqlite:///{db}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    monkeypatch.chdir(cwd)
    runner = start_runner(exp, cwd, uri, args=("--jobs", "2"), SCENEBENCH_TEST_STEP_SLEEP="3",
                          SCENEBENCH_CLAIM_HEARTBEAT_S="1")

    def states() -> list[str]:
        return list(status_frame(str(exp), "smoke")["state"])

    try:
        _wait_for(lambda: states() == ["running", "running"] and all(
            r["status"] == "RUNNING" for r in runs_in_store(db)) and len(runs_in_store(db)) == 2,
            300, "both runs to train", runner)
        runner.send_signal(signal.SIGINT)
        # free before the training children are stopped (SIGINT, then SIGKILL after STOP_S): the
        # claims end first; a loaded machine may take a few seconds for the store's writes
        _wait_for(lambda: "running" not in states(), STOP_S, "the claims to end")
        _, err = runner.communicate(timeout=60)
    finally:
        runner.kill()
    assert runner.returncode == 130, err[-3000:]
    assert states() == ["interrupted", "interrupted"]
    assert sorted(r["status"] for r in runs_in_store(db)) == ["KILLED", "KILLED"], "resumable, not left RUNNING"
    assert "leaked semaphore" not in err and "Traceback" not in err, err[-3000:]
    assert "scenebench: interrupted" in err

"""The team server of `make server` (PostgreSQL + MLflow, started and stopped here) with runners
that share nothing but the server: two runners from two separate working directories finish
every run exactly once (the claims in the store are the only guard between them: their file
locks and run folders are apart), and a runner SIGKILLed in the middle of training leaves its run
to the next runner once its claim expires, which resumes it into the same MLflow run."""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

from tests.helpers.cluster import team_server
from tests.reliability.conftest import BASELINES, runner_env, start_runner, write_experiment

pytestmark = pytest.mark.slow

DEEP = [{"row": f"pn{i}", "method": "pn", "configs": ["model/pointnet_xyz.yaml"],
         "overrides": ["--data.num_points", "128", "--trainer.max_epochs", "2", "--model.init_args.lr", str(1e-3 * (i + 1))]}
        for i in range(2)]
LONG = {"row": "pn_long", "method": "pn", "configs": ["model/pointnet_xyz.yaml"],
        "overrides": ["--data.num_points", "128", "--trainer.max_epochs", "20", "--trainer.check_val_every_n_epoch", "1"]}


@pytest.fixture(scope="module")
def server():
    if shutil.which("runuser") is None and os.geteuid() == 0:
        pytest.fail("runuser is missing: PostgreSQL cannot be started as the postgres user")
    with team_server() as (url, startup):
        print(f"team server (PostgreSQL + MLflow) up in {startup:.1f} s")
        yield url


def _runs(url: str, experiment: str) -> list:
    from mlflow.tracking import MlflowClient

    client = MlflowClient(url)
    exp = client.get_experiment_by_name(experiment)
    return client.search_runs([exp.experiment_id], max_results=1000) if exp else []


def _claims(url: str) -> list:
    from benchmark.run.claims import CLAIMS_EXPERIMENT

    return _runs(url, CLAIMS_EXPERIMENT)


def test_two_checkouts_on_one_server_train_every_run_exactly_once(server, smoke_cwd, tmp_path):
    other = tmp_path / "other-checkout"
    shutil.copytree(smoke_cwd, other)
    rows = BASELINES + DEEP
    procs = []
    for cwd in (smoke_cwd, other):
        exp = write_experiment(cwd / "team.yaml", "team", rows)
        procs.append(start_runner(exp, cwd, server))
    outs = [p.communicate(timeout=600) for p in procs]
    for p, (out, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, out[-2000:] + err[-3000:]
        assert "Traceback" not in err, err[-3000:]
        # a quiet terminal: MLflow's two links per ended run (claims included) are off, the
        # runner prints a training run's page once, in its "done" line
        assert "View run" not in out + err and "View experiment" not in out + err, out[-2000:]
        assert "RuntimeWarning" not in err, err[-2000:]
        done = [ln for ln in out.splitlines() if ": done in " in ln]
        assert all(f"({server}/#/experiments/" in ln for ln in done if " seed 0: done" in ln), done
    runs = _runs(server, "team")
    finished = sorted(r.data.tags["row"] for r in runs if r.info.status == "FINISHED")
    assert finished == sorted(r["row"] for r in rows), finished  # each run once, whoever trained it
    assert all(r.info.status == "FINISHED" for r in runs), [(r.data.tags["row"], r.info.status) for r in runs]
    done = [c for c in _claims(server) if c.data.tags.get("claim.state") == "done"
            and c.data.tags.get("claim.experiment") == "team"]
    assert sorted(c.data.tags["claim.row"] for c in done) == finished


def test_a_killed_claimer_is_taken_over_after_expiry_and_nothing_is_lost(server, smoke_cwd):
    exp = write_experiment(smoke_cwd / "kill.yaml", "kill", [LONG])
    fast = {"SCENEBENCH_CLAIM_HEARTBEAT_S": "1", "SCENEBENCH_CLAIM_EXPIRY_S": "8"}
    # the first runner as if on another machine: only its heartbeat can tell that it died
    first = subprocess.Popen([sys.executable, "-m", "benchmark.cli", "run", str(exp), "--profile", "smoke"],
                             cwd=smoke_cwd, env=runner_env(server, SCENEBENCH_CLAIMER="node7:4242", **fast),
                             stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, start_new_session=True)
    run_dir = smoke_cwd / "runs" / "kill"
    deadline = time.monotonic() + 300
    while not list(run_dir.glob("*/last.ckpt")):
        assert first.poll() is None, first.communicate()
        assert time.monotonic() < deadline, "training never reached its first checkpoint"
        time.sleep(0.2)
    time.sleep(2)  # a heartbeat records the training run in the claim
    os.killpg(first.pid, signal.SIGKILL)  # the runner and its training process, no clean-up at all
    first.wait()
    [claim] = [c for c in _claims(server) if c.data.tags.get("claim.experiment") == "kill"]
    assert claim.info.status == "RUNNING"  # a dead claimer cannot say it died
    [training] = _runs(server, "kill")
    assert training.info.status == "RUNNING" and claim.data.tags.get("claim.training_run") == training.info.run_id

    t_kill = time.monotonic()
    second = subprocess.run([sys.executable, "-m", "benchmark.cli", "run", str(exp), "--profile", "smoke"],
                            cwd=smoke_cwd, env=runner_env(server, **fast), capture_output=True, text=True,
                            timeout=600, check=False)
    assert second.returncode == 0, second.stdout[-2000:] + second.stderr[-3000:]
    took = time.monotonic() - t_kill
    print(f"taken over and finished {took:.0f} s after the kill")
    assert took >= 8 - 3, "a remote claimer's run is taken over only once its claim has expired"
    runs = _runs(server, "kill")
    assert [r.info.run_id for r in runs] == [training.info.run_id], "resumed into the same MLflow run"
    assert runs[0].info.status == "FINISHED"
    from mlflow.tracking import MlflowClient

    history = MlflowClient(server).get_metric_history(training.info.run_id, "val/acc")
    assert sorted({m.step for m in history}) == list(range(20)), "every epoch, before and after the kill"
    states = sorted(c.data.tags.get("claim.state") for c in _claims(server)
                    if c.data.tags.get("claim.experiment") == "kill")
    assert states == ["done", "expired"], states


def test_a_claimer_stopped_past_the_expiry_stops_its_training_once_continued(server, smoke_cwd, tmp_path):
    """SIGSTOP (a suspended SLURM job or VM) is not death: once continued, the stopped runner must
    find its claim taken over and kill its training, not finish the run beside the taker."""
    other = tmp_path / "other-machine"
    shutil.copytree(smoke_cwd, other)
    fast = {"SCENEBENCH_CLAIM_HEARTBEAT_S": "1", "SCENEBENCH_CLAIM_EXPIRY_S": "8"}
    exps = [write_experiment(cwd / "stop.yaml", "stop", [LONG]) for cwd in (smoke_cwd, other)]
    first = subprocess.Popen([sys.executable, "-m", "benchmark.cli", "run", str(exps[0]), "--profile", "smoke"],
                             cwd=smoke_cwd, env=runner_env(server, SCENEBENCH_CLAIMER="node7:4242", **fast),
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 300
    while not list((smoke_cwd / "runs" / "stop").glob("*/last.ckpt")):
        assert first.poll() is None, first.communicate()
        assert time.monotonic() < deadline, "training never reached its first checkpoint"
        time.sleep(0.2)
    time.sleep(2)  # a heartbeat records the training run in the claim
    os.killpg(first.pid, signal.SIGSTOP)  # the runner and its training process, frozen
    try:
        second = subprocess.Popen([sys.executable, "-m", "benchmark.cli", "run", str(exps[1]), "--profile", "smoke"],
                                  cwd=other, env=runner_env(server, **fast), stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 120
        while not any(c.data.tags.get("claim.state") == "held" and c.info.status == "RUNNING"
                      and c.data.tags.get("claim.claimer") != "node7:4242" for c in _claims(server)
                      if c.data.tags.get("claim.experiment") == "stop"):
            assert second.poll() is None, second.communicate()
            assert time.monotonic() < deadline, "the stopped runner's claim was never taken over"
            time.sleep(0.5)
    finally:
        os.killpg(first.pid, signal.SIGCONT)
    out2, err2 = second.communicate(timeout=600)
    out1, err1 = first.communicate(timeout=120)
    assert second.returncode == 0, out2[-2000:] + err2[-3000:]
    assert first.returncode == 0, out1[-2000:] + err1[-3000:]
    assert "another runner took the run over" in out1, out1[-2000:]
    runs = _runs(server, "stop")
    statuses = sorted(r.info.status for r in runs)
    assert statuses == ["FAILED", "FINISHED"], "the stopped runner's training ended where it stood; the taker's finished"
    states = sorted(c.data.tags.get("claim.state") for c in _claims(server)
                    if c.data.tags.get("claim.experiment") == "stop")
    assert states == ["done", "expired"], states

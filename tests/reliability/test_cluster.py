"""`scenebench run --launcher slurm` on a real one-node SLURM cluster (munge, slurmctld, slurmd
started here, stopped by PID): every run trains in a job of its own and is recorded once; a job
requeued with `scontrol requeue` in the middle of training resumes from last.ckpt into the same
MLflow run and ends with the metrics of an uninterrupted run."""
from __future__ import annotations

import subprocess
import sys
import time

import pytest

from tests.helpers.cluster import slurm_cluster, slurm_missing
from tests.reliability.conftest import runner_env, runs_in_store, write_experiment

pytestmark = pytest.mark.slow

DEEP = {"row": "pn", "method": "PointNet", "configs": ["model/pointnet_xyz.yaml"],
        "overrides": ["--data.num_points", "128", "--trainer.max_epochs", "3", "--trainer.check_val_every_n_epoch", "1"]}
LONG = {**DEEP, "row": "pn_long", "overrides": ["--data.num_points", "128", "--trainer.max_epochs", "12",
                                                "--trainer.check_val_every_n_epoch", "1"]}
BASELINE = {"row": "colour", "method": "colour", "baseline": "colour_histogram"}


@pytest.fixture(scope="module")
def cluster():
    why = slurm_missing()
    if why:
        pytest.fail(why)  # make test installs the packages; a missing daemon is a failure, not a skip
    with slurm_cluster() as env:
        yield env


def _scenebench(args: list[str], cwd, env: dict, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "benchmark.cli", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout, check=False)


def _env(cluster: dict, store: str) -> dict:
    return {**runner_env(store), "SLURM_CONF": cluster["SLURM_CONF"]}


SLURM = ["--launcher", "slurm", "--cpus", "1", "--mem", "2", "--time", "20"]


def test_every_run_trains_in_a_slurm_job_of_its_own(cluster, smoke_cwd):
    exp = write_experiment(smoke_cwd / "cl.yaml", "cl", [BASELINE, DEEP])
    db = smoke_cwd / "mlflow.db"
    env = _env(cluster, f"sqlite:///{db}")
    t0 = time.monotonic()
    proc = _scenebench(["run", str(exp), "--profile", "smoke", *SLURM], smoke_cwd, env)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    print(f"SLURM start-up {cluster['SCENEBENCH_TEST_SLURM_START_S']} s; experiment {time.monotonic() - t0:.0f} s")
    runs = [r for r in runs_in_store(db) if r["row"] in ("colour", "pn")]
    assert sorted(r["row"] for r in runs) == ["colour", "pn"] and all(r["status"] == "FINISHED" for r in runs), runs
    assert proc.stdout.count("submitted ") == 2 and "SLURM job" in proc.stdout, proc.stdout
    logs = list((smoke_cwd / "runs" / "slurm" / "cl").glob("*_log.out"))
    assert len(logs) == 2, logs  # one job each, with its own log

    from mlflow.tracking import MlflowClient

    from benchmark.run.claims import CLAIMER, CLAIMS_EXPERIMENT, STATE
    client = MlflowClient(f"sqlite:///{db}")
    claims = client.search_runs([client.get_experiment_by_name(CLAIMS_EXPERIMENT).experiment_id])
    held = [c for c in claims if c.data.tags.get(STATE) == "done"]
    assert len(held) == 2 and all(c.data.tags[CLAIMER].startswith("slurm-") for c in held), \
        [(c.data.tags.get(STATE), c.data.tags.get(CLAIMER)) for c in claims]

    status = _scenebench(["status", str(exp), "--profile", "smoke"], smoke_cwd, env)
    assert status.returncode == 0, status.stderr[-2000:]
    assert status.stdout.count("finished") >= 2 and "cl (smoke): 2 finished" in status.stdout, status.stdout
    assert "run-minutes" in status.stdout and "minutes" in status.stdout.splitlines()[0], status.stdout

    again = _scenebench(["run", str(exp), "--profile", "smoke", *SLURM], smoke_cwd, env)
    assert again.returncode == 0 and "nothing to submit" in again.stdout, again.stdout + again.stderr


def _metrics(db, row: str) -> dict:
    from mlflow.tracking import MlflowClient

    client = MlflowClient(f"sqlite:///{db}")
    exp = client.get_experiment_by_name("rq")
    [run] = [r for r in client.search_runs([exp.experiment_id], f"tags.row = '{row}'")]
    # by epoch: an epoch validated but not yet checkpointed when the job died is validated again
    hist = {m.step: m.value for m in sorted(client.get_metric_history(run.info.run_id, "val/acc"),
                                              key=lambda m: m.timestamp)}
    return {"status": run.info.status, "run_id": run.info.run_id, "val_acc": hist, **{
        k: run.data.metrics[k] for k in ("val_best/acc", "val_last/acc", "val_last/loss", "train/loss")}}


def test_a_requeued_job_resumes_and_ends_like_an_uninterrupted_run(cluster, smoke_cwd, tmp_path):
    import shutil

    # the uninterrupted reference, trained here by the local launcher in a copy of the working dir
    ref_cwd = tmp_path / "ref"
    shutil.copytree(smoke_cwd, ref_cwd)
    exp_ref = write_experiment(ref_cwd / "rq.yaml", "rq", [LONG])
    ref = _scenebench(["run", str(exp_ref), "--profile", "smoke"], ref_cwd, runner_env(f"sqlite:///{ref_cwd}/mlflow.db"))
    assert ref.returncode == 0, ref.stderr[-3000:]

    exp = write_experiment(smoke_cwd / "rq.yaml", "rq", [LONG])
    db = smoke_cwd / "mlflow.db"
    env = _env(cluster, f"sqlite:///{db}")
    runner = subprocess.Popen([sys.executable, "-m", "benchmark.cli", "run", str(exp), "--profile", "smoke", *SLURM],
                              cwd=smoke_cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        job = None
        deadline = time.monotonic() + 300
        while job is None or not list((smoke_cwd / "runs" / "rq").glob("*/last.ckpt")):
            assert runner.poll() is None, runner.communicate()
            assert time.monotonic() < deadline, "training never reached its first checkpoint"
            if job is None:
                out = subprocess.run(["squeue", "-h", "-o", "%i", "-n", "rq-pn_long-s0"], capture_output=True,
                                     text=True, env=env, check=False).stdout.split()
                job = out[0] if out else None
            time.sleep(0.2)
        t_requeue = time.monotonic()
        rq = subprocess.run(["scontrol", "requeue", job], capture_output=True, text=True, env=env, check=False)
        assert rq.returncode == 0, rq.stderr
        out, err = runner.communicate(timeout=600)
    finally:
        if runner.poll() is None:
            runner.kill()
    assert runner.returncode == 0, out[-3000:] + err[-3000:]
    restarts = subprocess.run(["scontrol", "show", "job", job], capture_output=True, text=True, env=env, check=False).stdout
    assert "Restarts=1" in restarts, restarts
    print(f"requeue to finish: {time.monotonic() - t_requeue:.0f} s")
    got, want = _metrics(db, "pn_long"), _metrics(ref_cwd / "mlflow.db", "pn_long")
    assert got["status"] == "FINISHED"
    assert sorted(got["val_acc"]) == list(range(12)) == sorted(want["val_acc"])  # every epoch, one MLflow run
    for k in ("val_best/acc", "val_last/acc", "val_last/loss", "train/loss"):
        assert got[k] == pytest.approx(want[k], abs=1e-6), (k, got, want)
    assert got["val_acc"] == pytest.approx(want["val_acc"], abs=1e-6)

"""Run claims in the tracking store (benchmark/run/claims.py): one winner among claimers racing in
separate processes, a held claim refuses others, a dead claimer's claim expires and is taken over
(its training run marked FAILED), a requeued SLURM job takes its own claim back at once."""
from __future__ import annotations

import subprocess
import sys
import time

import pytest

from tests.reliability.conftest import REPO

RACE = """
import sys, time
from pathlib import Path
from benchmark.run.claims import try_claim
while not Path(sys.argv[1]).exists():
    time.sleep(0.005)
held = try_claim("key-race")
print("won" if held else "lost", flush=True)
if held:  # hold (and beat) until every racer has answered
    while not Path(sys.argv[2]).exists():
        time.sleep(0.05)
    held.release(True)
"""


@pytest.fixture
def store(tmp_path, monkeypatch):
    uri = f"sqlite:///{tmp_path / 'claims.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    return uri


def test_one_winner_among_racing_processes(store, tmp_path):
    from benchmark.store import tracking

    tracking.tracking_uri()  # create the store before the race
    go, release = tmp_path / "go", tmp_path / "release"
    env = {"MLFLOW_TRACKING_URI": store, "PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"}
    procs = [subprocess.Popen([sys.executable, "-c", RACE, str(go), str(release)], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(4)]
    time.sleep(3)  # all four imported and waiting
    go.touch()
    results = sorted(p.stdout.readline().strip() for p in procs)  # the winner still holds its claim
    release.touch()
    outs = [p.communicate(timeout=120) for p in procs]
    for p, (_, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err[-2000:]
    assert results.count("won") == 1, results


def test_a_held_claim_refuses_others_and_its_release_records_the_outcome(store, monkeypatch):
    from benchmark.run import claims
    from benchmark.store import tracking

    held = claims.try_claim("k1", {"claim.row": "r"})
    assert held is not None
    monkeypatch.setattr(claims, "claimer_id", lambda: "elsewhere:1")
    assert claims.try_claim("k1") is None
    held.error = ""
    held.release(False, "RuntimeError: out of memory")
    [c] = [c for c in claims.claims_of(tracking.client(), "k1")]
    assert c.status == "FAILED" and c.state == "failed" and c.tags[claims.ERROR] == "RuntimeError: out of memory"
    again = claims.try_claim("k1")  # a failed claim does not block a retry
    assert again is not None
    again.release(True)


def test_an_expired_claim_is_taken_over_and_its_training_run_failed(store, monkeypatch):
    from benchmark.run import claims
    from benchmark.store import tracking

    client = tracking.client()
    training = client.create_run(tracking.experiment_id(client, "t"))
    dead = client.create_run(tracking.experiment_id(client, claims.CLAIMS_EXPERIMENT), tags={
        claims.KEY: "k2", claims.CLAIMER: "gone:42", claims.BEAT: f"{time.time() - 10 * claims.EXPIRY_S:.3f}",
        claims.STATE: "held", claims.TRAINING_RUN: training.info.run_id})
    held = claims.try_claim("k2")
    assert held is not None
    held.release(True)
    assert client.get_run(dead.info.run_id).info.status == "FAILED"
    assert client.get_run(dead.info.run_id).data.tags[claims.STATE] == "expired"
    assert client.get_run(training.info.run_id).info.status == "FAILED"


def test_a_requeued_slurm_job_takes_its_own_claim_back(store, monkeypatch):
    from benchmark.run import claims

    monkeypatch.setenv("SLURM_JOB_ID", "77")
    first = claims.try_claim("k3")
    first._stop.set()  # the job was killed: its claim is still live, nobody released it
    assert claims.try_claim("k3") is not None  # the same job again (Restarts=1) does not wait for expiry
    monkeypatch.setenv("SLURM_JOB_ID", "78")
    assert claims.try_claim("k3") is None  # another job does


def test_a_queued_record_never_blocks_the_job_that_claims(store):
    from benchmark.run import claims
    from benchmark.store import tracking

    claims.queued("k4", "91")
    held = claims.try_claim("k4")
    assert held is not None
    states = sorted(c.state for c in claims.claims_of(tracking.client(), "k4"))
    assert states == ["held", "started"]
    held.release(True)


def test_a_dead_process_on_this_host_needs_no_expiry(store):
    import socket

    from benchmark.run import claims
    from benchmark.store import tracking

    client = tracking.client()
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True, check=True).stdout.strip()
    client.create_run(tracking.experiment_id(client, claims.CLAIMS_EXPERIMENT), tags={
        claims.KEY: "k5", claims.CLAIMER: f"{socket.gethostname()}:{dead}", claims.BEAT: f"{time.time():.3f}",
        claims.STATE: "held"})
    held = claims.try_claim("k5")  # the heartbeat is fresh, but the process is gone
    assert held is not None
    held.release(True)


def test_a_claim_on_a_run_found_finished_ends_skipped(store):
    from benchmark.run import claims
    from benchmark.store import tracking

    with claims.store_claim("k6") as held:
        held.skipped = True
    [c] = claims.claims_of(tracking.client(), "k6")
    assert c.status == "FINISHED" and c.state == "skipped"


def test_a_claimer_stopped_past_the_expiry_finds_its_claim_lost_and_leaves_the_takers_record(store, monkeypatch):
    import threading

    from benchmark.run import claims
    from benchmark.store import tracking

    monkeypatch.setattr(claims, "HEARTBEAT_S", 3.0)  # the first beat comes after the takeover below
    held = claims.try_claim("k7")
    called = threading.Event()
    held.on_lost = called.set
    client = tracking.client()
    # as another runner sees the claim of a process stopped for longer than the expiry
    client.set_tag(held.claim_id, claims.BEAT, f"{time.time() - 10 * claims.EXPIRY_S:.3f}")
    monkeypatch.setattr(claims, "claimer_id", lambda: "elsewhere:1")
    taker = claims.try_claim("k7")
    assert taker is not None
    assert called.wait(10), "the heartbeat saw the claim taken over and called on_lost"
    assert held.lost.is_set() and not taker.lost.is_set()
    held.release(True)  # the stopped runner's release changes nothing
    [mine] = [c for c in claims.claims_of(client, "k7") if c.run_id == held.claim_id]
    assert mine.status == "FAILED" and mine.state == "expired"
    time.sleep(3.5)  # the taker's own heartbeat finds its claim still held
    assert not taker.lost.is_set()
    taker.release(True)
    assert sorted(c.state for c in claims.claims_of(client, "k7")) == ["done", "expired"]


def test_status_shows_a_dead_local_claimer_dead_and_an_interrupted_run_free(store, tmp_path, monkeypatch):
    """A claim whose process on this host is gone is not "running", however fresh its heartbeat;
    a claim released by an interrupted runner reads "interrupted"; a finished run shows its best
    validation accuracy and, where it has one, its held-out test accuracy (as its "done" line)."""
    import socket

    from benchmark.experiments.specs import run_specs
    from benchmark.run import claims
    from benchmark.run.status import status_frame
    from benchmark.store import tracking
    from benchmark.store.dataset import readable_data

    monkeypatch.chdir(tmp_path)
    specs = run_specs("table1", "smoke", None, readable_data("smoke").identity())  # the data status reads
    pn, rn = [s for s in specs if s.row in ("pointnet_xyz", "resnet14_xyz")]
    client = tracking.client()
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True, check=True).stdout.strip()
    client.create_run(tracking.experiment_id(client, claims.CLAIMS_EXPERIMENT), tags={
        claims.KEY: pn.run_key, claims.CLAIMER: f"{socket.gethostname()}:{dead}", claims.BEAT: f"{time.time():.3f}",
        claims.STATE: "held"})
    held = claims.try_claim(rn.run_key)
    held.release(False, "interrupted", interrupted=True)
    held.release(True)  # the runner's own release afterwards changes nothing
    for spec, metrics in zip([s for s in specs if s.row in ("dgcnn_xyz", "dgcnn_color")],
                             [{"val_best/acc": 0.5, "test_acc": 0.375}, {"val_best/acc": 0.25}], strict=True):
        done = client.create_run(tracking.experiment_id(client, spec.experiment),
                                 tags={tracking.RUN_KEY: spec.run_key}).info.run_id
        for k, v in metrics.items():
            client.log_metric(done, k, v)
        client.set_terminated(done, "FINISHED")
    df = status_frame("table1", "smoke").set_index("row")
    assert df.loc["pointnet_xyz", "state"] == "dead" and "no such process" in df.loc["pointnet_xyz", "detail"]
    assert df.loc["resnet14_xyz", "state"] == "interrupted"
    assert df.loc["dgcnn_xyz", ["state", "detail"]].tolist() == ["finished", "acc 50.0 % (test 37.5 %)"]
    assert df.loc["dgcnn_color", ["state", "detail"]].tolist() == ["finished", "acc 25.0 %"], "a run without a test"
    [c] = claims.claims_of(client, rn.run_key)
    assert (c.status, c.state) == ("KILLED", "interrupted")

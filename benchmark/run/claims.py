"""Run claims in the tracking store: which runner trains which run, across machines.

A runner that is about to train a run (identified by its run key) creates a *claim*: an MLflow run
in the experiment ``scenebench-claims`` tagged with the run key, the claimer and a heartbeat that
a thread refreshes every ``HEARTBEAT_S``. A claim is *live* while its run is RUNNING and its
heartbeat is younger than ``EXPIRY_S``. The protocol, on any store that reads what was written
before (SQLite, PostgreSQL, an MLflow server over either):

1. create my claim;
2. list the live claims of the run key;
3. if mine is the only one, the run is mine; otherwise withdraw mine (KILLED) and try again
   after a random pause.

Two claimers can never both win: if A won, A listed after creating and saw no other claim, so
B created its claim after A's listing, and B's listing sees A's live claim. A claimer that died
(SIGKILL, a lost node) stops beating; its claim expires and the next runner takes the run over,
marking the dead claim and the training run it had started FAILED. On the claimer's own host a
dead process is seen at once (its pid is gone), without waiting for the expiry. A claimer that is the same
SLURM job again (requeued after preemption) takes over its own claim at once. A claimer that was
only stopped past the expiry (SIGSTOP, a suspended job or VM), or cut off from the store that long,
finds its claim expired at its next heartbeat and stops its training process (``Held.lost``), or
records no result of an evaluation or a baseline: the taker resumes the run.

File locks under ``runs/`` stay as a fast path between runners of one checkout; this is the guard.
"""
from __future__ import annotations

import contextlib
import os
import random
import socket
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from benchmark.store import tracking

CLAIMS_EXPERIMENT = "scenebench-claims"
HEARTBEAT_S = float(os.environ.get("SCENEBENCH_CLAIM_HEARTBEAT_S", "15"))
EXPIRY_S = float(os.environ.get("SCENEBENCH_CLAIM_EXPIRY_S", "120"))
# claim tags
KEY, CLAIMER, BEAT, STATE, JOB, TRAINING_RUN, ERROR = (
    "claim.run_key", "claim.claimer", "claim.heartbeat", "claim.state", "claim.slurm_job", "claim.training_run",
    "claim.error")


def claimer_id() -> str:
    """``SCENEBENCH_CLAIMER`` when set, else the SLURM job (a requeued job is the same claimer), else
    host:pid."""
    if os.environ.get("SCENEBENCH_CLAIMER"):
        return os.environ["SCENEBENCH_CLAIMER"]
    job = os.environ.get("SLURM_JOB_ID")
    base = f"{socket.gethostname()}:{os.getpid()}"
    return f"slurm-{job}" if job else base


def _gone(claimer: str) -> bool:
    """A claimer on this host whose process no longer exists (its claim need not wait to expire)."""
    host, _, pid = claimer.rpartition(":")
    if host != socket.gethostname() or not pid.isdigit():
        return False
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return True
    except PermissionError:  # alive, another user's
        return False
    return False


@dataclass
class Claim:
    run_id: str  # the claim's own MLflow run
    run_key: str
    claimer: str
    heartbeat: float
    status: str
    state: str
    tags: dict
    start: float = 0.0  # when the claim was made (s since the epoch)

    @property
    def age(self) -> float:
        return time.time() - self.heartbeat

    @property
    def live(self) -> bool:
        return self.status == "RUNNING" and self.state == "held" and self.age < EXPIRY_S

    @property
    def dead(self) -> bool:
        """Held by a process of this host that no longer exists, whatever its heartbeat's age."""
        return self.status == "RUNNING" and self.state == "held" and _gone(self.claimer)


def _claims_experiment(client) -> str:
    return tracking.experiment_id(client, CLAIMS_EXPERIMENT)


def claims_of(client, run_key: str, exp_id: str | None = None) -> list[Claim]:
    exp_id = exp_id or _claims_experiment(client)
    runs = client.search_runs([exp_id], filter_string=f"tags.`{KEY}` = '{run_key}'", max_results=1000)
    return [_claim(r) for r in runs]


def _claim(r) -> Claim:
    t = r.data.tags
    return Claim(r.info.run_id, t.get(KEY, ""), t.get(CLAIMER, ""), float(t.get(BEAT, "0") or 0),
                 r.info.status, t.get(STATE, ""), t, (r.info.start_time or 0) / 1000)


def all_claims(client) -> list[Claim]:
    """Every claim in the store, newest first."""
    runs = client.search_runs([_claims_experiment(client)], order_by=["attributes.start_time DESC"],
                              max_results=5000)
    return [_claim(r) for r in runs]


def _expire(client, dead: Claim) -> None:
    """A dead claimer's claim, and the training run it had started, end FAILED."""
    with contextlib.suppress(Exception):  # another runner expired it first
        client.set_tag(dead.run_id, STATE, "expired")
        client.set_terminated(dead.run_id, "FAILED")
        training = dead.tags.get(TRAINING_RUN)
        if training and client.get_run(training).info.status == "RUNNING":
            client.set_terminated(training, "FAILED")


class Held:
    """A claim this process holds: its heartbeat thread, and the training run it records."""

    def __init__(self, client, claim_id: str, run_dir_hint: Path | None):
        self.client, self.claim_id, self.run_dir_hint = client, claim_id, run_dir_hint
        # the holder's outcome, set before the claim is released (benchmark.run.runner.run_experiment)
        self.ok, self.error, self.skipped = True, "", False
        # Set when another runner expired this claim: this process was stopped (SIGSTOP, a
        # suspended SLURM job or VM), or its beats could not reach the store, for longer than
        # EXPIRY_S, and the run was taken over. The holder then stops its work (``on_lost``,
        # called once from the heartbeat thread), so that two trainers never write one run folder
        # for longer than a heartbeat.
        self.lost = threading.Event()
        self.on_lost: Callable[[], None] | None = None
        self._stop = threading.Event()
        self._recorded = self._released = False
        self._thread = threading.Thread(target=self._beat, daemon=True, name="claim-heartbeat")
        self._thread.start()

    def _beat(self) -> None:
        while not self._stop.wait(HEARTBEAT_S):
            with contextlib.suppress(Exception):  # a store hiccup: the next beat tries again
                if self._taken_over():
                    self.lost.set()
                    if self.on_lost is not None:
                        self.on_lost()
                    return
                self.client.set_tag(self.claim_id, BEAT, f"{time.time():.3f}")
                self._record_training_run()

    def _taken_over(self) -> bool:
        run = self.client.get_run(self.claim_id)
        return run.info.status != "RUNNING" or run.data.tags.get(STATE) != "held"

    def _record_training_run(self) -> None:
        if self._recorded or self.run_dir_hint is None:
            return
        f = self.run_dir_hint / "mlflow_run_id"
        if f.is_file():
            self.client.set_tag(self.claim_id, TRAINING_RUN, f.read_text().strip())
            self._recorded = True

    def release(self, ok: bool, error: str = "", skipped: bool = False, interrupted: bool = False) -> None:
        """End the claim: ``done``, ``failed`` (with the error's last line), ``skipped`` (the run
        was found finished once held: another runner had just completed it) or ``interrupted``
        (Ctrl-C or SIGTERM: KILLED, so that ``status`` shows the run free at once). Only the first
        call counts: an interrupted runner releases its claims before it stops its training child."""
        if self._released:
            return
        self._released = True
        self._stop.set()
        if not interrupted:  # a beat in flight could read the new state as a takeover: let it end first
            self._thread.join(timeout=5)
        if self.lost.is_set():  # the claim is the taker's record now ("expired"): leave it so
            return
        with contextlib.suppress(Exception):  # the claim then expires by itself
            self._record_training_run()
            if error:
                self.client.set_tag(self.claim_id, ERROR, error[-500:])
            state = "interrupted" if interrupted else "skipped" if skipped else "done" if ok else "failed"
            self.client.set_tag(self.claim_id, STATE, state)
            status = "KILLED" if interrupted else "FINISHED" if ok else "FAILED"
            self.client.set_terminated(self.claim_id, status)
        if interrupted:  # the run is free at once; the training child is stopped after this
            self._thread.join(timeout=5)

    def training_run(self) -> str | None:
        """The MLflow run id of the training run this claim's run folder records, if any."""
        f = None if self.run_dir_hint is None else self.run_dir_hint / "mlflow_run_id"
        return f.read_text().strip() if f is not None and f.is_file() else None


def try_claim(run_key: str, tags: dict | None = None, run_dir: Path | None = None,
              attempts: int = 4) -> Held | None:
    """The run's claim if this process wins it, None if another live claimer holds it (or might:
    the caller looks again later, as the runner does for every run it waits on)."""
    client = tracking.client()
    exp_id = _claims_experiment(client)
    me = claimer_id()
    for _ in range(attempts):
        running = [c for c in claims_of(client, run_key, exp_id) if c.status == "RUNNING" and c.state == "held"]
        for c in running:
            # a dead claimer, one on this host whose process is gone, or this very SLURM job before its requeue
            if not c.live or c.claimer == me or _gone(c.claimer):
                _expire(client, c)
                c.status = "FAILED"
        if any(c.live and c.claimer != me for c in running if c.status == "RUNNING"):
            return None
        run = client.create_run(exp_id, run_name=f"claim {run_key}", tags={
            KEY: run_key, CLAIMER: me, BEAT: f"{time.time():.3f}", STATE: "held",
            **({JOB: os.environ["SLURM_JOB_ID"]} if os.environ.get("SLURM_JOB_ID") else {}),
            **{k: str(v) for k, v in (tags or {}).items()}})
        mine = run.info.run_id
        now = claims_of(client, run_key, exp_id)
        if [c.run_id for c in now if c.live] == [mine]:
            for c in now:  # the SLURM submission that queued this run: it has started
                if c.state == "queued" and c.status == "RUNNING":
                    with contextlib.suppress(Exception):
                        client.set_tag(c.run_id, STATE, "started")
                        client.set_terminated(c.run_id, "FINISHED")
            return Held(client, mine, run_dir)
        client.set_tag(mine, STATE, "withdrawn")  # two claims at once: both step back, at random
        client.set_terminated(mine, "KILLED")
        time.sleep(random.uniform(0.1, 1.5))
    return None


@contextmanager
def store_claim(run_key: str, tags: dict | None = None, run_dir: Path | None = None) -> Iterator[Held | None]:
    """``with store_claim(key) as held``: ``held`` is None when another runner has the run."""
    held = try_claim(run_key, tags, run_dir)
    if held is None:
        yield None
        return
    raised = True
    try:
        yield held
        raised = False
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM (benchmark.verbs.run): free the run at once
        held.release(False, "interrupted", interrupted=True)
        raise
    finally:
        held.release(held.ok and not raised, held.error, held.skipped)


def queued(run_key: str, job_id: str, tags: dict | None = None) -> None:
    """Record that a SLURM job was submitted for the run (``scenebench status`` shows it queued);
    it never blocks a claimer, and the job's own claim ends it."""
    client = tracking.client()
    client.create_run(_claims_experiment(client), run_name=f"queued {run_key}", tags={
        KEY: run_key, CLAIMER: f"slurm-{job_id}", BEAT: f"{time.time():.3f}", STATE: "queued", JOB: job_id,
        **{k: str(v) for k, v in (tags or {}).items()}})

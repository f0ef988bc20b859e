"""``scenebench status EXPERIMENT``: every run of an experiment and its state, from the tracking
store alone (so it answers the same on any machine that reaches the store) and the data's
fingerprint, which every run key hashes: where the data is not made yet (a fresh clone after
``scenebench import``), it is made first, as a report does.

A finished run's line gives its accuracy and its wall time (MLflow's start to end), and the footer
their sum: what the experiment costs on the machines that ran it. A finished run of the suite's own
rows whose recorded commit differs from HEAD in ``models/`` or ``datamodules/`` says "trained by
older code" (it is not retrained: the run key holds the config, not the source; a user's row's key
holds its source, benchmark.experiments.user_rows).

States: ``finished`` (a FINISHED run with the run's key), ``running`` (a live claim: its claimer and
the age of its last heartbeat), ``queued`` (a SLURM job submitted for it that has not started),
``failed`` (the last claim ended FAILED: the last line of its error), ``expired`` (its claimer
stopped beating: the next runner takes it over), ``dead`` (its claimer was a process of this host
that is gone, whatever its heartbeat's age), ``interrupted`` (its runner was stopped by Ctrl-C or
SIGTERM and let go of it), ``not started``.
"""
from __future__ import annotations

import time

import pandas as pd

from benchmark.experiments.specs import finished_run, run_specs
from benchmark.run.claims import CLAIMER, ERROR, JOB, all_claims
from benchmark.store import tracking
from benchmark.store.dataset import readable_data
from benchmark.store.identity import CODE_DIRS, code_changed_since


def status_frame(experiment: str, profile: str, data: str = "synthetic", scannet_root: str | None = None,
                 seeds: str | None = None) -> pd.DataFrame:
    specs = run_specs(experiment, profile, seeds, readable_data(profile, data, scannet_root).identity())
    claims: dict[str, list] = {}
    for c in all_claims(tracking.client()):  # newest first
        claims.setdefault(c.run_key, []).append(c)
    rows = []
    name = specs[0].experiment if specs else experiment
    with tracking.snapshot():  # the finished runs in one query, not one a run
        done_runs = [finished_run(spec) for spec in specs]
    for spec, done in zip(specs, done_runs, strict=True):
        row = {"row": spec.row, "seed": spec.seed, "state": "not started", "detail": "", "minutes": None,
               "run_key": spec.run_key}
        mine = claims.get(spec.run_key, [])
        if done is not None:
            acc, test = done.data.metrics.get("val_best/acc"), done.data.metrics.get("test_acc")
            detail = f"acc {100 * acc:.1f} %" if acc is not None else ""
            if test is not None:  # as the run's "done" line: best validation, then the held-out test
                detail += f" (test {100 * test:.1f} %)"
            commit = done.data.tags.get(tracking.GIT_COMMIT, "")
            if not spec.python_path and code_changed_since(commit):  # a user row's key holds its source
                detail += f"; trained by older code ({commit[:8]}: {' or '.join(CODE_DIRS)} differ from HEAD)"
            row.update(state="finished", detail=detail.lstrip("; "), minutes=run_minutes(done))
        elif any(c.live and not c.dead for c in mine):
            c = next(c for c in mine if c.live and not c.dead)
            row.update(state="running", detail=f"by {c.claimer}, last heartbeat {c.age:.0f} s ago",
                       elapsed=time.time() - c.start)
        elif mine and mine[0].state == "queued" and mine[0].status == "RUNNING":
            row.update(state="queued", detail=f"SLURM job {mine[0].tags.get(JOB, '?')}")
        elif mine and mine[0].dead:
            row.update(state="dead", detail=f"{mine[0].claimer}: no such process (the next runner takes it over)")
        elif mine and mine[0].state == "held" and mine[0].status == "RUNNING":
            row.update(state="expired", detail=f"{mine[0].tags.get(CLAIMER)} stopped {mine[0].age:.0f} s ago")
        elif mine and mine[0].state == "interrupted":
            row.update(state="interrupted", detail=f"{mine[0].claimer} was stopped (resumes from its last checkpoint)")
        elif mine and mine[0].status == "FAILED":
            row.update(state="failed", detail=mine[0].tags.get(ERROR, "")[-200:])
        rows.append(row)
    df = pd.DataFrame(rows)
    if "elapsed" not in df:
        df["elapsed"] = float("nan")
    df.attrs["name"], df.attrs["specs"] = name, specs
    return df


def run_minutes(run) -> float | None:
    """An MLflow run's wall time in minutes (None while it has no end time)."""
    start, end = run.info.start_time, run.info.end_time
    return round((end - start) / 60000, 1) if start and end else None


def time_left(df: pd.DataFrame, profile: str, jobs: int) -> str:
    """``left: 12 runs, about 2.1 h with JOBS=2 on this machine`` (benchmark/experiments/costs.py): the runs not
    finished, a running one counted with its measured cost less the time it has run."""
    from benchmark.experiments.costs import costs_path, estimate, eta_text, load_costs

    specs, where = df.attrs["specs"], costs_path(profile)
    costs = load_costs(where)
    todo = [s for s, st in zip(specs, df["state"]) if st not in ("finished", "running")]
    busy = []
    for spec, elapsed in zip(specs, df["elapsed"]):
        if not pd.isna(elapsed):
            seconds = estimate([spec], costs, 1)[0] if costs is not None else None
            busy.append(max(0.0, seconds - elapsed) if seconds is not None else 0.0)
    left = len(todo) + len(busy)
    if not left:
        return "nothing left to train"
    return f"left: {left} run{'s' * (left != 1)}, {eta_text(todo, costs, jobs, where, busy)}"


def status_table(experiment: str, profile: str, data: str = "synthetic", scannet_root: str | None = None,
                 seeds: str | None = None, jobs: int = 2) -> str:
    df = status_frame(experiment, profile, data, scannet_root, seeds)
    counts = ", ".join(f"{n} {s}" for s, n in df["state"].value_counts().items())
    total = f"; {df['minutes'].sum():.0f} run-minutes" if df["minutes"].notna().any() else ""
    shown = df.drop(columns=["run_key", "elapsed"]).assign(
        minutes=df["minutes"].map(lambda m: "" if pd.isna(m) else f"{m:.1f}"))
    return (shown.to_markdown(index=False, colalign=("left", "right", "left", "left", "right"))
            + f"\n\n{df.attrs['name']} ({profile}): {counts}{total}\n{time_left(df, profile, jobs)}")

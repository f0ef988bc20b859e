"""The suite's own verbs beside Lightning's: synth, prepare, data, run, report, reproduce, compare, classify,
links, status, server.

Each takes its argv list and returns an exit status; expected faults raise the error types
that ``benchmark.cli.main`` turns into one line.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

from benchmark.errors import UsageError
from benchmark.store.dataset import SOURCES, ensure_data


def _parser(prog: str, doc: str) -> argparse.ArgumentParser:
    return argparse.ArgumentParser(prog=f"scenebench {prog}", description=doc)


def synth(argv: list[str]) -> int:
    from datamodules.synthetic import generate, generate_test

    p = _parser("synth", "write the embedded ScanNet-format synthetic dataset")
    p.add_argument("--out", required=True, type=Path, help="dataset root (scans/ is created in it)")
    p.add_argument("--scans", type=int, default=1513, help="number of scans")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--scale", type=float, default=1.0, help="point-count multiplier (1.0 = ScanNet-like)")
    p.add_argument("--test-scans", type=int, default=0,
                   help="held-out test scans of new rooms besides, listed in test_scans.txt (default none)")
    p.add_argument("--workers", type=int, default=2)
    a = p.parse_args(argv)
    ids = generate(a.out, a.scans, seed=a.seed, scale=a.scale, workers=a.workers)
    test = generate_test(a.out, a.test_scans, seed=a.seed, scale=a.scale, workers=a.workers) if a.test_scans else []
    print(f"wrote {len(ids)} scans to {a.out / 'scans'}"
          + (f" and {len(test)} test scans of new rooms (listed in {a.out / 'test_scans.txt'})" if test else ""))
    return 0


def prepare(argv: list[str]) -> int:
    from datamodules.prepare import prepare as run_prepare

    p = _parser("prepare", "ScanNet-format scans -> scenebench cache (atomic, resumable, fingerprinted)")
    p.add_argument("--scans", required=True, type=Path, help="folder of sceneXXXX_YY folders")
    p.add_argument("--out", required=True, type=Path, help="cache folder")
    p.add_argument("--workers", type=int, default=2)
    a = p.parse_args(argv)
    if not a.scans.is_dir():
        raise UsageError(f"{a.scans}: no such scans folder")
    report = run_prepare(a.scans, a.out, workers=a.workers)
    print(report.summary())
    return 1 if _failed(report) else 0


def _failed(report) -> dict[str, str]:
    return dict(getattr(report, "failed", {}) or {})


def data(argv: list[str]) -> int:
    p = _parser("data", "make the profile's dataset and cache")
    _common(p)
    a = p.parse_args(argv)
    ref = ensure_data(a.profile, a.data, a.scannet_root)
    print(f"data ready: {ref.root}")
    return 0


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--extra-rows", default=None, type=Path,
                   help="your own backbones as extra Table 1 rows (a rows file: docs/own_model.md)")
    p.add_argument("--profile", default="quick")
    p.add_argument("--data", default="synthetic", choices=SOURCES)
    p.add_argument("--scannet-root", default=None)
    p.add_argument("--seeds", default=None, help="comma-separated seeds (default: the profile's)")
    p.add_argument("--devices", default=None)
    p.add_argument("--dry-run", action="store_true",
                   help="a few batches of every row at the profile's settings, with the projected cost of the "
                        "full run (benchmark/configs/dryrun/)")


def run(argv: list[str]) -> int:
    from benchmark.run.runner import run_experiment

    p = _parser("run", "train and evaluate every run of an experiment that is not finished yet")
    p.add_argument("experiment")
    _common(p)
    p.add_argument("--jobs", type=int, default=1,
                   help="runners side by side, each with cores/jobs threads (they share the runs through locks)")
    p.add_argument("--rows", default=None, help="comma-separated rows: train only these (and nothing they wait for)")
    p.add_argument("--until", default=None, metavar="HH:MM",
                   help="a deadline (local time, the next HH:MM to come; or YYYY-MM-DDTHH:MM): start no run "
                        "whose estimate ends after it, stop the runs still training at it (they resume next "
                        "time), write the finished runs' records and say what is left")
    p.add_argument("--launcher", choices=("local", "slurm"), default="local",
                   help="local: train here; slurm: one SLURM job per missing run (submitit), then the report")
    g = p.add_argument_group("SLURM resources (--launcher slurm; default: the profile's slurm: section)")
    g.add_argument("--partition")
    g.add_argument("--gpus", type=int, help="GPUs per job")
    g.add_argument("--cpus", type=int, help="CPUs per job")
    g.add_argument("--mem", type=int, help="GB of memory per job")
    g.add_argument("--time", type=int, help="minutes per job (a run that needs longer is requeued and resumes)")
    g.add_argument("--account")
    g.add_argument("--no-wait", action="store_true", help="submit and return (the report job runs after the others)")
    a = p.parse_args(argv)
    _use_extra_rows(a)
    if a.jobs < 1:
        raise UsageError(f"--jobs must be at least 1, got {a.jobs}")
    from benchmark.store import tracking

    tracking.check_access()  # a server that refuses: one line, before any data is made or run claimed
    if a.launcher == "slurm":
        if a.until:
            raise UsageError("--until is for local runners (a SLURM job has its own --time)")
        return _run_slurm(a)
    import os

    from benchmark.run.runner import DEADLINE_ENV, DEADLINE_STATUS, Deadline

    runner = "SCENEBENCH_JOBS" in os.environ  # one of the parent's --jobs runners
    if a.until and not runner:
        os.environ[DEADLINE_ENV] = f"{until(a.until):.0f}"  # the runners read the parent's
        _measured_costs(a, ensure_data(a.profile, a.data, a.scannet_root))
    _interrupt_once()
    try:
        if a.jobs > 1 and _trains(a):
            from benchmark.experiments.specs import run_specs
            from benchmark.run.runner import announce

            ref = ensure_data(a.profile, a.data, a.scannet_root)  # once, before the runners look for it
            specs = run_specs(a.experiment, a.profile, a.seeds, ref.identity())
            if a.rows:  # those the runners train
                specs = [s for s in specs if s.row in set(a.rows.split(","))]
            if specs:
                announce(specs[0].experiment, specs, a.profile, a.jobs)
            status = run_parallel(_without_jobs(argv), a.jobs)
        else:
            status = run_experiment(a.experiment, a.profile, data=a.data, scannet_root=a.scannet_root,
                                    seeds=a.seeds, devices=a.devices,
                                    only_rows=set(a.rows.split(",")) if a.rows else None)
    except Deadline:
        status = DEADLINE_STATUS
    if a.until and not runner:
        return _deadline_end(a, status)
    return status


def until(text: str, now: float | None = None) -> float:
    """``--until``'s deadline in seconds since the epoch: ``HH:MM`` is the next such local time to
    come (tonight's, or tomorrow's once it has passed), ``YYYY-MM-DDTHH:MM`` that moment."""
    import datetime as dt

    now_dt = dt.datetime.fromtimestamp(time.time() if now is None else now)
    try:
        if "T" in text or "-" in text:
            at = dt.datetime.fromisoformat(text)
        else:
            hh, mm = (int(x) for x in text.split(":"))
            at = now_dt.replace(hour=hh, minute=mm, second=0, microsecond=0)
            if at <= now_dt:
                at += dt.timedelta(days=1)
    except ValueError:
        raise UsageError(f"--until {text!r}: give HH:MM (24 h, local time) or YYYY-MM-DDTHH:MM") from None
    return at.timestamp()


def _with_source(experiment: str) -> list[str]:
    """The experiment and, for an evaluation study, the experiment whose models it evaluates."""
    from benchmark.experiments.specs import load_experiment

    source = load_experiment(experiment).get("source")
    return [experiment, *([source] if source else [])]


def _measured_costs(a: argparse.Namespace, ref) -> None:
    """Before and after a run with a deadline: costs.csv's lines of this experiment from the runs the
    store holds finished (an imported regeneration's, another stretch's), so that the deadline is
    kept by what was measured, not only by what the last report wrote."""
    from benchmark.report import update_costs
    from benchmark.store import tracking

    with tracking.snapshot():
        update_costs(_with_source(a.experiment), a.profile, Path("results") / a.profile, a.seeds, ref,
                     keep_unmeasured=True)


def _deadline_end(a: argparse.Namespace, status: int) -> int:
    """``run --until``'s last line (runs finished, runs left and their estimate) after the finished
    runs' records are written under results/<profile>/records/."""
    import datetime as dt
    import os

    from benchmark.experiments.costs import costs_path, eta_text, load_costs
    from benchmark.experiments.specs import finished_run, run_specs
    from benchmark.report import write_run_records
    from benchmark.run.runner import DEADLINE_ENV, DEADLINE_STATUS
    from benchmark.store import tracking

    ref = ensure_data(a.profile, a.data, a.scannet_root)
    write_run_records(_with_source(a.experiment), a.profile, Path("results") / a.profile, a.seeds, ref)
    _measured_costs(a, ref)
    specs = run_specs(a.experiment, a.profile, a.seeds, ref.identity())
    if a.rows:
        specs = [s for s in specs if s.row in set(a.rows.split(","))]
    with tracking.snapshot():
        todo = [s for s in specs if finished_run(s) is None]
    at = dt.datetime.fromtimestamp(float(os.environ[DEADLINE_ENV])).strftime("%H:%M")
    where = costs_path(a.profile)
    name = specs[0].experiment if specs else a.experiment
    left = f"{len(todo)} left: {eta_text(todo, load_costs(where), a.jobs, where)}" if todo else "nothing left"
    print(f"[{name}] until {at}: {len(specs) - len(todo)} of {len(specs)} runs finished, {left}", flush=True)
    return DEADLINE_STATUS if todo and status in (0, DEADLINE_STATUS) else status


def _interrupt_once() -> None:
    """SIGINT and SIGTERM end a local runner as Ctrl-C does (KeyboardInterrupt: it frees its claims
    and stops its training child, benchmark.experiments.specs), and only the first one counts, so that
    a second signal (a terminal's Ctrl-C reaches every process of the group; the parent passes
    it on too) cannot cut that clean-up short."""
    import signal

    def handler(signum, frame):
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def _trains(a: argparse.Namespace) -> bool:
    """Whether the experiment has a training run for ``--jobs`` runners to share. Evaluation-only
    experiments (crop, class removal, Table 2, figures) take about a second a run: one process,
    this one, is faster than starting runners (about 11 s of imports each on this machine). Which
    runs evaluate does not depend on the data, so the data is not looked at here."""
    from benchmark.experiments.specs import run_specs

    return any(not s.is_evaluation for s in run_specs(a.experiment, a.profile, a.seeds))


def _run_slurm(a: argparse.Namespace) -> int:
    import os

    from benchmark.experiments.specs import EXTRA_ROWS_ENV, run_specs
    from benchmark.run import slurm
    from benchmark.store import tracking
    from benchmark.store.config import DRY_RUN_ENV

    params = slurm.resources(a.profile, {k: getattr(a, k) for k in slurm.RESOURCE_KEYS})
    ref = ensure_data(a.profile, a.data, a.scannet_root)  # once, here: the jobs find it prepared
    env = {k: os.environ[k] for k in (EXTRA_ROWS_ENV, DRY_RUN_ENV, *tracking.CREDENTIALS) if k in os.environ}
    env["MLFLOW_TRACKING_URI"] = tracking.tracking_uri()  # the jobs reach the team server as this runner does
    specs = run_specs(a.experiment, a.profile, a.seeds, ref.identity())
    launch = slurm.Launch(a.experiment, a.profile, a.data, a.scannet_root, a.devices, env,
                          name=specs[0].experiment if specs else a.experiment)
    return slurm.submit(launch, specs, params, wait=not a.no_wait)


def status(argv: list[str]) -> int:
    from benchmark.run.status import status_table

    p = _parser("status", "every run of an experiment with its state, read from the tracking store")
    p.add_argument("experiment")
    _common(p)
    p.add_argument("--jobs", type=int, default=2, help="runners the time left is estimated for (make's JOBS)")
    a = p.parse_args(argv)
    _use_extra_rows(a)
    from benchmark.store import tracking

    tracking.check_access()
    print(status_table(a.experiment, a.profile, a.data, a.scannet_root, a.seeds, max(1, a.jobs)))
    return 0


def server(argv: list[str]) -> int:
    from benchmark.store.server import serve

    p = _parser("server", "a team's MLflow tracking server on PostgreSQL, artifacts served by the server")
    p.add_argument("--dir", type=Path, default=Path("server"), help="the database cluster, artifacts and logs")
    p.add_argument("--host", default="127.0.0.1", help="bind address (default loopback only)")
    p.add_argument("--port", type=int, default=5000, help="the MLflow server's port")
    p.add_argument("--pg-port", type=int, default=5433, help="PostgreSQL's port (on the same host)")
    p.add_argument("--default-permission", default="EDIT", choices=("EDIT", "READ", "NO_PERMISSIONS"),
                   help="what every user of the server may do (MLflow's default_permission): EDIT (default: "
                        "members log runs and claims), READ, NO_PERMISSIONS")
    p.add_argument("--add-user", metavar="NAME",
                   help="add a team member to the running server (its password goes to DIR/users/NAME) and exit")
    a = p.parse_args(argv)
    if a.add_user:
        from benchmark.store.server import add_user

        path = add_user(a.dir, a.add_user, a.port, "127.0.0.1" if a.host in ("0.0.0.0", "::") else a.host)
        print(f"scenebench server: user {a.add_user} added; its runners: MLFLOW_TRACKING_USERNAME={a.add_user} "
              f"MLFLOW_TRACKING_PASSWORD=\"$(cat {path})\"")
        return 0
    return serve(a.dir, a.host, a.port, a.pg_port, a.default_permission)


def _use_extra_rows(a: argparse.Namespace) -> None:
    """The experiments of this process and of its runners load the rows file (experiments.load_experiment);
    a dry run is switched on for them the same way (benchmark.store.config.DRY_RUN_ENV)."""
    import os

    from benchmark.experiments.specs import EXTRA_ROWS_ENV
    from benchmark.store.config import DRY_RUN_ENV

    if getattr(a, "dry_run", False):
        os.environ[DRY_RUN_ENV] = "1"

    if a.extra_rows is not None:
        if not a.extra_rows.is_file():
            raise UsageError(f"{a.extra_rows}: no such rows file")
        os.environ[EXTRA_ROWS_ENV] = str(a.extra_rows.resolve())


def _without_jobs(argv: list[str]) -> list[str]:
    out, skip = [], False
    for x in argv:
        if skip:
            skip = False
        elif x == "--jobs":
            skip = True
        elif not x.startswith("--jobs="):
            out.append(x)
    return out


def run_parallel(argv: list[str], jobs: int) -> int:
    """``jobs`` one-job runners of the same experiment (``argv`` without ``--jobs``); each claims
    the next free run through the runs' locks.

    On a few CPU cores two trainings of one thread each get more done than one training of two
    threads: small models leave the second thread idle at every synchronisation.
    """
    import os
    import signal
    import subprocess
    import sys
    import time

    from benchmark.run.runner import _die_with_parent

    threads = str(max(1, (os.cpu_count() or 1) // jobs))
    env = dict(os.environ, OMP_NUM_THREADS=threads, MKL_NUM_THREADS=threads, SCENEBENCH_JOBS=str(jobs))
    procs = []
    try:
        for _ in range(jobs):
            procs.append(subprocess.Popen([sys.executable, "-m", "benchmark.cli", "run", *argv], env=env,
                                          preexec_fn=_die_with_parent() if sys.platform == "linux" else None))  # noqa: PLW1509 - no threads yet
            time.sleep(2)  # the earlier runner claims its first run before the next one looks
        return max(p.wait() for p in procs)
    except KeyboardInterrupt:  # each runner frees its claims and stops its fit, then this one exits
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
        raise


def reproduce(argv: list[str]) -> int:
    from benchmark.run.reproduce import reproduce as run_reproduce

    p = _parser("reproduce", "retrain one committed row from a fresh store and compare its predictions "
                             "with results/ byte for byte (exit 0: identical)")
    p.add_argument("row")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--profile", default="quick")
    p.add_argument("--experiment", default="table1", help="table1 (default), table1-by-scan or a study")
    p.add_argument("--results", type=Path, default=Path("results"))
    p.add_argument("--keep", action="store_true", help="keep the retrained run's folder")
    p.add_argument("--jobs", type=int, default=2,
                   help="runners the committed run shared the cores with (make table1's JOBS): the same threads")
    a = p.parse_args(argv)
    return run_reproduce(a.row, a.seed, a.profile, a.experiment, a.results, a.keep, a.jobs)


def report(argv: list[str]) -> int:
    from benchmark.report import build_report

    p = _parser("report", "rebuild an experiment's tables and figures from MLflow alone")
    p.add_argument("experiment")
    _common(p)
    p.add_argument("--out", default="results")
    a = p.parse_args(argv)
    _use_extra_rows(a)
    from benchmark.store import tracking

    tracking.check_access()
    return build_report(a.experiment, a.profile, out=Path(a.out), data=a.data, scannet_root=a.scannet_root,
                        seeds=a.seeds)


def compare(argv: list[str]) -> int:
    from benchmark.report.compare import compare_rows

    p = _parser("compare", "two Table 1 rows against each other: the difference with its seed-aware interval, "
                           "P(a > b), the verdict, and the seeds a difference needs")
    p.add_argument("a")
    p.add_argument("b")
    p.add_argument("--profile", default="quick")
    p.add_argument("--protocol", default="rooms", choices=("rooms", "by_scan"),
                   help="rooms: the held-out test rooms (default); by_scan: the paper's by-scan protocol")
    p.add_argument("--data", default="synthetic", choices=SOURCES)
    p.add_argument("--scannet-root", default=None)
    p.add_argument("--results", type=Path, default=Path("results"),
                   help="where the committed predictions are read when the store lacks the runs")
    p.add_argument("--extra-rows", default=None, type=Path,
                   help="your own backbones' rows file (docs/own_model.md), to compare one of them")
    a = p.parse_args(argv)
    _use_extra_rows(a)
    from benchmark.store import tracking

    tracking.check_access()
    print(compare_rows(a.a, a.b, a.profile, a.protocol, a.results, a.data, a.scannet_root))
    return 0


def import_records(argv: list[str]) -> int:
    from benchmark.store.records import folder, import_records

    p = _parser("import", "load the run records under results/<profile>/records/ into the current store "
                          "(MLFLOW_TRACKING_URI, default sqlite:///mlflow.db) as FINISHED runs; runs whose key the "
                          "store holds finished already are skipped")
    p.add_argument("--profile", default="quick")
    p.add_argument("--results", type=Path, default=Path("results"))
    a = p.parse_args(argv)
    out_dir = a.results / a.profile
    from benchmark.store import tracking

    tracking.check_access()
    if not folder(out_dir).is_dir():
        raise UsageError(f"{folder(out_dir)}: no run records (a report writes them: `make table1 PROFILE={a.profile}`)")
    return 1 if import_records(out_dir, a.profile).failed else 0


def classify(argv: list[str]) -> int:
    from benchmark.train.classify import classify_scan

    p = _parser("classify", "scene type and top-3 probabilities of one scan")
    p.add_argument("scan", type=Path, help="a .ply (with or without ScanNet's .txt beside it) or a scan folder")
    p.add_argument("--checkpoint", required=True, type=Path)
    a = p.parse_args(argv)
    for line in classify_scan(a.scan, a.checkpoint):
        print(line)
    return 0


def links(argv: list[str]) -> int:
    from benchmark.store import tracking

    p = _parser("links", "the MLflow UI's runs table of every experiment in the store (model-training view)")
    p.add_argument("--url", default="http://127.0.0.1:5000", help="where `make ui` serves the store")
    a = p.parse_args(argv)
    c = tracking.client()
    for exp in c.search_experiments():
        if exp.name != "Default":
            tracking.experiment_id(c, exp.name)  # an older store gets the view tag too
            print(f"  {exp.name:<18} {tracking.runs_page(a.url, exp.experiment_id)}")
    return 0

"""The runner: trains, evaluates and scores every run of an experiment (benchmark/experiments/specs.py) not finished yet.

``scenebench run EXPERIMENT --profile P`` trains every run (row x seed) that MLflow does not
hold as FINISHED yet. A run is identified by its ``run_key`` tag: a hash of the experiment,
row, profile, seed and the text of every config file and override that defines it. An
interrupted run resumes from its ``last.ckpt`` into the same MLflow run (the CLI's run
folder); a failed one is retried. Two ``run`` processes on one store never train the same run
twice: each run is claimed with an exclusive, non-blocking file lock (released by the kernel
when its holder dies, so a killed runner never leaves a stale claim).
"""
from __future__ import annotations

import contextlib
import fcntl
import functools
import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

from benchmark.errors import RunTakenOver, UsageError
from benchmark.experiments.specs import RunSpec, finished_run, load_experiment, run_specs, source_spec
from benchmark.run.fit_process import FitProcess, forkable
from benchmark.store import tracking
from benchmark.train.timing import RUN_T0_ENV, process_age


# --- claiming a run ----------------------------------------------------------------------------
def run_dir(spec: RunSpec, root: Path = Path("runs")) -> Path:
    """The run's folder as ``scenebench fit`` names it (benchmark/train/lightning_cli.py: run_dir)."""
    return root / spec.experiment / f"{spec.run_key}-s{spec.seed}"


@contextmanager
def claim(spec: RunSpec, root: Path = Path("runs")):
    """Yield the run's claim when this runner holds it, None when another runner does.

    A file lock under ``root`` is the fast path between runners of one checkout; the claim in the
    tracking store (benchmark/run/claims.py) is the guard between runners anywhere. The caller sets
    ``ok`` and ``error`` on the claim before leaving the block.
    """
    from benchmark.run.claims import store_claim

    lock_dir = root / spec.experiment / "locks"
    lock_dir.mkdir(parents=True, exist_ok=True)
    fd = os.open(lock_dir / f"{spec.run_key}.lock", os.O_CREAT | os.O_RDWR, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            yield None
            return
        try:
            tags = {"claim.experiment": spec.experiment, "claim.row": spec.row, "claim.seed": spec.seed}
            with store_claim(spec.run_key, tags, run_dir(spec, root)) as held:
                yield held
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def fit_command(spec: RunSpec, data_root: Path, devices: str | None) -> list[str]:
    """The ``scenebench fit`` that trains a run (``fit ...``, the arguments after the program):
    the same command a user types for one model, so ``--profile`` brings in the same config
    layers (benchmark.store.config)."""
    cmd = ["fit", "--profile", spec.profile]
    for c in spec.configs:
        cmd += ["--config", c]
    cmd += ["--experiment", spec.experiment, "--row", spec.row, "--seed_everything", str(spec.seed),
            "--data.data_root", str(data_root), "--run_key", spec.run_key]
    if devices:
        cmd += ["--trainer.devices", str(devices)]
    return cmd + spec.overrides


def _die_with_parent():
    """A ``preexec_fn`` that makes the child SIGKILLed when this process dies (Linux; elsewhere None).

    A killed runner must not leave its training child running: the run's claim dies with the
    runner, so a re-run would train the same run folder beside the orphan.
    """
    try:
        import ctypes

        prctl = ctypes.CDLL(None, use_errno=True).prctl  # resolved here: the child only calls it
    except (OSError, AttributeError):
        return None
    parent = os.getpid()

    def preexec() -> None:
        prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        if os.getppid() != parent:  # the runner died before prctl: nobody will send the signal
            os._exit(1)

    return preexec


class Progress:
    """``[3/12, 4 min in, about 20 min left]`` before each run of an experiment: runs finished in
    the store (by any runner), time since this runner started, and what the runs not finished
    should take on the runners side by side (``--jobs``), from the measured costs
    (benchmark/experiments/costs.py: the estimate ``run`` prints first). Where a run has no estimate, the line
    says nothing of the time left rather than a wrong number."""

    def __init__(self, specs: list[RunSpec], profile: str):
        from benchmark.experiments.costs import costs_path, load_costs

        self.specs, self.t0 = specs, time.time()
        self.jobs = max(1, int(os.environ.get("SCENEBENCH_JOBS", "1")))
        self.costs = load_costs(costs_path(profile))

    def done(self) -> int:
        return sum(finished_run(s) is not None for s in self.specs)

    def label(self) -> str:
        from benchmark.experiments.costs import left_text

        todo = [s for s in self.specs if finished_run(s) is None]
        text = f"[{len(self.specs) - len(todo) + 1}/{len(self.specs)}, {(time.time() - self.t0) / 60:.0f} min in"
        left = left_text(todo, self.costs, self.jobs)
        return text + (f", {left} left]" if left else "]")


class Deadline(KeyboardInterrupt):
    """The runner's deadline (``run --until``) has come: its runs stop as at Ctrl-C (their claims
    ``interrupted``, the training child stopped) and resume from their last checkpoint next time."""


DEADLINE_ENV = "SCENEBENCH_DEADLINE"  # seconds since the epoch (`run --until`); the runners read it too
DEADLINE_STATUS = 3  # `run`'s exit status when runs were left for the deadline


def deadline() -> float | None:
    value = os.environ.get(DEADLINE_ENV)
    return float(value) if value else None


@contextmanager
def _alarm(at: float | None):
    """SIGALRM at ``at`` raises :class:`Deadline` in this (the main) thread."""
    if at is None:
        yield
        return

    def ring(signum, frame):
        raise Deadline

    old = signal.signal(signal.SIGALRM, ring)
    signal.setitimer(signal.ITIMER_REAL, max(0.01, at - time.time()))
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def fits(seconds: float | None, at: float | None) -> bool | None:
    """Whether a run of estimate ``seconds`` should end before the deadline ``at`` if it started
    now: True or False, None where it has no estimate."""
    if at is None:
        return True
    return None if seconds is None else time.time() + seconds <= at


def _head(spec: RunSpec, label: str) -> str:
    return f"[{spec.experiment}] {label}" if label else f"[{spec.experiment}]"


def _accuracy(spec: RunSpec) -> str:
    """``, acc 71.2 %`` of the finished run, and on a server store its page in the UI."""
    run = finished_run(spec)
    if run is None:
        return ""
    m = run.data.metrics
    acc = m.get("val_best/acc", m.get("val/acc", m.get("test/acc")))
    text = f", acc {100 * acc:.1f} %" if acc is not None else ""
    if "test/acc" in m and "val_best/acc" in m:
        text += f" (test {100 * m['test/acc']:.1f} %)"
    uri = tracking.tracking_uri()
    if uri.startswith(("http://", "https://")):
        text += f" ({tracking.run_page(uri, run.info.experiment_id, run.info.run_id)})"
    return text


def _train(spec: RunSpec, data_root: Path, devices: str | None, label: str = "", held=None) -> bool:
    """Train the run in a child process; False when it fails, or when ``held`` (its claim) is
    lost to another runner meanwhile: the child is then killed."""
    cmd = fit_command(spec, data_root, devices)
    print(f"{_head(spec, label)} training {spec.row} seed {spec.seed}", flush=True)
    t0 = time.time()
    started = {RUN_T0_ENV: f"{t0:.3f}"}  # the fit's start-up part (benchmark/train/timing.py)
    proc, last = None, ""
    try:
        with _signals_held():  # a deadline or Ctrl-C while the child starts stops it once it is there
            proc = _start_fit(cmd, spec, started)
            if held is not None:
                held.on_lost = functools.partial(_kill, proc.pid)
                if held.lost.is_set():  # lost before the callback was in place
                    _kill(proc.pid)
        for line in proc.stderr:  # the fit's own stderr, passed on; its last line says why it failed
            sys.stderr.write(line)
            last = line.strip() or last
        ok = proc.wait() == 0
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM: free the run first, then stop the child
        if held is not None:
            held.release(False, "interrupted", interrupted=True)
        if proc is not None:
            _stop(proc, held, spec)
        raise
    if held is not None and held.lost.is_set():
        _taken_over(spec, t0)
        return False
    print(f"[{spec.experiment}] {spec.row} seed {spec.seed}: {'done' if ok else 'FAILED'} "
          f"in {time.time() - t0:.0f} s" + (_accuracy(spec) if ok else ""), flush=True)
    if not ok:
        _LAST_ERROR[spec.run_key] = last
    return ok


_LAST_ERROR: dict[str, str] = {}  # run key -> the last stderr line of its failed fit


def _start_fit(cmd: list[str], spec: RunSpec, started: dict):
    if sys.platform == "linux" and forkable(cmd):
        return FitProcess(cmd, spec.python_path, env=started)  # a user's own backbone: its folders on the path
    env = dict(os.environ, **started)
    if spec.python_path:
        env["PYTHONPATH"] = os.pathsep.join([*spec.python_path, os.environ.get("PYTHONPATH", "")])
    return subprocess.Popen([sys.executable, "-m", "benchmark.cli", *cmd], env=env, stderr=subprocess.PIPE,
                            text=True, errors="replace",
                            preexec_fn=_die_with_parent() if sys.platform == "linux" else None)  # noqa: PLW1509 - the child only calls prctl


@contextmanager
def _signals_held():
    """The signals that stop a runner (the deadline's SIGALRM, SIGINT, SIGTERM) wait while a fit
    child starts, and the first that came is raised on the way out, once there is a child to
    stop. Raised during the start, it would leave the forkserver to fork a child that nobody
    stops: on a busy machine the forkserver's imports take seconds, and such a child trained on
    until its runner exited, its MLflow run left RUNNING."""
    import threading

    if threading.current_thread() is not threading.main_thread():  # handlers are the main thread's
        yield
        return
    came: list[int] = []
    held = (signal.SIGALRM, signal.SIGINT, signal.SIGTERM)
    old = {s: signal.signal(s, lambda signum, frame: came.append(signum)) for s in held}
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
        if came:
            signal.raise_signal(came[0])  # its own handler now: Deadline or KeyboardInterrupt


def _after_finish(spec: RunSpec, seconds: float, startup: float | None = None) -> None:
    """A run the runner has just finished: its cost (benchmark.experiments.costs), its headline numbers in %
    (the runs table's columns) and the older runs of its row and seed marked superseded."""
    from benchmark.experiments.costs import record

    run = finished_run(spec)
    if run is not None:
        with contextlib.suppress(Exception):  # a store hiccup costs the estimate one run, not the run
            record(run.info.run_id, seconds, startup)
        with contextlib.suppress(Exception):  # nor does the runs table's view
            tracking.headline(run.info.run_id)
            tracking.mark_superseded(spec.experiment)


def _taken_over(spec: RunSpec, t0: float) -> None:
    print(f"[{spec.experiment}] {spec.row} seed {spec.seed}: stopped after {time.time() - t0:.0f} s: another "
          f"runner took the run over (this runner's claim expired: it was suspended, or could not reach the store)",
          flush=True)


def _stop(proc, held, spec: RunSpec) -> None:
    """An interrupted fit: SIGINT (Lightning shuts down and writes its files), SIGKILL after
    ``STOP_S``; its MLflow run then ends KILLED, and the next ``run`` resumes it from last.ckpt.
    The run is the one its run folder names, and any of the run key still RUNNING: a fit killed
    before it wrote its folder's run id (a busy machine) would leave its run RUNNING."""
    with contextlib.suppress(ProcessLookupError):
        os.kill(proc.pid, signal.SIGINT)
    try:
        proc.wait(timeout=STOP_S)
    except subprocess.TimeoutExpired:
        _kill(proc.pid)
        proc.wait()
    with contextlib.suppress(Exception):  # the store is gone too: the run stays as it was
        training = {held.training_run() if held is not None else None}
        training |= {r.info.run_id for r in tracking.find_runs(spec.experiment, "RUNNING",
                                                                **{tracking.RUN_KEY: spec.run_key})}
        for run_id in training - {None}:
            tracking.client().set_terminated(run_id, "KILLED")


STOP_S = 10.0


def _kill(pid: int) -> None:
    with contextlib.suppress(ProcessLookupError):  # it has just ended by itself
        os.kill(pid, signal.SIGKILL)


def _evaluate(spec: RunSpec, data_root: Path, label: str = "", held=None) -> bool:
    """Evaluation-only run: the finished source run's best checkpoint on edited evaluation scenes.
    Nothing is recorded when ``held`` (its claim) was lost meanwhile: the taker records it."""
    from benchmark.train.baselines import data_settings
    from benchmark.train.evaluate import evaluate_checkpoint, log_evaluation_run

    src = finished_run(source_spec(spec))
    if src is None:
        return False
    ckpt = Path(src.data.tags["run_dir"]) / "best.ckpt"
    data = data_settings(spec.profile, data_root)
    data.pop("synth", None)
    variant = {spec.params["key"].split(".", 1)[1]: spec.params["value"]}
    print(f"{_head(spec, label)} evaluating {spec.params['source_row']} with {variant} seed {spec.seed}", flush=True)
    t0 = time.time()
    try:
        test = bool(load_experiment(spec.experiment).get("submission", False))
        [(metrics, rows, test_rows)] = evaluate_checkpoint(ckpt, data, [variant], test=test)
        if held is not None and held.lost.is_set():
            _taken_over(spec, t0)
            return False
        log_evaluation_run(spec, variant, metrics, rows, src, data_root, test_rows)
    except Exception as e:  # noqa: BLE001 - one failed run must not stop the others
        print(f"[{spec.experiment}] {spec.row} seed {spec.seed}: FAILED: {type(e).__name__}: {e}", file=sys.stderr)
        _LAST_ERROR[spec.run_key] = f"{type(e).__name__}: {e}"
        return False
    return True


def _baseline(spec: RunSpec, data_root: Path, label: str = "", held=None) -> bool:
    """A baseline row's run; recorded FAILED when ``held`` (its claim) was lost meanwhile."""
    from benchmark.train.baselines import run_baseline

    print(f"{_head(spec, label)} baseline {spec.row} seed {spec.seed}", flush=True)
    t0 = time.time()
    try:  # run_baseline marks its MLflow run FAILED itself before re-raising
        run_baseline(spec, data_root, lost=None if held is None else held.lost.is_set)
    except RunTakenOver:
        _taken_over(spec, t0)
        return False
    except Exception as e:  # noqa: BLE001 - one failed row must not stop the others
        print(f"[{spec.experiment}] {spec.row} seed {spec.seed}: FAILED: {type(e).__name__}: {e}", file=sys.stderr)
        _LAST_ERROR[spec.run_key] = f"{type(e).__name__}: {e}"
        return False
    return True


def run_order(specs: list[RunSpec], seconds: dict[str, float | None]) -> list[RunSpec]:
    """The order the runners take runs in: rows that others wait for first (a long prerequisite,
    the multi-task net, then trains beside the other rows instead of alone at the end), then the
    runs with a measured cost (``seconds``: run key -> estimate, benchmark.experiments.costs),
    longest first, then those without one in the experiment's order. Longest first leaves the
    short runs to fill in at the end, instead of a long run alone on one runner while the others
    idle; under a deadline it starts the long runs while they still fit."""
    gating = {r for s in specs for r in s.after}

    def key(spec: RunSpec):
        est = seconds.get(spec.run_key)
        return (spec.row not in gating, est is None, -(est or 0.0))

    return sorted(specs, key=key)


def announce(name: str, specs: list[RunSpec], profile: str, jobs: int) -> None:
    """``[table1] 28 runs to train (0 finished): about 3.9 h with JOBS=2 on this machine``, from the
    measured costs (benchmark/experiments/costs.py); printed once, before the first run."""
    from benchmark.experiments.costs import costs_path, eta_text, load_costs, run_seconds_by_key

    where = costs_path(profile)
    table = load_costs(where)
    todo = [s for s in run_order(specs, run_seconds_by_key(specs, table)) if finished_run(s) is None]
    if not todo:
        return
    print(f"[{name}] {len(todo)} run{'s' * (len(todo) != 1)} to train ({len(specs) - len(todo)} finished): "
          f"{eta_text(todo, table, jobs, where)}", flush=True)
    trained = next((s for s in todo if s.configs), None)  # a baseline has no data loaders
    workers = int((trained.config.get("data") or {}).get("num_workers") or 0) if trained else 0
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    if workers * jobs > cores:  # torch warns at every loader of every run; once is enough
        print(f"[{name}] note: the {profile} profile's data loaders start {workers} worker processes each, "
              f"{workers * jobs} with JOBS={jobs}, on {cores} cores: slower than it need be here, as expected of a "
              f"profile sized for another machine", flush=True)


def run_experiment(name: str, profile: str, data: str = "synthetic", scannet_root: str | None = None,
                   seeds: str | None = None, devices: str | None = None, retries: int = 1,
                   only_rows: set[str] | None = None) -> int:
    from benchmark.experiments.costs import run_seconds_by_key
    from benchmark.store.dataset import ensure_data

    if only_rows is None and not run_specs(name, profile, seeds):  # before any data is made for it
        raise UsageError(f"experiment {name!r} has no runs for profile {profile!r}: its YAML gives rows or values "
                         f"for other profiles only")
    ref = ensure_data(profile, data, scannet_root)
    data_root = ref.root
    every = run_specs(name, profile, seeds, ref.identity())
    unknown = sorted(set(only_rows or ()) - {s.row for s in every})
    if unknown:
        raise UsageError(f"experiment {name!r} has no row {unknown[0]!r} for profile {profile!r}")
    specs = [s for s in every if only_rows is None or s.row in only_rows]
    exp = load_experiment(name)
    if "source" in exp:  # the trained models come first (they are that experiment's runs)
        rows = {s.params["source_row"] for s in specs}
        status = run_experiment(exp["source"], profile, data, scannet_root, seeds, devices, retries, only_rows=rows)
        if status:
            return status
    failures: dict[str, int] = {}
    progress = Progress(specs, profile)
    already = progress.done()
    if already == len(specs):
        print(f"[{name}] {already}/{len(specs)} runs already finished: nothing to train", flush=True)
        return 0
    if "SCENEBENCH_JOBS" not in os.environ:  # one of --jobs runners: the parent has announced them
        announce(specs[0].experiment, specs, profile, 1)
    at, left = deadline(), []
    seconds = run_seconds_by_key(specs, progress.costs)  # costs.csv is read once
    pending = run_order(specs, seconds)
    with _alarm(at):
        status = _run_pending(name, specs, pending, progress, failures, data_root, devices, retries,
                              (at, seconds), left)
    return DEADLINE_STATUS if left and status else status


def _run_pending(name: str, specs: list[RunSpec], pending: list[RunSpec], progress: Progress, failures: dict,
                 data_root: Path, devices: str | None, retries: int, deadline: tuple[float | None, dict],
                 left: list) -> int:
    """Train every run of ``pending`` (run_experiment); with a deadline (``deadline``: its time and
    each run key's estimate), start none that would end after it (``left``: those left for it), nor
    one whose prerequisite is left (a runner would otherwise wait for it until the deadline). A
    run without a measured cost starts only when no run with one fits, other than those another
    runner trains (``elsewhere``: held at this runner's last try; waiting for them left a core idle)."""
    at, seconds = deadline
    first_run = True
    elsewhere: set[str] = set()
    while pending:
        progressed = False
        for spec in list(pending):
            if finished_run(spec) is not None:
                pending.remove(spec)
                progressed = True
                continue
            waiting = [s for s in specs if s.row in spec.after and s.seed == spec.seed]
            if any(s in left for s in waiting):  # it cannot start before its prerequisite: it is left too
                pending.remove(spec)
                left.append(spec)
                progressed = True
                continue
            if any(finished_run(s) is None for s in waiting):
                continue
            fit = fits(seconds.get(spec.run_key), at)
            if fit is False:
                pending.remove(spec)
                left.append(spec)
                progressed = True
                continue
            if fit is None and any(fits(seconds.get(s.run_key), at) is True
                                   for s in pending if s is not spec and s.run_key not in elsewhere):
                continue
            with claim(spec) as mine:
                if not mine or finished_run(spec) is not None:
                    if mine:  # held, but another runner finished it just before
                        mine.skipped = True
                    else:
                        elsewhere.add(spec.run_key)
                    continue  # another runner trains it: look again on the next pass
                elsewhere.discard(spec.run_key)
                label, t0 = progress.label(), time.time()
                startup, first_run = (process_age() if first_run else None), False  # the runner's own start-up
                if spec.is_evaluation:
                    ok = _evaluate(spec, data_root, label, held=mine)
                elif spec.baseline:
                    ok = _baseline(spec, data_root, label, held=mine)
                else:
                    ok = _train(spec, data_root, devices, label, held=mine)
                if ok:
                    _after_finish(spec, time.time() - t0, startup)
                mine.ok, mine.error = ok, "" if ok else _LAST_ERROR.get(spec.run_key, "failed")
                if mine.lost.is_set():  # not a failure: the taker trains it, this runner waits for it
                    progressed = True
                    continue
            if ok:
                pending.remove(spec)
                progressed = True
            else:
                failures[spec.row] = failures.get(spec.row, 0) + 1
                if failures[spec.row] > retries:
                    pending.remove(spec)
                    print(f"[{name}] giving up on {spec.row} seed {spec.seed}", file=sys.stderr)
                progressed = True
        if pending and not progressed:
            time.sleep(5)  # runs held by another runner, or waiting on rows they train
    missing = [f"{s.row}/s{s.seed}" for s in specs if finished_run(s) is None]
    if missing:
        if not left:  # those left for the deadline: `run --until` ends with a line of its own
            print(f"scenebench: {name}: not finished: {', '.join(missing)}", file=sys.stderr)
        return 1
    return 0

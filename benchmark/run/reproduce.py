"""``scenebench reproduce ROW --seed K``: retrain one committed row from a fresh store and compare.

The row's run (and the runs it waits for: the predicted class histogram reads the multi-task
net) is trained again by ``scenebench run`` in a new working folder with a new SQLite store and
new run folders, on this checkout's data (the profile's data folder, linked in: the data is
fingerprinted into every run key, so other data would be other runs). Its predictions are then
written by the report's own writer (benchmark.report.predictions) and compared byte for byte
with the committed ``results/<profile>/predictions/<split>/<row>/seed<k>.csv.gz`` of every split
that is committed (test, val or by_scan). Prints ``identical`` per file, or the first differing
scans and the accuracy difference; the exit status is 0 only when every file is identical.
The CPU and the seconds are printed, for results/README.md's list of reproduced rows; before the
retraining, ``run`` prints its estimate from the committed ``costs.csv`` (benchmark/experiments/costs.py). The
training gets the torch threads the committed runs had (``costs.csv``'s ``threads``; else those of
one of ``jobs`` runners): a reduction over other threads rounds otherwise, and the multi-task
net's smoke run trained on one thread and on two differs in every scan's probabilities.
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

from benchmark.errors import UsageError

SHOWN = 5  # differing scans printed per file


def cpu_model() -> str:
    """This machine's CPU kind (benchmark.store.identity.cpu_kind), with the number of cores it has."""
    from benchmark.store.identity import cpu_kind

    return f"{cpu_kind()}, {os.cpu_count()} cores"


def committed_kinds(out_dir: Path, experiment: str, rows: list[str]) -> list[str]:
    """The CPU kinds that trained the committed runs of these rows (costs.csv's ``cpu``)."""
    from benchmark.experiments.costs import cpu_kinds, load_costs

    costs = load_costs(out_dir / "costs.csv")
    if costs is None:
        return []
    return cpu_kinds(costs[(costs["experiment"] == experiment) & costs["row"].isin(rows)])


def kind_note(committed: list[str], here: str) -> str | None:
    """Why byte identity is not to be expected here, if it is not: the committed runs came from
    another kind of CPU (or an unrecorded one)."""
    if not committed:
        return "costs.csv does not say which CPU kind trained the committed runs: identity is not guaranteed"
    if here in committed and len(committed) == 1:
        return None
    return (f"the committed runs were trained on {'; '.join(committed)}; this machine is {here}: on another "
            f"kind of CPU the numbers differ in their last bits, so byte identity is not to be expected")


def committed_files(out_dir: Path, experiment: str, row: str, seed: int) -> dict[str, Path]:
    """split -> the committed predictions file of the row's seed, for each split that has one."""
    from benchmark.report.predictions import BY_SCAN, folder, seed_file

    splits = ("val",) if experiment == BY_SCAN else ("test", "val")
    return {s: p for s in splits if (p := seed_file(folder(out_dir, experiment, s) / row, seed)).is_file()}


def compare(committed: Path, new: Path) -> tuple[bool, str]:
    """(identical, what differs): bytes first; else the scans whose prediction or probabilities
    differ and the accuracy of each file."""
    from benchmark.report.predictions import file_bytes

    if file_bytes(committed) == file_bytes(new):  # the CSVs' bytes, gzip'd or not
        return True, "identical"
    a, b = pd.read_csv(committed), pd.read_csv(new)
    if list(a["scene_id"]) != list(b["scene_id"]):
        gone, added = sorted(set(a["scene_id"]) - set(b["scene_id"])), sorted(set(b["scene_id"]) - set(a["scene_id"]))
        return False, f"other scans: {len(gone)} committed only (first {gone[:1]}), {len(added)} new only (first {added[:1]})"
    probs = [c for c in a.columns if c.startswith("prob_")]
    differ = a.index[(a["prediction"] != b["prediction"]) | (a[probs] != b[probs]).any(axis=1)]
    acc_a = 100 * float((a["prediction"] == a["target"]).mean())
    acc_b = 100 * float((b["prediction"] == b["target"]).mean())
    scans = ", ".join(f"{a.at[i, 'scene_id']} ({a.at[i, 'prediction']} -> {b.at[i, 'prediction']})"
                      for i in differ[:SHOWN])
    return False, (f"{len(differ)} of {len(a)} scans differ, first: {scans}; accuracy {acc_a:.2f} % committed, "
                   f"{acc_b:.2f} % now ({acc_b - acc_a:+.2f} pp)")


def committed_threads(out_dir: Path, experiment: str, row: str) -> int | None:
    """The torch threads of the row's committed runs (costs.csv), when they all had the same."""
    from benchmark.experiments.costs import load_costs

    costs = load_costs(out_dir / "costs.csv")
    if costs is None or "threads" not in costs:
        return None
    line = costs[(costs["experiment"] == experiment) & (costs["row"] == row)]
    value = str(line["threads"].iloc[0]) if len(line) else ""
    return int(value) if value.isdigit() else None


def _rows_needed(experiment: str, profile: str, row: str, seed: int) -> list[str]:
    from benchmark.experiments.specs import run_specs

    specs = run_specs(experiment, profile, str(seed))
    mine = [s for s in specs if s.row == row]
    if not mine:
        raise UsageError(f"experiment {experiment!r} has no row {row!r} for profile {profile!r}")
    return [row, *mine[0].after]


def reproduce(row: str, seed: int, profile: str = "quick", experiment: str = "table1",
              results: Path = Path("results"), keep: bool = False, jobs: int = 2) -> int:
    """Retrain and compare (module docstring). ``jobs``: the runners the committed run shared the
    cores with (``make table1``'s JOBS, 2 by default), for its threads where costs.csv has none."""
    from benchmark.experiments.specs import run_specs
    from benchmark.report.frames import finished_runs_by_spec
    from benchmark.report.predictions import folder, has_test, write_predictions
    from benchmark.store.dataset import data_ref

    out_dir = Path(results) / profile
    committed = committed_files(out_dir, experiment, row, seed)
    if not committed:
        raise UsageError(f"{out_dir}/predictions: no committed file of row {row!r} seed {seed} ({experiment})")
    rows = _rows_needed(experiment, profile, row, seed)
    ref = data_ref(profile)
    ref.root.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="scenebench-reproduce-"))
    link = work / ref.root
    link.parent.mkdir(parents=True, exist_ok=True)
    link.symlink_to(ref.root.resolve(), target_is_directory=True)
    store = f"sqlite:///{work / 'mlflow.db'}"
    known = [t for r in reversed(rows) if (t := committed_threads(out_dir, experiment, r))]  # a trained source first
    threads = str(known[0] if known else max(1, (os.cpu_count() or 1) // max(1, jobs)))
    print(f"reproduce: {experiment} {', '.join(rows)} seed {seed} ({profile}) in {work}, a fresh store, "
          f"{threads} thread{'s' * (threads != '1')} a run; on {cpu_model()}", flush=True)
    from benchmark.store.identity import cpu_kind

    note = kind_note(committed_kinds(out_dir, experiment, rows), cpu_kind())
    if note:
        print(f"reproduce: note: {note}", flush=True)
    t0 = time.time()
    cmd = [sys.executable, "-m", "benchmark.cli", "run", experiment, "--profile", profile, "--seeds", str(seed),
           "--rows", ",".join(rows)]
    env = {**os.environ, "MLFLOW_TRACKING_URI": store, "OMP_NUM_THREADS": threads, "MKL_NUM_THREADS": threads,
           "SCENEBENCH_COSTS": str((out_dir / "costs.csv").resolve())}  # the estimate: the committed runs' costs
    status = subprocess.call(cmd, cwd=work, env=env)
    if status:
        print(f"reproduce: retraining failed (exit {status}); the folder is kept: {work}", file=sys.stderr)
        return status
    seconds = time.time() - t0
    os.environ["MLFLOW_TRACKING_URI"] = store  # the fresh store (tracking.client is one per URI)
    spec = [s for s in run_specs(experiment, profile, str(seed), ref.identity()) if s.row == row]
    runs = finished_runs_by_spec(spec).get(row, [])
    same = True
    for split, path in committed.items():
        chosen = [r for r in runs if split != "test" or has_test(r)]
        new = write_predictions(folder(work / "results" / profile, experiment, split), {row: chosen},
                                split=split) / row / f"seed{seed}.csv.gz"
        ok, text = compare(path, new) if new.is_file() else (False, f"the new run has no {split} predictions")
        same &= ok
        print(f"{path}: {text}", flush=True)
    print(f"reproduce: {row} seed {seed}: {'identical' if same else 'DIFFERENT'} after {seconds:.0f} s "
          f"on {cpu_model()}", flush=True)
    if keep or not same:
        print(f"reproduce: the retrained run's folder is kept: {work}")
    else:
        import shutil

        shutil.rmtree(work, ignore_errors=True)
    return 0 if same else 1

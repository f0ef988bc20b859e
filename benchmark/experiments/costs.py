"""What runs cost, as measured, and how long the runs still to train will take on this machine.

Every run the runner finishes gets three records (``record``): ``workload/run_s``, the seconds
the runner spent on it, ``workload/matmul_gflops``, this machine's single-thread float32 matmul
rate (``matmul_gflops``, a probe of a fraction of a second), and the tag ``machine.device`` (``cpu``
or ``cuda``). A training run that was resumed trained only part of its epochs in its last attempt
(``workload/epochs_run`` of ``workload/max_epochs``, logged by benchmark.train.callbacks.CostMeter);
its cost is that attempt's seconds plus its earlier epochs' (``earlier_attempts_s``: from the run's
start to the end of the epoch before the last attempt's first, ``train/loss``'s timestamp), not
that attempt scaled to all epochs: the multi-task net's stages cost 1 to 5 minutes an epoch, so a
resumed fine-tuning stage scaled to all epochs overstates the run by a third. Where the history
lacks that epoch, the last attempt is scaled. A run resumed more than once also counts the time
between its earlier attempts.

Every report writes ``results/<profile>/costs.csv`` (``write_costs``): per experiment and row, the
median cost of its finished runs, the device they ran on, their median matmul rate, the data they
read, and where the seconds went (``<part>_s``: training steps, validation, test, checkpointing,
tracking, the rest of the fit, start-up, the final upload and the runner's own; benchmark/train/timing.py)
and the torch threads its runs had (``threads``: ``scenebench reproduce`` trains with as many,
since reductions over other threads round otherwise); ``costs.md`` beside it shows each row's
time split in % of its minutes and flags a part other than training steps above 10 %.
Before a ``run`` trains anything it prints the runs to train and their expected wall time
(``eta_text``): each run's measured cost scaled by the ratio of the two machines' matmul rates,
laid out on ``--jobs`` runners in the runner's order. A run whose row has no measured cost, one
measured on another kind of device or on other data, gets no estimate; it is named instead. The
runners' own start-up (imports and the data check, about 10-20 s each on the 2-core machine,
recorded as ``workload/runner_startup_s`` on a runner's first run; the ``runner_startup_s`` column)
comes first on each runner, which start 2 s apart. A row whose epochs changed since its cost was
measured (the ``epochs`` column, ``workload/max_epochs``; for a file written before the column,
the row's run records beside it) has its training steps and validation scaled to the new epochs.
A run of the doubling test (convergence: Table 1's rows at twice their epochs) whose row it has not
measured yet costs its Table 1 row's measurement so scaled (``RunSpec.cost_of``): the runners take
the multi-task net first, and ``--until`` knows what fits.
"""
from __future__ import annotations

import heapq
import os
import time
from pathlib import Path

import numpy as np
import pandas as pd

from benchmark.store import tracking

RUN_S, MATMUL, EPOCHS_RUN, MAX_EPOCHS = ("workload/run_s", "workload/matmul_gflops", "workload/epochs_run",
                                         "workload/max_epochs")
DEVICE_TAG = "machine.device"
# where a run's seconds go (benchmark/train/timing.py): the fit's parts, its start-up and its upload at the
# end, and ``runner``: what the runner spent around the fit's process (claims, look-ups, its exit)
SPLIT = ("train_steps", "validation", "test", "checkpoint", "tracking", "other", "startup", "finalize", "runner")
STARTUP = "workload/runner_startup_s"  # on a runner's first run: its process start to that run's start
COLUMNS = ["experiment", "row", "runs", "seconds", "device", "matmul_gflops", "data", *(f"{p}_s" for p in SPLIT),
           "runner_startup_s", "threads", "cpu", "epochs"]
CPU_TAG = "machine.cpu"  # benchmark.train.provenance.CPU_TAG (not imported: it brings torch)


def device_kind() -> str:
    """``cuda`` where an NVIDIA driver is present (Lightning then trains on the GPU), else ``cpu``;
    no torch import (a runner does not need one)."""
    return "cuda" if os.path.exists("/dev/nvidiactl") else "cpu"


_RATE: list[float] = []


def matmul_gflops() -> float:
    """This machine's float32 matmul rate on one thread (GFLOP/s): the best of a few 256-cube
    products (about 0.2 s), measured once per process. One thread, whatever the runner's share of
    the cores, so that rates compare between machines and JOBS settings."""
    if not _RATE:
        from threadpoolctl import threadpool_limits

        a = np.random.default_rng(0).standard_normal((256, 256), dtype=np.float32)
        best = float("inf")
        with threadpool_limits(1):
            deadline = time.perf_counter() + 0.2
            while time.perf_counter() < deadline or best == float("inf"):
                t = time.perf_counter()
                for _ in range(4):
                    a @ a
                best = min(best, (time.perf_counter() - t) / 4)
        _RATE.append(2 * 256 ** 3 / best / 1e9)
    return _RATE[0]


def record(run_id: str, seconds: float, startup: float | None = None) -> None:
    """The cost of a run the runner has just finished, in its MLflow run (``startup``: the runner's
    own, on its first run)."""
    c = tracking.client()
    c.log_metric(run_id, RUN_S, float(seconds))
    if startup is not None:
        c.log_metric(run_id, STARTUP, float(startup))
    c.log_metric(run_id, MATMUL, matmul_gflops())
    c.set_tag(run_id, DEVICE_TAG, device_kind())
    m = c.get_run(run_id).data.metrics
    if "workload/time/fit" in m:  # a training run: the rest of the runner's seconds are its own
        inside = sum(m.get(f"workload/time/{p}", 0.0) for p in ("fit", "startup", "finalize"))
        c.log_metric(run_id, "workload/time/runner", max(0.0, float(seconds) - inside))


def _scale(m: dict) -> float:
    done, total = m.get(EPOCHS_RUN), m.get(MAX_EPOCHS)
    return total / done if done and total and done < total else 1.0


def run_cost(run) -> float | None:
    """A finished run's seconds for all its epochs (module docstring), None when never measured."""
    earlier = earlier_attempts_s(run)
    if earlier is None:
        return _metrics_cost(run.data.metrics)
    return float(run.data.metrics[RUN_S]) + earlier


def earlier_attempts_s(run) -> float | None:
    """A resumed run's seconds before its last attempt: from its start to the end of the epoch
    before the last attempt's first (the first ``train/loss`` logged at that epoch). None where
    it was not resumed, or its history lacks that epoch."""
    m = run.data.metrics
    done, total = m.get(EPOCHS_RUN), m.get(MAX_EPOCHS)
    if RUN_S not in m or not done or not total or done >= total:
        return None
    before = round(total - done) - 1  # the last epoch the earlier attempts finished
    ends = [h.timestamp for h in tracking.client().get_metric_history(run.info.run_id, "train/loss")
            if h.step == before]
    if not ends or not run.info.start_time or min(ends) <= run.info.start_time:
        return None
    return (min(ends) - run.info.start_time) / 1000.0


def _metrics_cost(metrics: dict) -> float | None:
    """A run's cost from its latest metric values alone (a store's run, or a record's): a resumed
    run's last attempt scaled to all epochs, :func:`run_cost`'s fallback."""
    seconds = metrics.get(RUN_S)
    return None if seconds is None else float(seconds) * _scale(metrics)


def run_split(run, cost: float | None = None) -> dict[str, float]:
    """part -> seconds of a finished run (scaled like its cost, ``cost`` where the caller has it:
    a resumed run's reads its metric history); NaN where the run has no record."""
    m = run.data.metrics
    cost = run_cost(run) if cost is None else cost
    scale = cost / float(m[RUN_S]) if cost and m.get(RUN_S) else _scale(m)
    return {p: float(m[f"workload/time/{p}"]) * scale if f"workload/time/{p}" in m else float("nan") for p in SPLIT}


def cost_frame(specs: list) -> pd.DataFrame:
    """Per (experiment, row) of ``specs``: the median cost of its finished, measured runs."""
    rows = {}
    for spec in specs:
        run = tracking.finished(spec.experiment, **{tracking.RUN_KEY: spec.run_key})
        seconds = None if run is None else run_cost(run)
        if seconds is None:
            continue
        r = rows.setdefault((spec.experiment, spec.row),
                            {"seconds": [], "rate": [], "device": set(), "split": [], "startup": [],
                             "threads": set(), "cpu": set(), "epochs": []})
        r["seconds"].append(seconds)
        r["split"].append(run_split(run, seconds))
        r["startup"].append(run.data.metrics.get(STARTUP, float("nan")))
        r["rate"].append(run.data.metrics.get(MATMUL, float("nan")))
        r["epochs"].append(run.data.metrics.get(MAX_EPOCHS, float("nan")))
        r["device"].add(run.data.tags.get(DEVICE_TAG, "?"))
        r["threads"].add(run.data.tags.get("torch_threads", "?"))  # what `reproduce` trains with again
        r["cpu"].add(run.data.tags.get(CPU_TAG, "?"))  # where it is to be expected byte for byte
        r["data"] = spec.data.get("fingerprint", "")
    out = [{"experiment": e, "row": row, "runs": len(r["seconds"]),
            "seconds": round(float(pd.Series(r["seconds"]).median()), 1),
            "device": "+".join(sorted(r["device"])),
            "matmul_gflops": round(float(pd.Series(r["rate"]).median()), 2), "data": r["data"],
            **{f"{p}_s": round(float(pd.DataFrame(r["split"])[p].median()), 1) for p in SPLIT},
            "runner_startup_s": round(float(pd.Series(r["startup"]).median()), 1),
            "threads": "+".join(sorted(r["threads"])), "cpu": " + ".join(sorted(r["cpu"])),
            "epochs": float(pd.Series(r["epochs"]).median())}
           for (e, row), r in rows.items()]
    return pd.DataFrame(out, columns=COLUMNS)


def write_costs(specs: list, path: Path, keep_unmeasured: bool = False) -> Path | None:
    """``costs.csv`` with the measured runs among ``specs``: their experiments' lines replaced, the
    other experiments' kept (nothing written when no run is measured); ``keep_unmeasured``: also
    the old lines of rows that have no measured run now (a runner's refresh, not a report)."""
    from benchmark.store.files import atomic_write_text

    df = cost_frame(specs)
    if df.empty:
        return None
    old = load_costs(path)
    if old is not None:
        df = _merged(old.reindex(columns=COLUMNS), df, {s.experiment for s in specs}, keep_unmeasured)
    atomic_write_text(path, df.to_csv(index=False))
    write_time_split(df, path.with_suffix(".md"))
    return path


def _merged(old: pd.DataFrame, new: pd.DataFrame, experiments: set, keep_unmeasured: bool) -> pd.DataFrame:
    """``old`` with ``new``'s lines in place: an experiment's lines where its old lines stood, a new
    experiment's at the end. So the file's order does not depend on which report wrote it last, and
    the reports of a store rebuilt by ``import`` write the committed costs.csv again."""
    fresh = {e: g for e, g in new.groupby("experiment", sort=False)}
    parts = []
    for e, g in old.groupby("experiment", sort=False):
        if e not in experiments:
            parts.append(g)
        elif e in fresh and keep_unmeasured:  # a runner's refresh: the rows it did not measure keep their lines
            mine = fresh[e].set_index("row", drop=False)
            rows = list(g["row"]) + [r for r in mine.index if r not in set(g["row"])]
            parts += [mine.loc[[r]] if r in mine.index else g[g["row"] == r].iloc[:1] for r in rows]
        elif e in fresh:
            parts.append(fresh[e])
        elif keep_unmeasured:
            parts.append(g)
    parts += [g for e, g in fresh.items() if e not in set(old["experiment"])]
    return pd.concat(parts, ignore_index=True)


def cpu_kinds(df: pd.DataFrame) -> list[str]:
    """The CPU kinds that trained the rows of a costs frame (benchmark.store.identity.cpu_kind)."""
    if "cpu" not in df:
        return []
    return sorted({k for v in df["cpu"].dropna().astype(str) for k in v.split(" + ") if k and k != "?"})


SHARE_LIMIT = 10.0  # % of a row's time: a part other than training steps above it is cut or justified


def time_split(df: pd.DataFrame) -> pd.DataFrame:
    """Per row of costs.csv: its median minutes and each part's share of them (%); ``over`` names
    the parts other than the training steps above :data:`SHARE_LIMIT` % (``costs.md``)."""
    parts = [p for p in SPLIT if f"{p}_s" in df]
    out = df[["experiment", "row", "runs"]].copy()
    out["minutes"] = df["seconds"] / 60
    total = df["seconds"].where(df["seconds"] > 0)
    for p in parts:
        out[f"{p}_%"] = 100 * df[f"{p}_s"] / total
    out["over"] = [", ".join(p for p in parts if p != "train_steps" and r[f"{p}_%"] > SHARE_LIMIT) or "-"
                   for _, r in out.iterrows()]
    return out


def write_time_split(df: pd.DataFrame, path: Path) -> Path:
    """``costs.md``: :func:`time_split` as a Markdown table, an experiment's rows together."""
    from benchmark.store.files import atomic_write_text

    split = time_split(df)
    split = split.astype(object).where(split.notna(), None)  # tabulate prints NaN as nan, None as missingval
    text = ("Where each row's run time goes (median over its finished runs, from the runs' workload/time/* "
            "metrics; benchmark/experiments/costs.py): minutes a run, then each part's share in %. `over`: the parts "
            f"other than training steps above {SHARE_LIMIT:.0f} % of the row's time.\n\n"
            + split.to_markdown(index=False, floatfmt=".1f", missingval="-") + "\n")
    atomic_write_text(path, text)
    return path


def costs_path(profile: str) -> Path:
    return Path(os.environ.get("SCENEBENCH_COSTS") or Path("results") / profile / "costs.csv")


def load_costs(path: Path) -> pd.DataFrame | None:
    try:
        df = pd.read_csv(path, dtype={"data": str})
    except (OSError, ValueError):  # missing, or not a costs file: no estimate
        return None
    if not set(COLUMNS[:7]) <= set(df.columns):  # the split is for reading, not needed
        return None
    if "epochs" not in df:  # written before the column: the epochs of the records beside it
        df["epochs"] = [recorded_epochs(path.parent / "records", e, r, float(sec))
                        for e, r, sec in zip(df["experiment"], df["row"], df["seconds"])]
    return df


def recorded_epochs(records: Path, experiment: str, row: str, seconds: float) -> float:
    """The ``workload/max_epochs`` of the run records (benchmark.store.records) behind a costs line
    of ``seconds``: where a row's records hold runs at several epochs (a regeneration under way
    adds its own beside the old), the epochs whose runs' median cost is nearest the line's. NaN
    where the row has no such records (a baseline, an evaluation, or none)."""
    import gzip
    import json

    by_epochs: dict[float, list[float]] = {}
    for f in (records / experiment / row).glob("*.json.gz"):
        try:
            metrics = json.loads(gzip.decompress(f.read_bytes())).get("metrics", {})
        except (OSError, ValueError):  # a bad record is import's to name, not the estimate's
            continue
        m = {k: v["value"][-1] for k, v in metrics.items() if isinstance(v, dict) and v.get("value")}
        if MAX_EPOCHS in m and RUN_S in m:
            by_epochs.setdefault(float(m[MAX_EPOCHS]), []).append(_metrics_cost(m))
    if not by_epochs:
        return float("nan")
    return min(by_epochs, key=lambda e: abs(float(np.median(by_epochs[e])) - seconds))


def estimate(specs: list, costs: pd.DataFrame | None, jobs: int, busy: list[float] | None = None,
             ) -> tuple[float | None, dict[str, str]]:
    seconds, missing, _ = _layout(specs, costs, jobs, busy)
    return seconds, missing


def _layout(specs: list, costs: pd.DataFrame | None, jobs: int, busy: list[float] | None,
            ) -> tuple[float | None, dict[str, str], int]:
    """(expected wall seconds of ``specs`` on ``jobs`` runners, row -> why it has no estimate).
    ``busy``: seconds that runs already running still hold a runner each. The runs are laid out in
    the given order, each on the runner that is free first."""
    by_key = _by_key(costs)
    start = 0.0  # runners about to start: their start-up first (imports, the data check), 2 s apart
    if busy is None and costs is not None and "runner_startup_s" in costs and specs:
        start = float(costs.loc[costs["experiment"] == specs[0].experiment, "runner_startup_s"].median())
        start = 0.0 if np.isnan(start) else start  # never measured
    free = sorted(busy or [])[:jobs] + [start + 2.0 * i for i in range(max(0, jobs - len(busy or [])))]
    heapq.heapify(free)
    missing: dict[str, str] = {}
    placed = 0
    for spec in specs:
        seconds, why = _cost(spec, by_key)
        if seconds is None:
            missing[spec.row] = why
            continue
        heapq.heappush(free, heapq.heappop(free) + seconds)
        placed += 1
    return (max(free) if placed or busy else None), missing, placed


def _by_key(costs: pd.DataFrame | None) -> dict:
    return {} if costs is None else {(r.experiment, r.row): r for r in costs.itertuples()}


def _cost(spec, by_key: dict) -> tuple[float | None, str]:
    """(the run's expected seconds on this machine, or None and why there is no estimate)."""
    c = by_key.get((spec.experiment, spec.row))
    if c is None and getattr(spec, "cost_of", ""):  # not measured yet: the same row's cost at its own epochs
        c = by_key.get((spec.cost_of, spec.row))
    if c is None:
        return None, "no measured cost"
    kind = device_kind()
    if c.device != kind:
        return None, f"measured on {c.device}, this machine is {kind}"
    if spec.data.get("fingerprint") and str(c.data) != spec.data["fingerprint"]:
        return None, "measured on other data"
    scale = 1.0 if np.isnan(c.matmul_gflops) else c.matmul_gflops / matmul_gflops()  # NaN: not measured
    return _at_epochs(c, getattr(spec, "epochs", None)) * scale, ""


def _at_epochs(c, epochs: int | None) -> float:
    """A row's measured seconds at ``epochs``: its training steps and validation scale with the
    epochs, its test, start-up and the rest do not (the whole run scales where the split was
    never recorded). Unchanged where either count is unknown."""
    had = float(getattr(c, "epochs", float("nan")))
    if not epochs or np.isnan(had) or had <= 0 or epochs == had:
        return float(c.seconds)
    per_epoch = sum(float(getattr(c, f"{p}_s", float("nan"))) for p in ("train_steps", "validation"))
    if np.isnan(per_epoch):
        return float(c.seconds) * epochs / had
    return float(c.seconds) + per_epoch * (epochs / had - 1.0)


def run_seconds(spec, costs: pd.DataFrame | None) -> float | None:
    """One run's expected seconds on this machine (its row's measured cost, scaled by the two
    machines' matmul rates), None where there is no estimate."""
    return _cost(spec, _by_key(costs))[0]


def run_seconds_by_key(specs: list, costs: pd.DataFrame | None) -> dict[str, float | None]:
    """run key -> :func:`run_seconds` of each of ``specs`` (the costs indexed once)."""
    by_key = _by_key(costs)
    return {s.run_key: _cost(s, by_key)[0] for s in specs}


def left_text(todo: list, costs: pd.DataFrame | None, jobs: int) -> str | None:
    """``about 20 min`` for the runs of ``todo`` on ``jobs`` runners that start now, None unless
    every one of them has an estimate (a wrong number is worse than none)."""
    if not todo:
        return None
    seconds, missing, _ = _layout(todo, costs, jobs, busy=[])
    return None if missing or seconds is None else f"about {duration(seconds)}"


def duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    return f"{seconds / 60:.0f} min" if seconds < 90 * 60 else f"{seconds / 3600:.1f} h"


def eta_text(todo: list, costs: pd.DataFrame | None, jobs: int, where: Path, busy: list[float] | None = None) -> str:
    """``about 3.9 h with JOBS=2 on this machine`` (and which runs have no estimate, and why)."""
    if not todo and not busy:
        return "nothing left"
    if costs is None:
        return f"no estimate (no measured costs in {where})"
    seconds, missing, placed = _layout(todo, costs, jobs, busy)
    parts = []
    if seconds is not None:
        some = f" for {placed} of these" if missing else ""
        parts.append(f"about {duration(seconds)} with JOBS={jobs} on this machine{some}")
    if missing:
        n = len(todo) - placed
        why = "; ".join(f"{row}: {reason}" for row, reason in list(missing.items())[:4])
        parts.append(f"no estimate for {n} run{'s' * (n != 1)} ({why}{'; ...' if len(missing) > 4 else ''})")
    return "; ".join(parts)

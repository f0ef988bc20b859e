"""MLflow runs -> DataFrames: the numbers of a report, read from FINISHED runs alone.

Runs are found by their run key (benchmark.experiments.specs.RunSpec.run_key), which holds the data's
identity: a frame reads only the runs of the data it is asked about.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from benchmark.errors import UsageError
from benchmark.experiments.specs import RunSpec, load_experiment, run_specs
from benchmark.report.paper import TABLE1
from benchmark.report.predictions import ARTIFACTS, has_test
from benchmark.store import tracking
from benchmark.store.dataset import DataRef, data_ref


def identity(profile: str, data: DataRef | None) -> dict:
    """The identity of the data whose runs a report reads (the embedded set by default)."""
    return (data or data_ref(profile)).identity()


def finished_runs_by_spec(specs: list[RunSpec]) -> dict[str, list]:
    """row -> its FINISHED runs (one per seed, newest when a run key was trained more than once)."""
    out: dict[str, list] = {}
    for spec in specs:
        run = tracking.finished(spec.experiment, **{tracking.RUN_KEY: spec.run_key})
        if run is not None:
            out.setdefault(spec.row, []).append(run)
    return out


def left_out_seeds(name: str, profile: str, specs: list[RunSpec], data: DataRef | None) -> dict[int, set[str]]:
    """seed -> rows: the finished runs of this experiment's current rows (their run keys at that
    seed) whose seed the report does not read (``specs``: the seeds it reads)."""
    if not specs:
        return {}
    read = {s.seed for s in specs}
    others = {int(r.data.tags[tracking.SEED]) for r in tracking.all_finished(specs[0].experiment)
              if r.data.tags.get(tracking.PROFILE) == profile and r.data.tags.get(tracking.SEED, "").isdigit()}
    others -= read
    if not others:
        return {}
    out: dict[int, set[str]] = {}
    for spec in run_specs(name, profile, ",".join(map(str, sorted(others))), identity(profile, data)):
        if tracking.finished(spec.experiment, **{tracking.RUN_KEY: spec.run_key}) is not None:
            out.setdefault(spec.seed, set()).add(spec.row)
    return out


def left_out_text(name: str, left: dict[int, set[str]], read: list[int]) -> str | None:
    """What a report says of the finished seeds it leaves out, and how to keep them."""
    if not left:
        return None
    seeds = sorted(left)
    rows = sorted(set().union(*left.values()))
    every = ",".join(map(str, sorted({*read, *seeds})))
    return (f"{name}: the finished runs of seed{'s' * (len(seeds) > 1)} {', '.join(map(str, seeds))} ({len(rows)} "
            f"row{'s' * (len(rows) != 1)}: {', '.join(rows[:4])}{', ...' if len(rows) > 4 else ''}) are left out: "
            f"this report reads seeds {','.join(map(str, read))}, and their prediction files are removed; "
            f"`SEEDS={every}` (--seeds {every}) keeps them")


def _metric(run, key: str) -> float:
    return float(run.data.metrics.get(key, np.nan))


def _mean(a: np.ndarray) -> float:
    a = a[np.isfinite(a)]
    return float(a.mean()) if len(a) else np.nan


def _std(a: np.ndarray) -> float:
    a = a[np.isfinite(a)]
    return float(a.std(ddof=1)) if len(a) > 1 else np.nan


SCORES = {"test": "test", "val": "val_best"}  # a split -> the metric prefix of a run's score on it


def scored_split(runs: list, want: str = "test") -> str:
    """``test`` when every run has a held-out test score and ``want`` is test, else ``val``."""
    return "test" if want == "test" and runs and all(has_test(x) for x in runs) else "val"


def table1_frame(name: str, profile: str, seeds: str | None = None, data: DataRef | None = None,
                 scored_on: str = "test") -> pd.DataFrame:
    """One line per Table 1 row: mean and std over seeds of acc and mIoU (%) on ``scored_on``:
    the held-out test (each run's best-validation checkpoint) where every run of the row has one,
    else the best validation epoch; ``scored_on`` says which. The other split's numbers follow
    as ``val_*`` (best validation epoch: the paper's protocol) or ``test_*`` columns, dropped when
    no row has them."""
    exp = load_experiment(name)
    runs = finished_runs_by_spec(run_specs(name, profile, seeds, identity(profile, data)))
    other = "val" if scored_on == "test" else "test"
    rows = []
    for r in exp["rows"]:
        if profile not in r.get("profiles", [profile]):  # a row this profile does not run
            continue
        rs = runs.get(r["row"], [])
        main = scored_split(rs, scored_on)
        acc, miou, o_acc, o_miou = (np.array([_metric(x, f"{SCORES[s]}/{k}") for x in rs]) * 100
                                    for s, k in ((main, "acc"), (main, "miou"), (other, "acc"), (other, "miou")))
        acc_last = np.array([_metric(x, "val_last/acc") for x in rs]) * 100
        params = rs[0].data.tags.get(tracking.PARAMS_M) if rs else None
        paper = TABLE1.get(r["row"], (np.nan,) * 3)
        rows.append({
            "row": r["row"], "method": r["method"], "input": r.get("input", ""),
            "acc": _mean(acc), "miou": _mean(miou),
            "params_m": float(params) if params not in (None, "", "-") else np.nan,
            "acc_std": _std(acc), "miou_std": _std(miou), "seeds": len(rs), "scored_on": main if rs else "",
            f"{other}_acc": _mean(o_acc), f"{other}_acc_std": _std(o_acc), f"{other}_miou": _mean(o_miou),
            "acc_last": _mean(acc_last),
            "paper_acc": paper[0], "paper_miou": paper[1], "paper_params_m": paper[2],
            "run_keys": " ".join(x.data.tags.get(tracking.RUN_KEY, "") for x in rs),
            "run_ids": " ".join(x.info.run_id for x in rs),
        })
    df = pd.DataFrame(rows)
    if df.empty or not (df["scored_on"] == scored_on).any() or not df[f"{other}_acc"].notna().any():
        df = df.drop(columns=[c for c in df.columns if c.startswith(f"{other}_")])  # nothing to add
    return df


def convergence(df: pd.DataFrame) -> pd.DataFrame:
    """Table 1's frame with ``late_gain`` (pp the row still gained over the last quarter of its
    epochs, mean over seeds; benchmark.report.curves) and ``seg_miou`` (the multi-task net's best
    validation segmentation mIoU, %) and ``undertrained`` (a late gain above the convergence rule's
    1 pp, benchmark.report.curves)."""
    from benchmark.report.curves import CONVERGED_PP, history, late_gain

    gains, seg = [], []
    for ids in df["run_ids"]:
        runs = ids.split()
        g = [late_gain(history(r, "val/acc")) for r in runs]
        gains.append(float(np.nanmean(g)) if any(np.isfinite(g)) else np.nan)
        s = [history(r, "val/seg_miou").max() for r in runs]
        s = [x for x in s if np.isfinite(x)]
        seg.append(100 * float(np.mean(s)) if s else np.nan)
    out = df.assign(late_gain=gains, seg_miou=seg,
                    undertrained=[bool(g > CONVERGED_PP) if np.isfinite(g) else False for g in gains])
    return out[[c for c in out.columns if c not in RUN_COLUMNS] + [c for c in RUN_COLUMNS if c in out.columns]]


# Which runs a line reads: their run keys (the same in every store: the CSV's last column) and their
# run ids in this store (for the report's own look-ups; an imported run has a new id, so no file names them).
RUN_COLUMNS = ("run_keys", "run_ids")


def is_missing(v) -> bool:
    """None or NaN: the "all points" value of a study, as pandas hands it back."""
    return v is None or (isinstance(v, float) and np.isnan(v))


def per_class(metrics: dict, pre: str) -> dict[str, float]:
    """``iou/<type>`` and ``recall/<type>`` of split ``pre`` in the benchmark's scene-type order, the
    order models/metrics.py logs them in: a store rebuilt by ``import`` hands a run's metrics back
    sorted by name, and the study tables and figures take their columns from this order."""
    from datamodules.scannet import BENCHMARK_SCENE_TYPES, SHORT_NAMES

    return {f"{kind}/{name}": metrics[f"{pre}/{kind}/{name}"]
            for name in (SHORT_NAMES[i] for i in BENCHMARK_SCENE_TYPES) for kind in ("iou", "recall")
            if f"{pre}/{kind}/{name}" in metrics}


def study_frame(name: str, profile: str, seeds: str | None = None, prefix: str = "val_best",
                require: bool = False, data: DataRef | None = None) -> pd.DataFrame:
    """One line per (row, value) with the mean over seeds of acc, miou and every per-class recall:
    on the held-out test where a run has it (``scored_on``), else on validation (``prefix``).

    ``require``: no finished run at all is a usage error (the experiment has not been run).
    """
    specs = run_specs(name, profile, seeds, identity(profile, data))
    found = finished_runs_by_spec(specs)
    lines = []
    for spec in specs:
        if any(x["row"] == spec.row and x["seed"] == spec.seed for x in lines):
            continue
        for run in found.get(spec.row, []):
            if run.data.tags.get(tracking.SEED) != str(spec.seed):
                continue
            m = run.data.metrics
            pre = "test" if has_test(run) else "val" if spec.is_evaluation else prefix
            line = {"row": spec.row, "model": spec.params.get("base_row", spec.row), "method": spec.method,
                    "input": spec.input, "value": spec.params.get("value"), "seed": spec.seed,
                    "acc": 100 * m.get(f"{pre}/acc", np.nan), "miou": 100 * m.get(f"{pre}/miou", np.nan),
                    "scored_on": pre.split("_")[0], "run_id": run.info.run_id,
                    "run_key": run.data.tags.get(tracking.RUN_KEY, "")}
            line.update(per_class(m, pre))
            lines.append(line)
    df = pd.DataFrame(lines)
    if df.empty:
        if require:
            raise UsageError(f"{name}: no finished runs for profile {profile} "
                             f"(run `scenebench run {name} --profile {profile}` first)")
        return df
    keys = ["model", "method", "input", "value"]
    num = [c for c in df.columns if c not in keys + ["row", "seed", "run_id", "run_key", "scored_on"]]
    agg = df.groupby(keys, dropna=False, sort=False)[num].mean().reset_index()
    agg["seeds"] = df.groupby(keys, dropna=False, sort=False).size().values
    agg["scored_on"] = df.groupby(keys, dropna=False, sort=False)["scored_on"].apply(
        lambda x: "/".join(sorted(set(x)))).values
    agg["run_keys"] = df.groupby(keys, dropna=False, sort=False)["run_key"].apply(" ".join).values
    agg["run_ids"] = df.groupby(keys, dropna=False, sort=False)["run_id"].apply(" ".join).values
    return agg


def best_model(df: pd.DataFrame) -> pd.Series:
    """The evaluated model with the highest accuracy (ties: the earlier row of Table 1)."""
    return df.loc[df["acc"].fillna(-1).idxmax()]


def class_removal_frame(df: pd.DataFrame) -> pd.DataFrame:
    """Per model and removed class: the change of accuracy and of every class's recall (pp) against
    the same model on complete scenes (the study's ``null`` value)."""
    from datamodules.scannet import SEMANTIC_CLASSES

    recall_cols = [c for c in df.columns if c.startswith("recall/")]
    lines = []
    for model, g in df.groupby("model", sort=False):
        base = g[[is_missing(v) for v in g["value"]]]
        if base.empty:
            continue
        for _, r in g.iterrows():
            if is_missing(r["value"]):
                continue
            line = {"model": model, "removed_class": SEMANTIC_CLASSES[int(r["value"])],
                    "acc_change": r["acc"] - float(base["acc"].iloc[0])}
            for c in recall_cols:
                line[c.split("/", 1)[1]] = 100 * (r[c] - float(base[c].iloc[0]))
            lines.append(line)
    return pd.DataFrame(lines)


def table2_frame(best: pd.Series) -> pd.DataFrame:
    """Per-class recall and IoU of the best model beside the paper's test-set recall."""
    from benchmark.report.paper import TABLE2_AVG_RECALL, TABLE2_MIOU, TABLE2_RECALL

    classes = list(TABLE2_RECALL)
    return pd.DataFrame([
        {"": "recall (ours)", **{c: best.get(f"recall/{c}", np.nan) for c in classes},
         "avg recall": float(np.nanmean([best.get(f"recall/{c}", np.nan) for c in classes])),
         "mIoU": best["miou"] / 100},
        {"": "IoU (ours)", **{c: best.get(f"iou/{c}", np.nan) for c in classes}, "avg recall": np.nan,
         "mIoU": best["miou"] / 100},
        {"": "recall (paper, test set)", **TABLE2_RECALL, "avg recall": TABLE2_AVG_RECALL, "mIoU": TABLE2_MIOU}])


def run_predictions(run, name: str | None = None) -> pd.DataFrame:
    """A run's (an MLflow run or its id) predictions file ``name`` as a frame (scene_id, target,
    prediction, prob_1 .. prob_21); by default those on the held-out test where it has them."""
    import tempfile

    from mlflow.artifacts import download_artifacts

    if isinstance(run, str):
        run = tracking.client().get_run(run)
    name = name or ARTIFACTS["test" if has_test(run) else "val"]
    # From the run's artifact URI: a ``runs:/`` URI would look the run up again (5x slower here)
    with tempfile.TemporaryDirectory() as tmp:
        return pd.read_csv(download_artifacts(artifact_uri=f"{run.info.artifact_uri}/{name}", dst_path=tmp,
                                              tracking_uri=tracking.tracking_uri()))

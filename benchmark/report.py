"""MLflow runs -> the paper's tables and figures under results/<profile>/, from MLflow alone.

Every number comes from a FINISHED run of the experiment found by its tags; nothing is
recomputed from checkpoints here, so a report can be rebuilt anywhere the store is reachable.
"""
from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from benchmark.dataset import DataRef, data_ref
from benchmark.experiments import RunSpec, find_runs, load_experiment, run_specs

PAPER_TABLE1 = {  # docs/facts.md section 12: acc %, mIoU %, params M
    "colour_hist": (57.1, 36.1, None), "class_hist_pred": (82.8, 70.2, None),
    "class_hist_oracle": (85.0, 73.9, None), "pointnet_xyz": (57.4, 35.6, 0.68),
    "pointnet_color": (70.8, 52.2, 0.68), "dgcnn_xyz": (77.2, 54.5, 1.80), "dgcnn_color": (77.0, 62.1, 1.81),
    "pointnet2_xyz": (87.8, 75.1, 1.74), "pointnet2_color": (84.8, 69.1, 1.74),
    "resnet14_xyz": (83.6, 67.6, 21.4), "resnet14_color": (87.4, 70.6, 21.5), "multitask_color": (90.3, 77.2, 35.3),
}


def atomic_write_text(path: Path, text: str) -> None:
    """Write then rename: a killed report never leaves half a table behind."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def finished_runs_by_spec(specs: list[RunSpec]) -> dict[str, list]:
    """row -> its FINISHED runs (one per seed, newest when a run key was trained more than once)."""
    out: dict[str, list] = {}
    for spec in specs:
        runs = [r for r in find_runs(spec.experiment, run_key=spec.run_key) if r.info.status == "FINISHED"]
        if runs:
            out.setdefault(spec.row, []).append(runs[0])
    return out


def _metric(run, key: str) -> float:
    return float(run.data.metrics.get(key, np.nan))


def table1_frame(name: str, profile: str, seeds: str | None = None, data: DataRef | None = None) -> pd.DataFrame:
    exp = load_experiment(name)
    specs = run_specs(name, profile, seeds, _identity(profile, data))
    runs = finished_runs_by_spec(specs)
    rows = []
    for r in exp["rows"]:
        rs = runs.get(r["row"], [])
        acc = np.array([_metric(x, "best/acc") for x in rs]) * 100
        miou = np.array([_metric(x, "best/miou") for x in rs]) * 100
        acc_last = np.array([_metric(x, "last/acc") for x in rs]) * 100
        params = rs[0].data.tags.get("params_m") if rs else None
        rows.append({
            "row": r["row"], "method": r["method"], "input": r.get("input", ""),
            "acc": _mean(acc), "miou": _mean(miou),
            "params_m": float(params) if params not in (None, "", "-") else np.nan,
            "acc_std": _std(acc), "miou_std": _std(miou), "seeds": len(rs), "acc_last": _mean(acc_last),
            "paper_acc": PAPER_TABLE1.get(r["row"], (np.nan,) * 3)[0],
            "paper_miou": PAPER_TABLE1.get(r["row"], (np.nan,) * 3)[1],
            "paper_params_m": PAPER_TABLE1.get(r["row"], (np.nan,) * 3)[2],
            "run_ids": " ".join(x.info.run_id for x in rs),
        })
    return pd.DataFrame(rows)


def _mean(a: np.ndarray) -> float:
    a = a[np.isfinite(a)]
    return float(a.mean()) if len(a) else np.nan


def _std(a: np.ndarray) -> float:
    a = a[np.isfinite(a)]
    return float(a.std(ddof=1)) if len(a) > 1 else np.nan


def write_table(df: pd.DataFrame, out_dir: Path, stem: str, caption: str, floatfmt: str = ".1f") -> None:
    atomic_write_text(out_dir / f"{stem}.csv", df.to_csv(index=False, float_format="%.4f"))
    shown = df.drop(columns=[c for c in ("run_ids", "row") if c in df.columns])
    atomic_write_text(out_dir / f"{stem}.md", f"{caption}\n\n" + shown.to_markdown(index=False, floatfmt=floatfmt) + "\n")
    atomic_write_text(out_dir / f"{stem}.tex", shown.to_latex(index=False, float_format=f"%{floatfmt}", na_rep="-",
                                                              caption=caption, label=f"tab:{stem}"))


def copy_predictions(runs: dict[str, list], out_dir: Path) -> None:
    """Each row's predictions.csv (best epoch, first seed) -> results/<profile>/predictions/<row>.csv."""
    from mlflow.tracking import MlflowClient

    from benchmark.provenance import tracking_uri

    client = MlflowClient(tracking_uri())
    dest = out_dir / "predictions"
    dest.mkdir(parents=True, exist_ok=True)
    for row, rs in runs.items():
        with tempfile.TemporaryDirectory() as tmp:
            try:
                path = client.download_artifacts(rs[0].info.run_id, "predictions.csv", tmp)
            except Exception as e:  # noqa: BLE001 - a run without predictions is reported, not fatal
                print(f"scenebench: {row}: no predictions.csv ({type(e).__name__})")
                continue
            tmp_dest = dest / f".{row}.csv.tmp"
            shutil.copyfile(path, tmp_dest)
            os.replace(tmp_dest, dest / f"{row}.csv")


def report_table1(name: str, profile: str, out: Path, seeds: str | None = None, data: DataRef | None = None) -> int:
    df = table1_frame(name, profile, seeds, data)
    out_dir = out / profile
    caption = (f"Table 1 ({profile} profile): scene-type accuracy and mIoU (%) on the validation split, "
               f"best epoch (paper protocol); acc_last = last epoch; paper_* = the paper's numbers.")
    write_table(df, out_dir, "table1", caption)
    copy_predictions(finished_runs_by_spec(run_specs(name, profile, seeds, _identity(profile, data))), out_dir)
    missing = df[df["seeds"] == 0]["row"].tolist()
    print(f"wrote {out_dir}/table1.csv, .md, .tex" + (f" (rows without runs: {', '.join(missing)})" if missing else ""))
    return 0


# --- curves and studies ------------------------------------------------------------------------
PAPER_TABLE2_RECALL = {"apartment": .500, "bathroom": 1.0, "bedroom": .882, "library": .500, "conference room": 1.0,
                       "copy room": 1.0, "hallway": .500, "kitchen": 1.0, "laundry room": 1.0, "living room": .778,
                       "misc": 0.0, "office": .938, "storage": 0.0}
PAPER_POINTNET2 = {  # docs/facts.md section 12: authors' logs, best epoch, xyz / colour
    32: (47.8, 49.8), 64: (66.0, 66.0), 128: (79.6, 74.2), 256: (81.2, 82.0), 512: (84.4, 84.8),
    1024: (87.0, 83.4), 2048: (87.6, 84.0), 4096: (87.8, 84.8), 8192: (87.2, 83.0), 16384: (87.0, 83.8)}


def study_frame(name: str, profile: str, seeds: str | None = None, prefix: str = "best",
                require: bool = False, data: DataRef | None = None) -> pd.DataFrame:
    """One line per (row, value) with the mean over seeds of acc, miou and every per-class recall.

    ``require``: no finished run at all is a usage error (the experiment has not been run).
    """
    specs = run_specs(name, profile, seeds, _identity(profile, data))
    found = finished_runs_by_spec(specs)
    lines = []
    for spec in specs:
        if any(x["row"] == spec.row and x["seed"] == spec.seed for x in lines):
            continue
        for run in found.get(spec.row, []):
            if run.data.tags.get("seed") != str(spec.seed):
                continue
            m = run.data.metrics
            pre = "val" if spec.is_evaluation else prefix
            line = {"row": spec.row, "model": spec.params.get("base_row", spec.row), "method": spec.method,
                    "input": spec.input, "value": spec.params.get("value"), "seed": spec.seed,
                    "acc": 100 * m.get(f"{pre}/acc", np.nan), "miou": 100 * m.get(f"{pre}/miou", np.nan),
                    "run_id": run.info.run_id}
            for k, v in m.items():
                if k.startswith((f"{pre}/recall/", f"{pre}/iou/")):
                    line[k.split("/", 1)[1]] = v
            lines.append(line)
    df = pd.DataFrame(lines)
    if df.empty:
        if require:
            from benchmark.errors import UsageError

            raise UsageError(f"{name}: no finished runs for profile {profile} "
                             f"(run `scenebench run {name} --profile {profile}` first)")
        return df
    keys = ["model", "method", "input", "value"]
    num = [c for c in df.columns if c not in keys + ["row", "seed", "run_id"]]
    agg = df.groupby(keys, dropna=False, sort=False)[num].mean().reset_index()
    agg["seeds"] = df.groupby(keys, dropna=False, sort=False).size().values
    agg["run_ids"] = df.groupby(keys, dropna=False, sort=False)["run_id"].apply(" ".join).values
    return agg


def log_report_run(name: str, profile: str, files: list[Path]) -> None:
    """Every figure and table of a report also lands in MLflow, in one report run per experiment."""
    from mlflow.tracking import MlflowClient

    from benchmark.provenance import experiment_id, git_state, tracking_uri

    client = MlflowClient(tracking_uri())
    commit, dirty = git_state()
    run = client.create_run(experiment_id(client, f"{name}-report"), run_name=f"{name} ({profile})",
                            tags={"experiment": name, "profile": profile, "stage": "report", "git_commit": commit,
                                  "git_dirty": str(dirty)})
    for f in files:
        if f.is_file():
            client.log_artifact(run.info.run_id, str(f))
    client.set_terminated(run.info.run_id, "FINISHED")


def _missing(v) -> bool:
    """None or NaN: the "all points" value of a study, as pandas hands it back."""
    return v is None or (isinstance(v, float) and np.isnan(v))


def report_sparsity(name: str, profile: str, out: Path, seeds: str | None = None, data: DataRef | None = None) -> int:
    from benchmark import plots

    out_dir = out / profile
    df = study_frame(name, profile, seeds, require=True, data=data)
    df["num_points"] = [("full" if _missing(v) else int(v)) for v in df["value"]]
    table = df[["method", "input", "num_points", "acc", "miou", "seeds", "run_ids"]]
    write_table(table, out_dir, "sparsity", f"Accuracy vs number of input points ({profile} profile), best epoch.")
    series = {}
    for (method, inp), g in df.groupby(["method", "input"], sort=False):
        g = g[[not _missing(v) for v in g["value"]]].sort_values("value")
        series[f"{method} {inp}"] = (list(g["value"].astype(int)), list(g["acc"]))
    ref = {"paper PointNet++ XYZ": (list(PAPER_POINTNET2), [a for a, _ in PAPER_POINTNET2.values()]),
           "paper PointNet++ XYZ+colour": (list(PAPER_POINTNET2), [b for _, b in PAPER_POINTNET2.values()])}
    files = [out_dir / "sparsity.csv", plots.line_plot(series, out_dir / "sparsity_curve.png", "input points",
                                                       "accuracy [%]", f"Sparsity ({profile} profile)", logx=True,
                                                       reference=ref)]
    counts = sorted({int(v) for v in df["value"] if not _missing(v)})
    lo = min(counts, key=lambda c: abs(c - 128))
    hi = min(counts, key=lambda c: abs(c - 4096))
    recall_cols = [c for c in df.columns if c.startswith("recall/")]
    bars = {}
    for c in (lo, hi):
        g = df[[v == c for v in df["value"]]]
        bars[f"{c} points"] = [100 * float(g[k].mean()) for k in recall_cols]
    files.append(plots.grouped_bars([k.split("/", 1)[1] for k in recall_cols], bars, out_dir / "sparsity_per_class.png",
                                    "recall [%]", f"Per-class recall, {lo} vs {hi} points (mean over models)"))
    files.append(point_density_figure(profile, counts, out_dir / "point_density.png", data))
    log_report_run(name, profile, files)
    print(f"wrote {out_dir}/sparsity.csv and figures")
    return 0


def _identity(profile: str, data: DataRef | None) -> dict:
    """The identity of the data whose runs a report reads (the embedded set by default)."""
    return (data or data_ref(profile)).identity()


def _profile_data(profile: str, data: DataRef | None = None):
    from benchmark.config import profile_settings
    from datamodules.datamodule import ScanNetDataModule

    settings = dict(profile_settings(profile)["data"])
    dm = ScanNetDataModule(data_root=str((data or data_ref(profile)).root),
                           **{k: settings[k] for k in ("split",) if k in settings})
    dm.setup()
    return dm


def point_density_figure(profile: str, counts: list[int], path: Path, data: DataRef | None = None) -> Path:
    from benchmark import plots
    from datamodules.prepare import load_cached

    dm = _profile_data(profile, data)
    d = load_cached(dm.cache_dir / f"{dm.splits['val'][0]}.npz")
    scenes = [(d["xyz"][d["fps"][:c]], d["rgb"][d["fps"][:c]], f"{c} points") for c in counts]
    scenes.append((d["xyz"], d["rgb"], f"all {len(d['xyz'])} points"))
    size = 4.0
    return plots.scene_grid(scenes, path, f"{d['scene_id']}: farthest point samples", cols=len(scenes), size=size)


def report_crop(name: str, profile: str, out: Path, seeds: str | None = None, data: DataRef | None = None) -> int:
    from benchmark import plots

    out_dir = out / profile
    df = study_frame(name, profile, seeds, require=True, data=data)
    df = df.rename(columns={"value": "crop_ratio"})
    write_table(df[["method", "input", "crop_ratio", "acc", "miou", "seeds", "run_ids"]], out_dir, "crop",
                f"Accuracy vs crop ratio of the evaluation scenes ({profile} profile); models trained on complete scenes.")
    series = {f"{m} {i}": (list(g["crop_ratio"]), list(g["acc"]))
              for (m, i), g in df.sort_values("crop_ratio").groupby(["method", "input"], sort=False)}
    png = plots.line_plot(series, out_dir / "crop_curve.png", "crop ratio (fraction of the xy extent kept)",
                          "accuracy [%]", f"Completeness ({profile} profile)")
    log_report_run(name, profile, [out_dir / "crop.csv", png])
    print(f"wrote {out_dir}/crop.csv and crop_curve.png")
    return 0


def report_class_removal(name: str, profile: str, out: Path, seeds: str | None = None, data: DataRef | None = None) -> int:
    from benchmark import plots
    from datamodules.scannet import SEMANTIC_CLASSES

    out_dir = out / profile
    df = study_frame(name, profile, seeds, require=True, data=data)
    recall_cols = [c for c in df.columns if c.startswith("recall/")]
    lines = []
    for model, g in df.groupby("model", sort=False):
        base = g[[_missing(v) for v in g["value"]]]
        if base.empty:
            continue
        for _, r in g.iterrows():
            if _missing(r["value"]):
                continue
            line = {"model": model, "removed_class": SEMANTIC_CLASSES[int(r["value"])],
                    "acc_change": r["acc"] - float(base["acc"].iloc[0])}
            for c in recall_cols:
                line[c.split("/", 1)[1]] = 100 * (r[c] - float(base[c].iloc[0]))
            lines.append(line)
    res = pd.DataFrame(lines)
    atomic_write_text(out_dir / "class_removal.csv", res.to_csv(index=False, float_format="%.3f"))
    files = [out_dir / "class_removal.csv"]
    if not res.empty:
        types = [c.split("/", 1)[1] for c in recall_cols]
        mean = res.groupby("removed_class", sort=False)[types].mean()
        files.append(plots.heatmap(mean.to_numpy(dtype=float), list(mean.index), types, out_dir / "class_removal.png",
                                   f"Recall change when one object class is removed ({profile})",
                                   "recall change [pp]"))
        print(f"mean absolute recall change: {np.nanmean(np.abs(mean.to_numpy(dtype=float))):.2f} pp")
    log_report_run(name, profile, files)
    print(f"wrote {out_dir}/class_removal.csv and class_removal.png")
    return 0


def best_model(df: pd.DataFrame) -> pd.Series:
    """The evaluated model with the highest accuracy (ties: the earlier row of Table 1)."""
    return df.loc[df["acc"].fillna(-1).idxmax()]


def report_table2(name: str, profile: str, out: Path, seeds: str | None = None, data: DataRef | None = None) -> int:
    out_dir = out / profile
    df = study_frame(name, profile, seeds, require=True, data=data)
    r = best_model(df)
    classes = list(PAPER_TABLE2_RECALL)
    rows = [{"": "recall (ours)", **{c: r.get(f"recall/{c}", np.nan) for c in classes},
             "avg recall": float(np.nanmean([r.get(f"recall/{c}", np.nan) for c in classes])),
             "mIoU": r["miou"] / 100},
            {"": "IoU (ours)", **{c: r.get(f"iou/{c}", np.nan) for c in classes}, "avg recall": np.nan,
             "mIoU": r["miou"] / 100},
            {"": "recall (paper, test set)", **PAPER_TABLE2_RECALL, "avg recall": 0.700, "mIoU": 0.646}]
    write_table(pd.DataFrame(rows), out_dir, "table2",
                f"Table 2 ({profile} profile): per-class recall and IoU of the best Table 1 model, {r['method']} "
                f"({r['input']}, accuracy {r['acc']:.1f} %), on the evaluation split (official ScanNet protocol), "
                f"beside the paper's test-set recall (its multi-task network).", floatfmt=".3f")
    files = [out_dir / "table2.csv"]
    from mlflow.tracking import MlflowClient

    from benchmark.provenance import tracking_uri

    client = MlflowClient(tracking_uri())
    run_id = r["run_ids"].split()[0]
    if any(a.path == "submission.txt" for a in client.list_artifacts(run_id)):
        with tempfile.TemporaryDirectory() as tmp:
            text = Path(client.download_artifacts(run_id, "submission.txt", tmp)).read_text()
        atomic_write_text(out_dir / "table2_submission.txt", text)
        files.append(out_dir / "table2_submission.txt")
        note = f"; {out_dir}/table2_submission.txt: {text.count(chr(10))} test scans in ScanNet's submission format"
    else:
        note = " (the split has no test scans with withheld labels: no submission file)"
    print(f"wrote {out_dir}/table2.csv, .md, .tex" + note)
    log_report_run(name, profile, files)
    return 0


def report_figures(name: str, profile: str, out: Path, seeds: str | None = None, data: DataRef | None = None) -> int:
    """Confusion matrix, hard samples, scene-type distribution of the split, an example scene per type."""
    from benchmark import plots
    from datamodules.prepare import load_cached
    from datamodules.scannet import SCENE_TYPES, SHORT_NAMES
    from models.metrics import plot_confusion

    out_dir = out / profile
    df = study_frame(name, profile, seeds, require=True, data=data)
    from mlflow.tracking import MlflowClient

    from benchmark.provenance import tracking_uri

    best = best_model(df)
    run_id = best["run_ids"].split()[0]
    with tempfile.TemporaryDirectory() as tmp:
        pred = pd.read_csv(MlflowClient(tracking_uri()).download_artifacts(run_id, "predictions.csv", tmp))
    cm = np.zeros((21, 21), dtype=np.int64)
    known = pred[pred["target"] > 0]
    np.add.at(cm, (known["target"] - 1, known["prediction"] - 1), 1)
    files = [plot_confusion(cm, out_dir / "confusion_matrix.png",
                            title=f"{best['method']} {best['input']} ({profile}), best of Table 1")]
    dm = _profile_data(profile, data)
    names = [SHORT_NAMES[i + 1] for i in range(21)]
    probs = known[[f"prob_{i}" for i in range(1, 22)]].to_numpy()
    p_true = probs[np.arange(len(known)), known["target"].to_numpy() - 1]
    hard = np.argsort(p_true)[:4]
    samples = []
    for i in hard:
        row = known.iloc[i]
        d = load_cached(dm.cache_dir / f"{row['scene_id']}.npz")
        sel = d["fps"][:4096]
        title = f"{row['scene_id']}: true {names[row['target'] - 1]}, predicted {names[row['prediction'] - 1]}"
        samples.append((d["xyz"][sel], d["rgb"][sel], title, probs[i], names))
    files.append(plots.hard_samples(samples, out_dir / "hard_samples.png"))
    types = dm.available()
    counts = {part: [sum(types[s] == t for s in dm.splits[part]) for t in range(1, 22)] for part in ("train", "val")}
    files.append(plots.grouped_bars(names, counts, out_dir / "scene_type_distribution.png", "scans",
                                    f"Scene types of the {dm.hparams.split} split ({profile})"))
    examples = []
    for t in range(1, 22):
        sid = next((s for s in sorted(types) if types[s] == t), None)
        if sid is not None:
            d = load_cached(dm.cache_dir / f"{sid}.npz")
            sel = d["fps"][:8192]
            examples.append((d["xyz"][sel], d["rgb"][sel], f"{SCENE_TYPES[t - 1]} ({sid})"))
    files.append(plots.scene_grid(examples, out_dir / "example_scenes.png", "One example scene per type (top view)",
                                  cols=6, size=0.5))
    log_report_run(name, profile, files)
    print(f"wrote {len(files)} figures to {out_dir}")
    return 0


REPORTS = {"table1": report_table1, "table2": report_table2, "sparsity-curve": report_sparsity,
           "crop-curve": report_crop, "class-removal": report_class_removal, "figures": report_figures}



def build_report(name: str, profile: str, out: Path = Path("results"), data: str = "synthetic",
                 seeds: str | None = None, scannet_root: str | None = None) -> int:
    """An experiment's tables and figures from the finished runs of this profile on this data."""
    from benchmark.errors import UsageError

    load_experiment(name)
    if name not in REPORTS:
        raise UsageError(f"no report for experiment {name!r} yet; available: {', '.join(REPORTS)}")
    return REPORTS[name](name, profile, out, seeds, data_ref(profile, data, scannet_root))

"""DataFrames and scans -> the paper's figures under results/<profile>/ (PNG, written atomically)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from benchmark.report import plots
from benchmark.report.frames import is_missing
from benchmark.report.paper import POINTNET2_BY_POINTS
from benchmark.store.dataset import DataRef, data_ref


def profile_data(profile: str, data: DataRef | None = None):
    """The profile's split of the data (a set-up ScanNetDataModule) for the figures of scans."""
    from benchmark.store.config import profile_settings
    from datamodules.datamodule import ScanNetDataModule

    settings = dict(profile_settings(profile)["data"])
    dm = ScanNetDataModule(data_root=str((data or data_ref(profile)).root),
                           **{k: settings[k] for k in ("split",) if k in settings})
    dm.setup()
    return dm


def sparsity_figures(df: pd.DataFrame, out_dir: Path, profile: str, data: DataRef | None) -> list[Path]:
    """Accuracy vs input points (beside the authors' PointNet++ curve), per-class recall at the
    counts nearest 128 and 4096, and what a scan looks like at each count."""
    series = {}
    for (method, inp), g in df.groupby(["method", "input"], sort=False):
        g = g[[not is_missing(v) for v in g["value"]]].sort_values("value")
        series[f"{method} {inp}"] = (list(g["value"].astype(int)), list(g["acc"]))
    counts_ref = list(POINTNET2_BY_POINTS)
    ref = {"paper PointNet++ XYZ": (counts_ref, [a for a, _ in POINTNET2_BY_POINTS.values()]),
           "paper PointNet++ XYZ+colour": (counts_ref, [b for _, b in POINTNET2_BY_POINTS.values()])}
    files = [plots.line_plot(series, out_dir / "sparsity_curve.png", "input points", "accuracy [%]",
                             f"Sparsity ({profile} profile)", logx=True, reference=ref)]
    counts = sorted({int(v) for v in df["value"] if not is_missing(v)})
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
    return files


def point_density_figure(profile: str, counts: list[int], path: Path, data: DataRef | None = None) -> Path:
    from datamodules.prepare import load_cached

    dm = profile_data(profile, data)
    d = load_cached(dm.cache_dir / f"{dm.splits['val'][0]}.npz")
    scenes = [(d["xyz"][d["fps"][:c]], d["rgb"][d["fps"][:c]], f"{c} points") for c in counts]
    scenes.append((d["xyz"], d["rgb"], f"all {len(d['xyz'])} points"))
    return plots.scene_grid(scenes, path, f"{d['scene_id']}: farthest point samples", cols=len(scenes), size=4.0)


def crop_figure(df: pd.DataFrame, out_dir: Path, profile: str) -> Path:
    series = {f"{m} {i}": (list(g["crop_ratio"]), list(g["acc"]))
              for (m, i), g in df.sort_values("crop_ratio").groupby(["method", "input"], sort=False)}
    return plots.line_plot(series, out_dir / "crop_curve.png", "crop ratio (fraction of the xy extent kept)",
                           "accuracy [%]", f"Completeness ({profile} profile)")


def class_removal_figure(res: pd.DataFrame, out_dir: Path, profile: str) -> Path:
    """Mean recall change per scene type (columns) for each removed object class (rows)."""
    types = [c for c in res.columns if c not in ("model", "removed_class", "acc_change")]
    mean = res.groupby("removed_class", sort=False)[types].mean()
    return plots.heatmap(mean.to_numpy(dtype=float), list(mean.index), types, out_dir / "class_removal.png",
                         f"Recall change when one object class is removed ({profile})", "recall change [pp]")


def model_figures(best: pd.Series, pred: pd.DataFrame, out_dir: Path, profile: str,
                  data: DataRef | None) -> list[Path]:
    """Confusion matrix and hard samples of the best model, the split's scene-type distribution and
    one example scene per type."""
    from datamodules.prepare import load_cached
    from datamodules.scannet import SCENE_TYPES, SHORT_NAMES
    from models.metrics import plot_confusion

    cm = np.zeros((21, 21), dtype=np.int64)
    known = pred[pred["target"] > 0]
    np.add.at(cm, (known["target"] - 1, known["prediction"] - 1), 1)
    files = [plot_confusion(cm, out_dir / "confusion_matrix.png",
                            title=f"{best['method']} {best['input']} ({profile}), best of Table 1, "
                                  f"{'held-out test' if best.get('scored_on') == 'test' else 'validation'}")]
    dm = profile_data(profile, data)
    names = [SHORT_NAMES[i + 1] for i in range(21)]
    probs = known[[f"prob_{i}" for i in range(1, 22)]].to_numpy()
    p_true = probs[np.arange(len(known)), known["target"].to_numpy() - 1]
    samples = []
    for i in np.argsort(p_true)[:4]:
        row = known.iloc[i]
        d = load_cached(dm.cache_dir / f"{row['scene_id']}.npz")
        sel = d["fps"][:4096]
        title = f"{row['scene_id']}: true {names[row['target'] - 1]}, predicted {names[row['prediction'] - 1]}"
        samples.append((d["xyz"][sel], d["rgb"][sel], title, probs[i], names))
    files.append(plots.hard_samples(samples, out_dir / "hard_samples.png"))
    types = dm.available()
    parts = ("train", "val", "test") if dm.labelled_test else ("train", "val")
    counts = {part: [sum(types.get(s) == t for s in dm.splits[part]) for t in range(1, 22)] for part in parts}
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
    return files

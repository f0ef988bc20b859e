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

from benchmark.experiments import RunSpec, find_runs, load_experiment, run_specs

PAPER_TABLE1 = {  # REFERENCE.md section 5: acc %, mIoU %, params M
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


def table1_frame(name: str, profile: str, seeds: str | None = None) -> pd.DataFrame:
    exp = load_experiment(name)
    specs = run_specs(name, profile, seeds)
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


def write_table(df: pd.DataFrame, out_dir: Path, stem: str, caption: str) -> None:
    atomic_write_text(out_dir / f"{stem}.csv", df.to_csv(index=False, float_format="%.4f"))
    shown = df.drop(columns=[c for c in ("run_ids", "row") if c in df.columns])
    atomic_write_text(out_dir / f"{stem}.md", f"{caption}\n\n" + shown.to_markdown(index=False, floatfmt=".1f") + "\n")
    atomic_write_text(out_dir / f"{stem}.tex", shown.to_latex(index=False, float_format="%.1f", na_rep="-",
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


def report_table1(name: str, profile: str, out: Path, seeds: str | None = None) -> int:
    df = table1_frame(name, profile, seeds)
    out_dir = out / profile
    caption = (f"Table 1 ({profile} profile): scene-type accuracy and mIoU (%) on the validation split, "
               f"best epoch (paper protocol); acc_last = last epoch; paper_* = the paper's numbers.")
    write_table(df, out_dir, "table1", caption)
    copy_predictions(finished_runs_by_spec(run_specs(name, profile, seeds)), out_dir)
    missing = df[df["seeds"] == 0]["row"].tolist()
    print(f"wrote {out_dir}/table1.csv, .md, .tex" + (f" (rows without runs: {', '.join(missing)})" if missing else ""))
    return 0


REPORTS = {"table1": report_table1}


def build_report(name: str, profile: str, out: Path = Path("results"), data: str = "synthetic",
                 seeds: str | None = None) -> int:
    from benchmark.errors import UsageError

    load_experiment(name)
    if name not in REPORTS:
        raise UsageError(f"no report for experiment {name!r} yet; available: {', '.join(REPORTS)}")
    return REPORTS[name](name, profile, out, seeds)

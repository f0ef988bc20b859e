"""The dry run's table: per Table 1 row, what a few batches at the profile's settings cost on this
machine, and the full run projected from it (`make table1 PROFILE=paper DRYRUN=1`).

The projection is for ScanNet v2's official train and validation lists (the data a user of the
paper profile trains on): batches per epoch at the row's batch size, the epochs of the row's real
config (the multi-task net: the sum of its stages), validation every ``check_val_every_n_epoch``.
It assumes the steady batch time of the dry run; data loading runs beside training and is not
added.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from benchmark.experiments.specs import RunSpec, run_specs
from benchmark.report.frames import identity
from benchmark.store.config import DRY_RUN_LAYER, configs_dir, resolve
from benchmark.store.dataset import DataRef
from benchmark.store.tracking import RUN_KEY, find_runs

COLUMNS = ["row", "method", "input", "status", "batch", "accumulate", "dry_batch", "inputs", "inputs_per_scene", "s_per_batch",
           "first_batch_s", "s_per_val_scene", "peak_rss_gib", "peak_gpu_gib", "epochs", "epoch_h", "full_run_days",
           "acc", "run_keys"]


def _official_sizes() -> tuple[int, int]:
    """Scans in ScanNet v2's official train and validation lists (the ones the suite ships)."""
    from datamodules.splits import shipped_list

    return len(shipped_list("official", "train")), len(shipped_list("official", "val"))


def full_run_plan(spec: RunSpec) -> dict:
    """The real run of a dry-run row: batch, gradient accumulation, epochs, validation interval."""
    real = [c for c in spec.configs if not c.startswith("dryrun/")]
    cfg = resolve(spec.profile, real, spec.overrides)
    trainer, data = cfg.get("trainer") or {}, cfg.get("data") or {}
    epochs = int(trainer.get("max_epochs") or 1)
    for cb in trainer.get("callbacks") or []:  # the multi-task schedule sets max_epochs to its stages' sum
        stages = (cb.get("init_args") or {}).get("stages") if isinstance(cb, dict) else None
        if stages:
            epochs = sum(int(s["epochs"]) for s in stages)
    return {"batch": int(data.get("batch_size", 16)), "accumulate": int(trainer.get("accumulate_grad_batches") or 1),
            "epochs": epochs, "val_every": int(trainer.get("check_val_every_n_epoch") or 1),
            "input": data.get("input", "points"), "voxel_size": data.get("voxel_size"),
            "num_points": data.get("num_points")}


def _newest(spec: RunSpec):
    runs = find_runs(spec.experiment, **{RUN_KEY: spec.run_key})
    return runs[0] if runs else None


def dryrun_frame(profile: str, data: DataRef | None) -> pd.DataFrame:
    n_train, n_val = _official_sizes()
    rows = []
    for spec in run_specs("table1", profile, None, identity(profile, data)):
        run = _newest(spec)
        status = "not run" if run is None else run.info.status.lower()
        m = run.data.metrics if run is not None else {}
        row = {"row": spec.row, "method": spec.method, "input": spec.input, "status": status,
               "acc": 100 * m["val_best/acc"] if status == "finished" and "val_best/acc" in m else np.nan}
        if spec.configs and not spec.baseline:
            plan = full_run_plan(spec)
            batch_s = m.get("workload/batch_s", np.nan)
            val_scene_s = m.get("workload/val_s_per_scene", np.nan)
            # per scene: the dry run's batch may be a micro-batch of the real one (the multi-task net)
            scene_s = batch_s / m.get("workload/scenes_per_batch", np.nan)
            epoch_s = math.ceil(n_train / plan["batch"]) * plan["batch"] * scene_s + n_val * val_scene_s / plan["val_every"]
            row.update({
                "batch": plan["batch"], "accumulate": plan["accumulate"],
                "dry_batch": m.get("workload/scenes_per_batch", np.nan),
                "inputs_per_scene": m.get("workload/inputs_per_scene", np.nan),
                "inputs": "voxels" if plan["input"] == "voxels" else "points",
                "s_per_batch": batch_s, "first_batch_s": m.get("workload/first_batch_s", np.nan),
                "s_per_val_scene": val_scene_s, "peak_rss_gib": m.get("workload/peak_rss_gib", np.nan),
                "peak_gpu_gib": m.get("workload/peak_gpu_gib", np.nan), "epochs": plan["epochs"],
                "epoch_h": epoch_s / 3600, "full_run_days": plan["epochs"] * epoch_s / 86400})
        row["run_keys"] = run.data.tags.get(RUN_KEY, "") if run is not None else ""
        rows.append(row)
    return pd.DataFrame(rows, columns=COLUMNS)


def caption(profile: str) -> str:
    n_train, n_val = _official_sizes()
    layer = (configs_dir() / DRY_RUN_LAYER).relative_to(configs_dir().parent)
    return (f"DRY RUN of the {profile} profile ({layer}): each deep row trained a few batches and validated one "
            f"batch at the profile's settings on the embedded data at the profile's density; acc is of that "
            f"handful and means nothing. batch / accumulate = the full run's; dry_batch = scenes per batch of the "
            f"dry run; s_per_batch = median seconds per dry-run training batch after the first, inputs_per_scene = points or voxels reaching the network, "
            f"peak_rss_gib = the fit process's peak resident memory; epoch_h and full_run_days project one "
            f"epoch and the whole run ({n_train} train / {n_val} validation scans, ScanNet v2's lists) "
            f"on this machine.")


def write_dryrun(profile: str, data: DataRef | None, out_dir: Path) -> tuple[pd.DataFrame, list[Path]]:
    from benchmark.report.tables import write_table

    df = dryrun_frame(profile, data)
    write_table(df, out_dir, "table1_dryrun", caption(profile), floatfmt=".3g",
                note="DRY RUN: the cost of each row at the profile's settings, not results.")
    return df, [out_dir / f"table1_dryrun.{ext}" for ext in ("csv", "md", "tex")]

"""What every run records in MLflow besides its metrics: provenance tags (git, libraries, data
fingerprint), the resolved config, predictions files. The store itself is benchmark.tracking's.
"""
from __future__ import annotations

import hashlib
import json
import platform
import subprocess
import tempfile
from pathlib import Path

import lightning
import numpy as np
import torch
from lightning.pytorch.loggers import MLFlowLogger
from lightning.pytorch.utilities import rank_zero_only

from datamodules.scannet import NUM_SCENE_TYPES, SCENE_TYPES


def config_hash(config: dict) -> str:
    """Hash of what determines a run's numbers (the seed is tagged separately)."""
    blob = json.dumps(config, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def flatten(d: dict, prefix: str = "") -> dict[str, str]:
    out: dict[str, str] = {}
    for k, v in d.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, dict):
            out.update(flatten(v, key))
        else:
            out[key] = json.dumps(v, default=str) if not isinstance(v, str) else v
    return out


def git_state(repo: Path | None = None) -> tuple[str, bool]:
    repo = repo or Path(__file__).resolve().parents[1]
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True, text=True,
                                timeout=10, check=False).stdout.strip()
        dirty = bool(subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=repo,
                                    capture_output=True, text=True, timeout=10, check=False).stdout.strip())
    except (OSError, subprocess.SubprocessError):
        return "unknown", False
    return commit or "unknown", dirty


def data_fingerprint(cache_dir: Path) -> str:
    """Hash of the cache manifest: format version, parameters and every scan's content digest
    (its size and label where a manifest predates digests)."""
    manifest = Path(cache_dir) / "manifest.json"
    if not manifest.is_file():
        return "none"
    m = json.loads(manifest.read_text())
    # Machine-independent: no absolute paths or mtimes, so the same data hashes the same anywhere.
    scans = {sid: {"status": s.get("status"), "scene_type": s.get("scene_type"), "points": s.get("points"),
                   **({"digest": s["digest"]} if s.get("digest") else
                      {"sizes": sorted(v.get("size") for v in (s.get("sources") or {}).values()
                                       if isinstance(v, dict))})}
             for sid, s in sorted(m.get("scans", {}).items())}
    core = {"format_version": m.get("format_version"), "params": m.get("params"), "scans": scans}
    return hashlib.sha256(json.dumps(core, sort_keys=True, default=str).encode()).hexdigest()[:16]


def run_tags(experiment: str, row: str, profile: str, seed: int, run_key: str, data_root, stage: str,
             cache_dir=None, **extra) -> dict[str, str]:
    """The tags every run of the suite carries (names: benchmark.tracking), with ``extra`` ones;
    the data fingerprint is that of ``cache_dir`` (default ``<data_root>/cache``)."""
    from benchmark import tracking as T

    commit, dirty = git_state()
    root = Path(data_root) if data_root else None
    tags = {T.EXPERIMENT: experiment, T.ROW: row or "", T.PROFILE: profile, T.SEED: seed, T.RUN_KEY: run_key,
            T.GIT_COMMIT: commit, T.GIT_DIRTY: dirty, T.STAGE: stage,
            T.DATA_FINGERPRINT: data_fingerprint(Path(cache_dir) if cache_dir else root / "cache") if root else "none",
            T.DATA_ROOT: str(root) if root else "", **environment_tags(), **extra}
    return {k: str(v) for k, v in tags.items()}


def environment_tags() -> dict[str, str]:
    return {"torch_version": torch.__version__, "lightning_version": lightning.__version__,
            "numpy_version": np.__version__, "python_version": platform.python_version(),
            "device": torch.cuda.get_device_name(0) if torch.cuda.is_available() else f"cpu ({platform.machine()})",
            "torch_threads": str(torch.get_num_threads())}


class ScenebenchLogger(MLFlowLogger):
    """MLFlowLogger whose params are the CLI's resolved config (logged once, by the CLI)
    instead of Lightning's partial hparams dump."""

    def log_hyperparams(self, params) -> None:  # Lightning's automatic call: ignored on purpose
        return

    @rank_zero_only
    def log_metrics(self, metrics, step=None) -> None:
        """Per-epoch metrics at step = epoch (Lightning passes the global step, and adds the epoch
        to every dict it logs), so MLflow's charts and compare view read against the epoch."""
        if "epoch" in metrics:
            step = int(metrics["epoch"])
        super().log_metrics(metrics, step)

    @rank_zero_only
    def log_config(self, flat: dict[str, str], config_yaml: str) -> None:
        run = self.experiment.get_run(self.run_id)
        todo = {k: v[:6000] for k, v in flat.items() if k not in run.data.params}
        items = list(todo.items())
        from mlflow.entities import Param
        for i in range(0, len(items), 100):
            self.experiment.log_batch(self.run_id, params=[Param(k, v) for k, v in items[i:i + 100]])
        self.log_text("config.yaml", config_yaml)

    @rank_zero_only
    def set_tags(self, tags: dict[str, str]) -> None:
        for k, v in tags.items():
            self.experiment.set_tag(self.run_id, k, str(v))

    @rank_zero_only
    def log_text(self, name: str, text: str) -> None:
        self.experiment.log_text(self.run_id, text, name)

    @rank_zero_only
    def log_file(self, path: Path, artifact_path: str | None = None) -> None:
        self.experiment.log_artifact(self.run_id, str(path), artifact_path)


def predictions_frame(rows: list):
    """rows of (scene_id, target ScanNet id, probs[21]) -> the contract's predictions.csv frame."""
    import pandas as pd

    probs = np.array([r[2] for r in rows], dtype=np.float64).reshape(len(rows), NUM_SCENE_TYPES)
    df = pd.DataFrame({"scene_id": [r[0] for r in rows], "target": [int(r[1]) for r in rows],
                       "prediction": probs.argmax(1) + 1 if len(rows) else []})
    for j in range(NUM_SCENE_TYPES):
        df[f"prob_{j + 1}"] = probs[:, j].round(6)
    # names for a reader, after the contract's columns (ids stay the key)
    df["target_name"] = [SCENE_TYPES[t - 1] if t > 0 else "" for t in df["target"]]
    df["prediction_name"] = [SCENE_TYPES[p - 1] for p in df["prediction"]]
    return df


def write_predictions(logger: ScenebenchLogger, rows: list, confusion, csv_name: str, png_name: str) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / csv_name
        predictions_frame(rows).to_csv(path, index=False)
        logger.log_file(path)
        if confusion is not None:
            from models.metrics import plot_confusion

            png = Path(tmp) / png_name
            plot_confusion(np.asarray(confusion), png)
            logger.log_file(png)

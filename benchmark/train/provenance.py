"""What every run records in MLflow besides its metrics: provenance tags (git, libraries, data
fingerprint), the resolved config, predictions files. The store itself is benchmark.store.tracking's.
"""
from __future__ import annotations

import contextlib
import platform
import tempfile
import time
from pathlib import Path

import lightning
import numpy as np
import torch
from lightning.pytorch.loggers import MLFlowLogger
from lightning.pytorch.utilities import rank_zero_only

from benchmark.store.identity import config_hash, cpu_kind, data_fingerprint, flatten, git_state  # noqa: F401 - the run's identity
from benchmark.train import timing
from datamodules.scannet import NUM_SCENE_TYPES, SCENE_TYPES


def run_tags(experiment: str, row: str, profile: str, seed: int, run_key: str, data_root, stage: str,
             cache_dir=None, **extra) -> dict[str, str]:
    """The tags every run of the suite carries (names: benchmark.store.tracking), with ``extra`` ones;
    the data fingerprint is that of ``cache_dir`` (default ``<data_root>/cache``)."""
    from benchmark.store import tracking as T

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
            "torch_threads": str(torch.get_num_threads()), CPU_TAG: cpu_kind()}


CPU_TAG = "machine.cpu"  # the CPU kind (benchmark.store.identity.cpu_kind): runs compare byte for byte within one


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
        with timing.spent("tracking"):
            super().log_metrics(metrics, step)

    @rank_zero_only
    def log_config(self, flat: dict[str, str], config_yaml: str) -> None:
        with timing.spent("tracking"):
            self._log_config(flat, config_yaml)

    def _log_config(self, flat: dict[str, str], config_yaml: str) -> None:
        run = self.experiment.get_run(self.run_id)
        todo = {k: v[:6000] for k, v in flat.items() if k not in run.data.params}
        items = list(todo.items())
        from mlflow.entities import Param
        for i in range(0, len(items), 100):
            self.experiment.log_batch(self.run_id, params=[Param(k, v) for k, v in items[i:i + 100]])
        self.log_text("config.yaml", config_yaml)

    @rank_zero_only
    def set_tags(self, tags: dict[str, str]) -> None:
        with timing.spent("tracking"):
            for k, v in tags.items():
                self.experiment.set_tag(self.run_id, k, str(v))

    @rank_zero_only
    def log_text(self, name: str, text: str) -> None:
        with timing.spent("tracking"):
            self.experiment.log_text(self.run_id, text, name)

    @rank_zero_only
    def log_file(self, path: Path, artifact_path: str | None = None) -> None:
        with timing.spent("tracking"):
            self.experiment.log_artifact(self.run_id, str(path), artifact_path)

    @rank_zero_only
    def finalize(self, status: str = "success") -> None:
        """The checkpoints' upload (``log_model``) and the run's end, timed as
        ``workload/time/finalize``: after the fit, so outside ``workload/time/fit``."""
        t = time.perf_counter()
        super().finalize(status)
        if getattr(self, "_run_id", None):
            with contextlib.suppress(Exception):  # a run that was never started has nothing to time
                self.experiment.log_metric(self.run_id, "workload/time/finalize", time.perf_counter() - t)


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


TEST_PREDICTIONS = "test_predictions.csv"  # a run's predictions on the labelled test scans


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

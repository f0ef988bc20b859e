"""What every run records in MLflow: resolved config, tags, best/last metrics, predictions.

Tracking store: ``MLFLOW_TRACKING_URI`` or ``sqlite:///mlflow.db`` in the working directory
(MLflow's own default). Each run is tagged so that ``scenebench run`` can find it again by
config hash and seed.
"""
from __future__ import annotations

import hashlib
import json
import os
import platform
import subprocess
import tempfile
from pathlib import Path

import lightning
import numpy as np
import torch
from lightning.pytorch import Callback
from lightning.pytorch.loggers import MLFlowLogger
from lightning.pytorch.utilities import rank_zero_only

from datamodules.scannet import NUM_SCENE_TYPES

DEFAULT_TRACKING_URI = "sqlite:///mlflow.db"


_READY: set[str] = set()  # SQLite stores this process has made sure exist


def tracking_uri() -> str:
    """The store's URI; a SQLite store is created first if need be, under a lock (see below)."""
    uri = os.environ.get("MLFLOW_TRACKING_URI") or DEFAULT_TRACKING_URI
    if uri.startswith("sqlite:///") and uri not in _READY:
        _create_sqlite_store(uri)
        _READY.add(uri)
    return uri


def _create_sqlite_store(uri: str) -> None:
    """Create (migrate) a SQLite store while holding an exclusive lock beside it.

    Two processes opening a new store at once both run MLflow's schema migrations and one
    crashes (``table _alembic_tmp_experiments already exists``); after the first has finished,
    opening the store only reads the schema version.
    """
    import fcntl

    from mlflow.tracking import MlflowClient

    db = Path(uri[len("sqlite:///"):].split("?", 1)[0])
    if db.name in ("", ":memory:"):
        return
    db.parent.mkdir(parents=True, exist_ok=True)
    with open(db.with_name(f".{db.name}.lock"), "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        MlflowClient(uri)  # opening the store creates and migrates it when needed


def experiment_id(client, name: str) -> str:
    """The MLflow experiment's id, created when missing (safe against a concurrent creator)."""
    from mlflow.exceptions import MlflowException

    exp = client.get_experiment_by_name(name)
    if exp is not None:
        return exp.experiment_id
    try:
        return client.create_experiment(name)
    except MlflowException:
        return client.get_experiment_by_name(name).experiment_id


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
    return df


class BestLastTracker(Callback):
    """Paper protocol (best validation accuracy over epochs) and held-out protocol (last epoch).

    Logs ``best/*`` each epoch and ``last/*`` at the end; keeps the predictions of the best and
    the last epoch and writes them as ``predictions.csv`` / ``predictions_last.csv`` with the
    confusion matrices. Its state survives a resume through the checkpoint.
    """

    def __init__(self, monitor: str = "val/acc"):
        self.monitor = monitor
        self.best = {"value": -1.0, "epoch": -1, "metrics": {}, "rows": [], "confusion": None}

    def state_dict(self) -> dict:
        return {"best": self.best}

    def load_state_dict(self, state: dict) -> None:
        self.best = state["best"]

    def on_validation_end(self, trainer, pl_module) -> None:
        # on_validation_end, not on_validation_epoch_end: callbacks' epoch-end hooks run before the
        # module's, whose metrics would then still be the previous epoch's. Runs before
        # ModelCheckpoint, so a checkpoint holds the tracker state of its own epoch.
        if trainer.sanity_checking or self.monitor not in trainer.callback_metrics:
            return
        value = float(trainer.callback_metrics[self.monitor])
        metrics = {k: float(v) for k, v in trainer.callback_metrics.items()
                   if k.startswith("val/") and torch.is_tensor(v) and v.ndim == 0}
        if value > self.best["value"]:
            cm = getattr(pl_module, "last_confusion", None)
            self.best = {"value": value, "epoch": trainer.current_epoch, "metrics": metrics,
                         "rows": pl_module.last_predictions.get("val", []),
                         "confusion": cm.tolist() if cm is not None else None}
        if trainer.logger is not None:
            best = {"best/" + k[4:]: v for k, v in self.best["metrics"].items()}
            trainer.logger.log_metrics({**best, "best/epoch": float(self.best["epoch"])}, step=trainer.global_step)

    @rank_zero_only
    def on_fit_end(self, trainer, pl_module) -> None:
        logger = trainer.logger
        if not isinstance(logger, ScenebenchLogger):
            return
        last = {k: float(v) for k, v in trainer.callback_metrics.items()
                if k.startswith("val/") and torch.is_tensor(v) and v.ndim == 0}
        logger.log_metrics({"last/" + k[4:]: v for k, v in last.items()}, step=trainer.global_step)
        write_predictions(logger, self.best["rows"], self.best["confusion"], "predictions.csv", "confusion.png")
        cm = getattr(pl_module, "last_confusion", None)
        write_predictions(logger, pl_module.last_predictions.get("val", []),
                          cm.tolist() if cm is not None else None, "predictions_last.csv", "confusion_last.png")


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


class StepSeeder(Callback):
    """Reseed torch before every training step from (seed, epoch, step, rank).

    Model-side randomness (dropout) of a step then depends on nothing that ran before it, so a
    run resumed from a checkpoint draws exactly what an uninterrupted one draws, whatever
    Lightning or a data loader consumed from the global generator in between.
    """

    def __init__(self, seed: int):
        self.seed = seed

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx: int) -> None:
        torch.manual_seed(hash((self.seed, trainer.current_epoch, batch_idx, trainer.global_rank)) & 0x7FFFFFFF)

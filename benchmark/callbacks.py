"""The Lightning callbacks every fit gets from the CLI (the multi-task stage schedule lives with its
model, in models/multitask.py).

- BestLastTracker: the paper protocol (best validation accuracy over epochs) beside the held-out
  protocol (last epoch), with the predictions of both.
- StepSeeder: model-side randomness of a step fixed by (seed, epoch, step, rank).
"""
from __future__ import annotations

import torch
from lightning.pytorch import Callback
from lightning.pytorch.utilities import rank_zero_only

from benchmark.provenance import ScenebenchLogger, write_predictions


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

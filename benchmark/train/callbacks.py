"""The Lightning callbacks every fit gets from the CLI (the multi-task stage schedule lives with its
model, in models/multitask.py).

- BestLastTracker: the paper protocol (best validation accuracy over epochs) beside the held-out
  protocol (last epoch), with the predictions of both.
- StepSeeder: model-side randomness of a step fixed by (seed, epoch, step, rank).
- ValidateLastEpoch: the last epoch is validated (and so checkpointed) whatever the validation interval.
- CostMeter: what the run costs on its machine (seconds per batch, inputs per scene, peak memory),
  the numbers the dry run projects a full run from.
"""
from __future__ import annotations

import math
import os
import time
from pathlib import Path

import torch
from lightning.pytorch import Callback
from lightning.pytorch.utilities import rank_zero_only

from benchmark.train import timing
from benchmark.train.provenance import ScenebenchLogger, write_predictions


def headline(acc: float | None, miou: float | None, best_epoch: int | None, params_m: float | None) -> dict:
    """The run's headline metrics (acc, miou, best_epoch, params_m), those that are known."""
    values = {"acc": acc, "miou": miou, "best_epoch": best_epoch, "params_m": params_m}
    return {k: float(v) for k, v in values.items() if v is not None}


class BestLastTracker(Callback):
    """Paper protocol (best validation accuracy over epochs) and held-out protocol (last epoch).

    Logs ``val_best/*`` each epoch and ``val_last/*`` at the end; keeps the predictions of the best and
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
            best = {"val_best/" + k[4:]: v for k, v in self.best["metrics"].items()}
            trainer.logger.log_metrics({**best, "val_best/epoch": float(self.best["epoch"])}, step=trainer.current_epoch)

    @rank_zero_only
    def on_fit_end(self, trainer, pl_module) -> None:
        logger = trainer.logger
        if not isinstance(logger, ScenebenchLogger):
            return
        last = {k: float(v) for k, v in trainer.callback_metrics.items()
                if k.startswith("val/") and torch.is_tensor(v) and v.ndim == 0}
        logger.log_metrics({"val_last/" + k[4:]: v for k, v in last.items()}, step=trainer.current_epoch)
        # the headline numbers, top level: the columns MLflow's runs table and compare view sort by
        logger.log_metrics(headline(self.best["metrics"].get("val/acc"), self.best["metrics"].get("val/miou"),
                                    self.best["epoch"] + 1, pl_module.reported_parameters() / 1e6),
                           step=trainer.current_epoch)
        write_predictions(logger, self.best["rows"], self.best["confusion"], "predictions.csv", "confusion.png")
        cm = getattr(pl_module, "last_confusion", None)
        write_predictions(logger, pl_module.last_predictions.get("val", []),
                          cm.tolist() if cm is not None else None, "predictions_last.csv", "confusion_last.png")


class ValidateLastEpoch(Callback):
    """Validation after the last epoch, whatever ``check_val_every_n_epoch`` says. Lightning
    validates only at its multiples: 11 epochs validated every second one end with epoch 11 trained
    but never validated, its weights in no checkpoint (last.ckpt is written at validation end) and
    the run's "last" numbers epoch 10's."""

    def on_train_epoch_start(self, trainer, pl_module) -> None:
        if trainer.max_epochs is not None and trainer.current_epoch + 1 == trainer.max_epochs:
            trainer.check_val_every_n_epoch = 1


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


class ProgressLines(Callback):
    """Plain progress lines for logs and shared terminals (where no progress bar is shown): one
    line per epoch with the training loss and the validation accuracy, a line at least every
    ``every`` seconds inside a long epoch, and the run's accuracy when it ends. Every line starts
    with ``prefix`` (experiment, row, seed), so runners side by side can be told apart."""

    def __init__(self, prefix: str, every: float = 30.0):
        self.prefix, self.every = prefix, every
        self._epoch_t0 = self._last = 0.0
        self._validated = -1  # the epoch of the latest validation

    def say(self, text: str) -> None:
        print(f"{self.prefix} {text}", flush=True)

    @staticmethod
    def _value(trainer, key: str) -> float | None:
        v = trainer.callback_metrics.get(key)
        return float(v) if v is not None and torch.is_tensor(v) and v.ndim == 0 else None

    def on_train_epoch_start(self, trainer, pl_module) -> None:
        import time

        self._epoch_t0 = self._last = time.time()

    def on_validation_end(self, trainer, pl_module) -> None:
        if not trainer.sanity_checking:
            self._validated = trainer.current_epoch

    @rank_zero_only
    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx: int) -> None:
        import time

        now = time.time()
        if now - self._last >= self.every:
            self._last = now
            total = trainer.num_training_batches
            self.say(f"epoch {trainer.current_epoch + 1}/{trainer.max_epochs}: step {batch_idx + 1}/{total} "
                      f"({now - self._epoch_t0:.0f} s)")

    @rank_zero_only
    def on_train_epoch_end(self, trainer, pl_module) -> None:
        import time

        if not self._epoch_t0:  # resumed from a checkpoint written at this epoch's end: no epoch ran here
            self.say(f"resumed after epoch {trainer.current_epoch + 1}/{trainer.max_epochs}")
            return
        parts = [f"epoch {trainer.current_epoch + 1}/{trainer.max_epochs}"]
        loss = self._value(trainer, "train/loss")
        if loss is not None:
            parts.append(f"train/loss {loss:.3f}")
        acc = self._value(trainer, "val/acc")
        if acc is not None and self._validated == trainer.current_epoch:
            parts.append(f"val/acc {100 * acc:.1f} %")
        self.say("  ".join(parts) + f"  ({time.time() - self._epoch_t0:.0f} s)")

    @rank_zero_only
    def on_fit_end(self, trainer, pl_module) -> None:
        best = next((c for c in trainer.callbacks if isinstance(c, BestLastTracker)), None)
        acc = self._value(trainer, "val/acc")
        text = "done"
        if best is not None and best.best["epoch"] >= 0:
            text += f": best val/acc {100 * best.best['value']:.1f} % (epoch {best.best['epoch'] + 1})"
        if acc is not None:
            text += f", last {100 * acc:.1f} %"
        self.say(text)


def peak_memory_gib() -> dict[str, float]:
    """This process's peak resident memory (VmHWM; Linux carries ru_maxrss over from the parent
    across fork + exec, VmHWM is the process's own) and, on a GPU, torch's peak allocation."""
    out = {}
    status = Path("/proc/self/status")
    if status.is_file():
        for line in status.read_text().splitlines():
            if line.startswith("VmHWM:"):
                out["peak_rss_gib"] = int(line.split()[1]) / 2**20
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        out["peak_gpu_gib"] = torch.cuda.max_memory_allocated() / 2**30
    return out


TIME_PARTS = ("train_steps", "validation", "test", "checkpoint", "tracking")


class CostMeter(Callback):
    """Seconds per training batch (a micro-batch when gradients accumulate), network inputs (points
    or voxels) per scene, seconds of validation per scene and peak memory, logged once at the end
    of the fit as ``workload/*`` (a name that sorts after the curves in the UI). The first batch
    (allocator, lazy initialisation) is logged apart from the steady ones."""

    def __init__(self):
        self._fit_t0, self.startup_s = time.perf_counter(), float("nan")
        self.batch_s: list[float] = []
        self.inputs = self.scenes = self.val_scenes = 0
        self.val_s = 0.0
        self._t = 0.0
        self.first_epoch = 0  # where this process's fit began: a resumed fit trains the rest only

    @staticmethod
    def _sync(pl_module) -> None:
        if pl_module.device.type == "cuda":
            torch.cuda.synchronize(pl_module.device)

    def on_fit_start(self, trainer, pl_module) -> None:
        timing.reset()
        self._fit_t0 = time.perf_counter()
        t0 = os.environ.get(timing.RUN_T0_ENV)  # set by the runner when it starts the fit's process
        self.startup_s = max(0.0, time.time() - float(t0)) if t0 else float("nan")

    def on_train_start(self, trainer, pl_module) -> None:
        self.first_epoch = trainer.current_epoch

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx: int) -> None:
        self._sync(pl_module)
        self._t = time.perf_counter()
        timing.start("train_steps")

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx: int) -> None:
        self._sync(pl_module)
        timing.stop("train_steps")
        self.batch_s.append(time.perf_counter() - self._t)
        self.inputs += len(batch.xyz)
        self.scenes += batch.batch_size

    def on_validation_epoch_start(self, trainer, pl_module) -> None:
        timing.start("validation")

    def on_validation_epoch_end(self, trainer, pl_module) -> None:
        timing.stop("validation")

    def on_test_epoch_start(self, trainer, pl_module) -> None:
        timing.start("test")

    def on_test_epoch_end(self, trainer, pl_module) -> None:
        timing.stop("test")

    def on_validation_batch_start(self, trainer, pl_module, batch, batch_idx: int, dataloader_idx: int = 0) -> None:
        self._sync(pl_module)
        self._t = time.perf_counter()

    def on_validation_batch_end(self, trainer, pl_module, outputs, batch, batch_idx: int,
                                dataloader_idx: int = 0) -> None:
        self._sync(pl_module)
        self.val_s += time.perf_counter() - self._t
        self.val_scenes += batch.batch_size

    @rank_zero_only
    def on_fit_end(self, trainer, pl_module) -> None:
        if trainer.logger is None or not self.batch_s:
            return
        steady = self.batch_s[1:] or self.batch_s
        metrics = {"workload/first_batch_s": self.batch_s[0],
                   "workload/batch_s": float(sorted(steady)[len(steady) // 2]),
                   "workload/batches": float(len(self.batch_s)),
                   "workload/scenes_per_batch": self.scenes / len(self.batch_s),
                   "workload/inputs_per_scene": self.inputs / self.scenes,
                   "workload/accumulate": float(trainer.accumulate_grad_batches),
                   # the runner scales a resumed run's time by these (benchmark/experiments/costs.py)
                   "workload/epochs_run": float(trainer.current_epoch - self.first_epoch),
                   "workload/max_epochs": float(trainer.max_epochs or trainer.current_epoch)}
        if self.val_scenes:
            metrics["workload/val_s_per_scene"] = self.val_s / self.val_scenes
        metrics.update({f"workload/{k}": v for k, v in peak_memory_gib().items()})
        metrics.update(self.time_split())
        trainer.logger.log_metrics(metrics, step=trainer.current_epoch)

    def time_split(self) -> dict[str, float]:
        """``workload/time/*``: this fit's wall seconds by part (benchmark/train/timing.py); ``other`` is
        the fit's time that no part claims (data loading, Lightning's loop)."""
        fit = time.perf_counter() - self._fit_t0
        parts = {p: timing.PARTS.get(p, 0.0) for p in TIME_PARTS}
        out = {f"workload/time/{p}": v for p, v in parts.items()}
        out["workload/time/fit"] = fit
        out["workload/time/other"] = max(0.0, fit - sum(parts.values()))
        if not math.isnan(self.startup_s):  # the runner started this process
            out["workload/time/startup"] = self.startup_s
        return out

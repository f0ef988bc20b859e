"""SceneClassifier: one LightningModule for every backbone.

The backbone turns a :class:`SceneBatch` into global features, the head into 21 logits. Metrics
accumulate over the whole evaluation set (across DDP processes) and the per-scene class
probabilities of every validation epoch are kept, so callbacks can write ``predictions.csv``
for the best and the last epoch.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from lightning import LightningModule
from torch import Tensor, nn

from datamodules.batch import PADDING_ID, SceneBatch
from datamodules.scannet import IGNORE, NUM_SCENE_TYPES
from models.heads import MLPHead
from models.metrics import SceneTypeMetrics
from models.ops.precision import autocast, check_precision, describe, effective_precision
from models.optim import make_optimizer


def _gather_objects(obj):
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        out = [None] * torch.distributed.get_world_size()
        torch.distributed.all_gather_object(out, obj)
        return [x for part in out for x in part]
    return list(obj)


class SceneModule(LightningModule):
    """What every scene-type model shares: evaluation over the whole set, predictions, Adam.

    Subclasses define ``forward(batch)`` returning scene logits (B, 21), or a tuple whose first
    element they are, and ``training_step``.
    """

    def __init__(self):
        super().__init__()
        self.val_metrics = SceneTypeMetrics()
        self.test_metrics = SceneTypeMetrics()
        self._outputs: dict[str, list] = {"val": [], "test": []}
        self.last_predictions: dict[str, list] = {}  # stage -> rows of the last finished epoch

    # The resolved model and input settings, set by the CLI and stored in every checkpoint, so a
    # checkpoint alone rebuilds its model (``scenebench classify``) without pickled objects.
    scenebench_config: dict | None = None

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        if self.scenebench_config is not None:
            checkpoint["scenebench"] = self.scenebench_config

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def effective_precision(self, device_type: str) -> str:
        """The precision a forward on ``device_type`` runs at (a run's ``precision`` tag)."""
        return effective_precision(self.hparams.get("precision", "32"), device_type)

    def precision_text(self, device_type: str) -> str:
        """The same, and whether bfloat16 was native or fell back (a run's ``precision.effective`` tag)."""
        return describe(self.hparams.get("precision", "32"), device_type)

    def autocast(self, batch: SceneBatch):
        """The context of a forward at the model's ``precision`` setting (models/ops/precision.py)."""
        return autocast(self.hparams.get("precision", "32"), batch.xyz.device.type)

    def reported_parameters(self) -> int:
        """The parameter count Table 1 reports for this model (all of them by default)."""
        return self.num_parameters()

    def scene_logits(self, batch: SceneBatch) -> Tensor:
        out = self(batch)
        return out[0] if isinstance(out, tuple) else out

    def _loss(self, logits: Tensor, batch: SceneBatch) -> Tensor:
        return F.cross_entropy(logits, batch.label, ignore_index=IGNORE,
                               label_smoothing=self.hparams.get("label_smoothing", 0.0))

    def _eval_step(self, batch: SceneBatch, stage: str) -> None:
        logits = self.scene_logits(batch)
        known = batch.label != IGNORE
        if known.any():
            self.log(f"{stage}/loss", self._loss(logits, batch), on_step=False, on_epoch=True,
                     batch_size=int(known.sum()), sync_dist=True)
            metrics = self.val_metrics if stage == "val" else self.test_metrics
            metrics.update(logits[known].argmax(1), batch.label[known])
        probs = logits.float().softmax(1).cpu()
        for sid, t, p in zip(batch.scene_id, batch.label.tolist(), probs):
            if sid != PADDING_ID:
                self._outputs[stage].append((sid, t + 1 if t != IGNORE else 0, p.tolist()))

    def validation_step(self, batch: SceneBatch, batch_idx: int) -> None:
        self._eval_step(batch, "val")

    def test_step(self, batch: SceneBatch, batch_idx: int) -> None:
        self._eval_step(batch, "test")

    def predict_step(self, batch: SceneBatch, batch_idx: int) -> list:
        probs = self.scene_logits(batch).float().softmax(1).cpu()
        return [(sid, t + 1 if t != IGNORE else 0, p.tolist())
                for sid, t, p in zip(batch.scene_id, batch.label.tolist(), probs) if sid != PADDING_ID]

    def _eval_epoch_end(self, stage: str) -> None:
        metrics = self.val_metrics if stage == "val" else self.test_metrics
        rows = sorted(_gather_objects(self._outputs[stage]))
        self._outputs[stage] = []
        if self.trainer.sanity_checking:
            metrics.reset()
            return
        self.last_predictions[stage] = rows
        if metrics.update_called:
            values = metrics.compute()  # already reduced over processes by torchmetrics
            metrics.reset()
            for k, v in values.items():
                if k != "confmat":
                    self.log(f"{stage}/{k}", float(v), sync_dist=False)
            self.last_confusion = values["confmat"]
            self.log(f"{stage}/num_scans", float(values["confmat"].sum()), sync_dist=False)

    def on_validation_epoch_end(self) -> None:
        self._eval_epoch_end("val")

    def on_test_epoch_end(self) -> None:
        self._eval_epoch_end("test")

    def configure_optimizers(self):
        return self._adam([p for p in self.parameters() if p.requires_grad])

    def _adam(self, params):
        opt = make_optimizer(self.hparams.get("optimizer", "adam"), params, lr=self.hparams.lr,
                             weight_decay=self.hparams.weight_decay)
        if self.hparams.scheduler == "none":
            return opt
        if self.hparams.scheduler != "cosine":
            raise ValueError(f"unknown scheduler {self.hparams.scheduler!r} (cosine or none)")
        # Annealed per optimiser step, not per epoch: Lightning checkpoints at validation end, before
        # an epoch-interval scheduler steps, and does not replay that step on resume.
        steps = max(1, int(self.trainer.estimated_stepping_batches))
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=steps)
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}


class SceneClassifier(SceneModule):
    """Args:
        backbone: an nn.Module with ``out_dim`` mapping a batch to (B, out_dim) features.
        head: keyword arguments of :class:`MLPHead` (hidden sizes, dropout, activation).
        lr, weight_decay, optimizer: ``adam`` (the paper: Adam, lr 1e-3) or ``adamw`` (PointNeXt's recipe).
        scheduler: ``cosine`` (annealed over the run, the paper for PointNet and DGCNN) or ``none``.
        label_smoothing: cross-entropy label smoothing (0 in the paper).
        compile: ``torch.compile`` the backbone (models/compile.py: slower on CPU, so off by default).
        precision: ``32`` or ``bf16-mixed``, the forward under bfloat16 autocast where the device
            multiplies bfloat16 natively (models/ops/precision.py); a model setting rather than the
            Trainer's so that evaluation and ``classify`` run a checkpoint as it was trained.
    """

    def __init__(self, backbone: nn.Module, head: dict | None = None, lr: float = 1e-3,
                 weight_decay: float = 0.0, scheduler: str = "cosine", label_smoothing: float = 0.0,
                 optimizer: str = "adam", compile: bool = False, precision: str = "32"):
        super().__init__()
        check_precision(precision)
        self.save_hyperparameters(ignore=["backbone"])
        if compile:
            from models.compile import compile_in_place

            backbone = compile_in_place(backbone)
        self.backbone = backbone
        self.head = MLPHead(backbone.out_dim, num_classes=NUM_SCENE_TYPES, **(head or {}))

    def forward(self, batch: SceneBatch) -> Tensor:
        with self.autocast(batch):
            logits = self.head(self.backbone(batch))
        return logits.float()

    def training_step(self, batch: SceneBatch, batch_idx: int) -> Tensor:
        loss = self._loss(self(batch), batch)
        self.log("train/loss", loss, on_step=False, on_epoch=True, batch_size=batch.batch_size, sync_dist=True)
        return loss

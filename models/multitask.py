"""The multi-task network's LightningModule and its staged schedule, in one home.

``MultiTaskSceneNet`` trains models.unet.Res16UNet34C (scene logits and per-voxel semantic
logits) with L = alpha L_cls + (1 - alpha) L_sem and knows what each stage means (its loss
weight, frozen parts, optimiser); ``StagedMultiTaskSchedule``, a Lightning callback, decides
when a stage begins. The schedule calls the module, never the other way round: the module holds
the stages as plain data.

The paper's stages (docs/facts.md section 9), from YAML:

1. alpha = 0: semantic segmentation only (Adam 1e-3 as the paper's text, poly decay; authors' code: SGD 0.1);
2. encoder and decoder frozen, alpha = 1: only the classification head trains (Adam 1e-3);
3. everything unfrozen, end-to-end fine-tuning with a small learning rate (Adam 1e-5).

The stage is a function of the epoch, stored in the checkpoint, so a run resumed in the middle of
a stage continues that stage with its own optimiser state, and one resumed at a boundary starts
the next stage exactly as a straight run.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from lightning.pytorch import Callback
from torch import Tensor, nn
from torchmetrics.classification import MulticlassJaccardIndex

from datamodules.batch import SceneBatch
from datamodules.scannet import IGNORE, NUM_SEMANTIC_CLASSES, SEMANTIC_CLASSES
from models.lit import SceneModule
from models.ops.precision import check_precision
from models.optim import make_optimizer

DEFAULT_STAGES = [
    {"name": "segmentation", "epochs": 100, "alpha": 0.0, "freeze": [],
     "optimizer": {"name": "sgd", "lr": 0.1, "momentum": 0.9, "weight_decay": 1e-4}, "scheduler": "poly"},
    {"name": "classifier", "epochs": 100, "alpha": 1.0, "freeze": ["encoder", "decoder", "seg_head"],
     "optimizer": {"name": "adam", "lr": 1e-3}, "scheduler": "none"},
    {"name": "finetune", "epochs": 100, "alpha": 0.5, "freeze": [],
     "optimizer": {"name": "adam", "lr": 1e-5}, "scheduler": "none"},
]
PARTS = ("encoder", "decoder", "seg_head", "cls_head")


class MultiTaskSceneNet(SceneModule):
    """Scene classification with auxiliary semantic segmentation: L = alpha L_cls + (1 - alpha) L_sem.

    Args:
        network: returns (scene logits (B, 21), semantic logits (P, 20)) and has the parts
            ``encoder``, ``decoder``, ``seg_head``, ``cls_head`` (models.unet.Res16UNet34C).
        alpha: the loss weight when no schedule sets it (StagedMultiTaskSchedule sets it per stage).
        lr, weight_decay, scheduler: the optimiser when no schedule gives one (Adam).
        precision: ``32`` or ``bf16-mixed``: the forward under bfloat16 autocast, where the sparse
            convs multiply in bfloat16 and sum in float32 (models/sparse/functional.py).
    """

    def __init__(self, network: nn.Module, alpha: float = 0.5, lr: float = 1e-3, weight_decay: float = 0.0,
                 scheduler: str = "none", label_smoothing: float = 0.0, precision: str = "32"):
        super().__init__()
        check_precision(precision)
        self.save_hyperparameters(ignore=["network"])
        self.network = network
        self.alpha = alpha
        self.stages: list[dict] | None = None  # set by StagedMultiTaskSchedule.setup (plain data)
        self.stage_index = 0
        self.seg_metrics = nn.ModuleDict({s: MulticlassJaccardIndex(NUM_SEMANTIC_CLASSES, average="none",
                                                                   ignore_index=IGNORE) for s in ("val", "test")})

    def reported_parameters(self) -> int:
        # The paper's 35.3 M counts the encoder and the classification head, not the decoder.
        parts = (self.network.encoder, self.network.cls_head)
        return sum(p.numel() for part in parts for p in part.parameters())

    def forward(self, batch: SceneBatch) -> tuple[Tensor, Tensor | None]:
        # Stage 2 (alpha = 1, decoder frozen) needs no segmentation: skip the decoder's cost.
        with self.autocast(batch):
            scene, sem = self.network(batch, segment=self.alpha < 1.0 or not self.training)
        return scene.float(), None if sem is None else sem.float()

    def training_step(self, batch: SceneBatch, batch_idx: int) -> Tensor:
        scene, sem = self(batch)
        loss = scene.new_zeros(())
        if self.alpha > 0:
            l_cls = self._loss(scene, batch)
            loss = loss + self.alpha * l_cls
            self.log("train/loss_cls", l_cls, on_step=False, on_epoch=True, batch_size=batch.batch_size)
        if self.alpha < 1 and sem is not None and bool((batch.sem != IGNORE).any()):
            l_sem = F.cross_entropy(sem, batch.sem, ignore_index=IGNORE)
            loss = loss + (1 - self.alpha) * l_sem
            self.log("train/loss_sem", l_sem, on_step=False, on_epoch=True, batch_size=batch.batch_size)
        self.log("train/loss", loss, on_step=False, on_epoch=True, batch_size=batch.batch_size, sync_dist=True)
        self.log("train/alpha", float(self.alpha), on_step=False, on_epoch=True, batch_size=batch.batch_size)
        return loss

    def _eval_step(self, batch: SceneBatch, stage: str) -> None:
        super()._eval_step(batch, stage)
        _, sem = self._cached
        if sem is not None and bool((batch.sem != IGNORE).any()):
            self.seg_metrics[stage].update(sem.argmax(1), batch.sem)

    def scene_logits(self, batch: SceneBatch) -> Tensor:
        self._cached = self(batch)
        return self._cached[0]

    def _eval_epoch_end(self, stage: str) -> None:
        super()._eval_epoch_end(stage)
        metric = self.seg_metrics[stage]
        if metric.update_called and not self.trainer.sanity_checking:
            iou = metric.compute()
            self.log(f"{stage}/seg_miou", float(iou.mean()))
            for name, v in zip(SEMANTIC_CLASSES, iou.tolist()):
                self.log(f"{stage}/seg_iou/{name}", v)
        metric.reset()

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        super().on_save_checkpoint(checkpoint)
        checkpoint["scenebench_stage"] = self.stage_index

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        # Before the optimiser is built on resume: configure_optimizers then builds the stage's own.
        self.stage_index = int(checkpoint.get("scenebench_stage", 0))

    # --- what a stage means (StagedMultiTaskSchedule decides when) ---------------------------------
    def enter_stage(self, index: int) -> None:
        """Loss weight and frozen parts of stage ``index``. Frozen means frozen: no gradients, and the
        part stays in eval mode so that its BatchNorm running statistics do not move either."""
        self.stage_index = index
        stage = self.stages[index]
        self.alpha = float(stage["alpha"])
        frozen = set(stage.get("freeze", []))
        for part in PARTS:
            for p in getattr(self.network, part).parameters():
                p.requires_grad_(part not in frozen)
        self.keep_frozen_in_eval()

    def keep_frozen_in_eval(self) -> None:
        frozen = set(self.stages[self.stage_index].get("freeze", [])) if self.stages else set()
        for part in PARTS:
            getattr(self.network, part).train(self.training and part not in frozen)

    def _stage_steps(self, index: int) -> int:
        trainer = self.trainer
        if trainer.train_dataloader is None:  # the first optimiser is built before the fit loop loads its data
            trainer.fit_loop.setup_data()
        per_epoch = max(1, int(trainer.num_training_batches)) if trainer.num_training_batches != float("inf") else 1
        return max(1, per_epoch * int(self.stages[index]["epochs"]) // max(1, trainer.accumulate_grad_batches))

    def configure_optimizers(self):
        if self.stages is None:
            return self._adam([p for p in self.parameters() if p.requires_grad])
        self.enter_stage(self.stage_index)
        stage = self.stages[self.stage_index]
        cfg = dict(stage.get("optimizer") or {"name": "adam", "lr": 1e-3})
        name = cfg.pop("name", "adam").lower()
        opt = make_optimizer(name, [p for p in self.parameters() if p.requires_grad], **cfg)
        if stage.get("scheduler", "none") == "poly":
            steps = self._stage_steps(self.stage_index)
            sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda t: max(0.0, 1 - t / steps) ** 0.9)
            return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}
        return opt


class StagedMultiTaskSchedule(Callback):
    """The paper's three stages in one ``fit``: which stage an epoch belongs to, and the switch.

    Args:
        stages: list of {name, epochs, alpha, freeze: parts of the network (encoder, decoder,
            seg_head, cls_head), optimizer: {name: sgd|adam, lr, momentum, weight_decay},
            scheduler: poly|none, batch_size (optional; default the datamodule's)}. The run lasts
            the sum of the stages' epochs (it sets ``trainer.max_epochs``).

    A stage's own ``batch_size`` matters for the classifier stages of a coarse-voxel profile: the
    classification head ends at stride 64, which at 10 cm voxels is one or two sites a scan, so its
    last BatchNorm normalises over about one value per scan of the batch. Small batches suit
    segmentation (thousands of labelled voxels a scan, more steps per epoch), not that layer.
    """

    def __init__(self, stages: list[dict] | None = None):
        self.stages = [dict(s) for s in (stages or DEFAULT_STAGES)]
        for s in self.stages:
            unknown = set(s) - {"name", "epochs", "alpha", "freeze", "optimizer", "scheduler", "batch_size"}
            if unknown:
                raise ValueError(f"unknown stage key(s): {', '.join(sorted(unknown))}")
            bad = set(s.get("freeze", [])) - set(PARTS)
            if bad:
                raise ValueError(f"cannot freeze {', '.join(sorted(bad))}: parts are {', '.join(PARTS)}")

    @property
    def total_epochs(self) -> int:
        return sum(int(s["epochs"]) for s in self.stages)

    def stage_at(self, epoch: int) -> int:
        end = 0
        for i, s in enumerate(self.stages):
            end += int(s["epochs"])
            if epoch < end:
                return i
        return len(self.stages) - 1

    def setup(self, trainer, pl_module, stage: str) -> None:
        pl_module.stages = self.stages
        if stage == "fit":  # the stages define the length of the run
            trainer.fit_loop.max_epochs = self.total_epochs
            self._reload_every = trainer.reload_dataloaders_every_n_epochs
            dm = trainer.datamodule
            self._base_batch = dm.hparams.batch_size if dm is not None and "batch_size" in dm.hparams else None

    def _use_batch_size(self, trainer, index: int) -> bool:
        """Set the datamodule's batch size to stage ``index``'s; True if it changed."""
        want = self.stages[index].get("batch_size", self._base_batch)
        dm = trainer.datamodule
        if want is None or dm is None or self._base_batch is None or dm.hparams.batch_size == want:
            return False
        dm.hparams.batch_size = int(want)
        return True

    def on_train_start(self, trainer, pl_module) -> None:
        # A resumed run: the epoch is restored only now, after the fit loop built its first train
        # loader at the config's batch size; dropping that loader makes the epoch build its own.
        if self._use_batch_size(trainer, self.stage_at(trainer.current_epoch)):
            trainer.fit_loop._combined_loader = None

    def on_train_epoch_end(self, trainer, pl_module) -> None:
        # Lightning builds the next epoch's train loader before on_train_epoch_start, if told to reload.
        if self._use_batch_size(trainer, self.stage_at(trainer.current_epoch + 1)):
            trainer.reload_dataloaders_every_n_epochs = 1

    def on_train_epoch_start(self, trainer, pl_module) -> None:
        trainer.reload_dataloaders_every_n_epochs = self._reload_every
        index = self.stage_at(trainer.current_epoch)
        if index != pl_module.stage_index:
            pl_module.stage_index = index
            trainer.strategy.setup_optimizers(trainer)  # the new stage's optimiser, from configure_optimizers
        pl_module.enter_stage(index)
        if trainer.logger is not None:
            trainer.logger.log_metrics({"train/stage": float(index + 1)}, step=trainer.current_epoch)

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx: int) -> None:
        # Lightning puts the whole module back in train mode after validation: keep frozen parts in eval.
        pl_module.keep_frozen_in_eval()

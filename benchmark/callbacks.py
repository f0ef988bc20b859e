"""StagedMultiTaskSchedule: the paper's three-stage multi-task training in one ``fit``.

Stages (docs/facts.md section 9), each with its epochs, loss weight, frozen parts and optimiser
from YAML:

1. alpha = 0: semantic segmentation only (authors: SGD lr 0.1, momentum 0.9, poly decay);
2. encoder and decoder frozen, alpha = 1: only the classification head trains (Adam 1e-3);
3. everything unfrozen, end-to-end fine-tuning with a small learning rate (Adam 1e-5).

Frozen means frozen: no gradients, and the part stays in eval mode so that its BatchNorm
running statistics do not move either. The stage is a function of the epoch, stored in the
checkpoint, so a run resumed in the middle of a stage continues that stage with its own
optimiser state, and one resumed at a boundary starts the next stage exactly as a straight run.
"""
from __future__ import annotations

import torch
from lightning.pytorch import Callback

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


class StagedMultiTaskSchedule(Callback):
    """Args:
        stages: list of {name, epochs, alpha, freeze: parts of the network (encoder, decoder,
            seg_head, cls_head), optimizer: {name: sgd|adam, lr, momentum, weight_decay},
            scheduler: poly|none}. The run lasts the sum of the stages' epochs (it sets
            ``trainer.max_epochs``).
    """

    def __init__(self, stages: list[dict] | None = None):
        self.stages = [dict(s) for s in (stages or DEFAULT_STAGES)]
        for s in self.stages:
            unknown = set(s) - {"name", "epochs", "alpha", "freeze", "optimizer", "scheduler"}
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

    def _stage_steps(self, trainer, index: int) -> int:
        if trainer.train_dataloader is None:  # the first optimiser is built before the fit loop loads its data
            trainer.fit_loop.setup_data()
        per_epoch = max(1, int(trainer.num_training_batches)) if trainer.num_training_batches != float("inf") else 1
        return max(1, per_epoch * int(self.stages[index]["epochs"]) // max(1, trainer.accumulate_grad_batches))

    # --- hooks -------------------------------------------------------------------------------------
    def setup(self, trainer, pl_module, stage: str) -> None:
        pl_module.stage_schedule = self
        if stage == "fit":  # the stages define the length of the run
            trainer.fit_loop.max_epochs = self.total_epochs

    def on_train_epoch_start(self, trainer, pl_module) -> None:
        index = self.stage_at(trainer.current_epoch)
        if index != pl_module.stage_index:
            pl_module.stage_index = index
            trainer.strategy.setup_optimizers(trainer)  # the new stage's optimiser, from configure_optimizers
        self.apply(pl_module, index)
        if trainer.logger is not None:
            trainer.logger.log_metrics({"train/stage": float(index + 1)}, step=trainer.global_step)

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx: int) -> None:
        # Lightning puts the whole module back in train mode after validation: keep frozen parts in eval.
        self._set_modes(pl_module, self.stages[pl_module.stage_index])

    # --- what a stage means ---------------------------------------------------------------------
    def apply(self, pl_module, index: int) -> None:
        stage = self.stages[index]
        pl_module.alpha = float(stage["alpha"])
        frozen = set(stage.get("freeze", []))
        for part in PARTS:
            for p in getattr(pl_module.network, part).parameters():
                p.requires_grad_(part not in frozen)
        self._set_modes(pl_module, stage)

    @staticmethod
    def _set_modes(pl_module, stage: dict) -> None:
        frozen = set(stage.get("freeze", []))
        for part in PARTS:
            getattr(pl_module.network, part).train(pl_module.training and part not in frozen)

    def optimizer_for(self, pl_module, index: int):
        self.apply(pl_module, index)
        stage = self.stages[index]
        cfg = dict(stage.get("optimizer") or {"name": "adam", "lr": 1e-3})
        name = cfg.pop("name", "adam").lower()
        params = [p for p in pl_module.parameters() if p.requires_grad]
        opt = make_optimizer(name, params, **cfg)
        if stage.get("scheduler", "none") == "poly":
            steps = self._stage_steps(pl_module.trainer, index)
            sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda t: max(0.0, 1 - t / steps) ** 0.9)
            return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}
        return opt

"""Would a longer stage 3 lift the multi-task net? Fine-tune a finished run for more epochs.

``python -m perf.multitask_finetune CHECKPOINT [--data-root DIR] [--epochs 5] [--lr 1e-4]
[--batch-size B] [--cls-head-stride 1]``
loads a multi-task checkpoint (the last one of a finished run, say), trains the whole network
end to end as the schedule's stage 3 does (L = alpha L_cls + (1 - alpha) L_sem, Adam, nothing
frozen; a fresh optimiser), validates after every epoch and prints scene accuracy and
segmentation mIoU. The data settings (batch, voxels, augmentation) are the checkpoint's own.
Why: in the quick profile the classifier stage plateaus within a few epochs while the two
fine-tuning epochs still gain; this measures how much more fine-tuning would give.
"""
from __future__ import annotations

import tempfile
import time

import lightning as L
from lightning.pytorch import Callback

from datamodules.datamodule import ScanNetDataModule
from models.multitask import StagedMultiTaskSchedule
from perf.multitask_heads import checkpoint_parser, load


class _Record(Callback):
    def __init__(self, log):
        self.rows, self.emit, self.start = [], log, time.perf_counter()

    def on_train_epoch_end(self, trainer, pl_module):  # after the epoch's validation (the module logs it)
        m = trainer.callback_metrics
        row = {"epoch": trainer.current_epoch + 1, "acc": float(m["val/acc"]),
               "seg_miou": float(m["val/seg_miou"]) if "val/seg_miou" in m else None}
        self.rows.append(row)
        seg = "-" if row["seg_miou"] is None else f"{100 * row['seg_miou']:.1f} %"
        self.emit(f"epoch {row['epoch']} ({time.perf_counter() - self.start:.0f} s): val acc {100 * row['acc']:.1f} %, "
                 f"seg mIoU {seg}")


def run(module, data: dict, epochs: int = 5, lr: float = 1e-4, alpha: float = 0.5, seed: int = 0,
        log=print) -> list[dict]:
    """``module``: a models.multitask.MultiTaskSceneNet; ``data``: ScanNetDataModule arguments.
    Returns one {epoch, acc, seg_miou} per epoch (fractions)."""
    L.seed_everything(seed, verbose=False)
    dm = ScanNetDataModule(**data)
    dm.prepared = True
    stage = {"name": "finetune", "epochs": epochs, "alpha": alpha, "freeze": [],
             "optimizer": {"name": "adam", "lr": lr}, "scheduler": "none"}
    module.stage_index = 0
    # a loaded checkpoint comes in eval mode, and Lightning keeps the mode it finds: BatchNorm would
    # train on frozen running statistics, which stage 3 of a real run does not do
    module.train()
    record = _Record(log)
    with tempfile.TemporaryDirectory() as tmp:
        trainer = L.Trainer(max_epochs=epochs, accelerator="cpu", devices=1, logger=False, enable_progress_bar=False,
                            enable_model_summary=False, enable_checkpointing=False, num_sanity_val_steps=0,
                            default_root_dir=tmp, callbacks=[StagedMultiTaskSchedule([stage]), record])
        trainer.fit(module, dm)
    return record.rows


def main(argv: list[str] | None = None) -> None:
    p = checkpoint_parser("python -m perf.multitask_finetune", __doc__, "runs/table1/<key>-s0/last.ckpt", 5)
    p.add_argument("--lr", type=float, default=1e-4)
    p.add_argument("--alpha", type=float, default=0.5)
    p.add_argument("--batch-size", type=int, help="default: the checkpoint's own")
    p.add_argument("--cls-head-stride", type=int, choices=(1, 2),
                   help="run the trained classification head's two convs at this stride (same weights)")
    a = p.parse_args(argv)
    module, data = load(a)
    if a.batch_size:
        data["batch_size"] = a.batch_size
    if a.cls_head_stride:
        module.network.cls_head.set_stride(a.cls_head_stride)
    run(module, data, a.epochs, a.lr, a.alpha, a.seed)


if __name__ == "__main__":
    main()

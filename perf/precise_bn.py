"""Does the multi-task net's late jump come from BatchNorm statistics that lag its weights?

``python -m perf.precise_bn CHECKPOINT [--data-root DIR] [--batches 52] [--batch-size 16]``
validates a multi-task checkpoint as it is, then replaces every BatchNorm's running mean and
variance by their plain average over ``--batches`` augmented training batches (forward only, in
train mode, no weight changes; "precise BN") and validates again. Prints scene accuracy and
segmentation mIoU before and after.
Why: in the quick profile the multi-task net gains most of its stage-3 accuracy in the last two
epochs, as the rate decays to zero (seed 0: 56.0 % after epoch 12, 69.2 after 14). If recomputed
statistics lift a mid-stage checkpoint, the running statistics (momentum 0.1) lag the weights and
a shorter stage 3 could end the same way.
"""
from __future__ import annotations

import tempfile

import lightning as L
import torch
from torch import nn

from datamodules.datamodule import ScanNetDataModule
from perf.multitask_heads import checkpoint_parser, load


def validate(module, dm) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        trainer = L.Trainer(accelerator="cpu", devices=1, logger=False, enable_progress_bar=False,
                            enable_model_summary=False, enable_checkpointing=False, default_root_dir=tmp)
        m = trainer.validate(module, dm, verbose=False)[0]
    return {k: m[k] for k in ("val/acc", "val/seg_miou") if k in m}


@torch.no_grad()
def recompute_statistics(module, dm, batches: int) -> None:
    norms = [m for m in module.modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)]
    for bn in norms:
        bn.reset_running_stats()
        bn.momentum = None  # a cumulative average over the batches below
    module.train()
    module.alpha = 0.5  # stage 3: the decoder and both heads run
    for i, batch in enumerate(dm.train_dataloader()):
        if i >= batches:
            break
        module(batch)
    module.eval()


def run(module, data: dict, batches: int = 52, seed: int = 0) -> tuple[dict, dict]:
    """``module``: a models.multitask.MultiTaskSceneNet; ``data``: ScanNetDataModule arguments.
    Returns the validation metrics before and after recomputing the statistics."""
    L.seed_everything(seed, verbose=False)
    dm = ScanNetDataModule(**data)
    dm.prepared = True
    dm.setup("fit")
    before = validate(module, dm)
    recompute_statistics(module, dm, batches)
    return before, validate(module, dm)


def main(argv: list[str] | None = None) -> None:
    p = checkpoint_parser("python -m perf.precise_bn", __doc__, "runs/table1/<key>-s0/last.ckpt")
    p.add_argument("--batches", type=int, default=52, help="training batches to average (52: one epoch at 16)")
    p.add_argument("--batch-size", type=int, default=16, help="stage 3's batch size in the quick profile")
    a = p.parse_args(argv)
    module, data = load(a)
    data["batch_size"] = a.batch_size
    before, after = run(module, data, a.batches, a.seed)
    print(f"{a.checkpoint} as saved: {before}")
    print(f"after recomputing the BatchNorm statistics over {a.batches} batches of {a.batch_size}: {after}")


if __name__ == "__main__":
    main()

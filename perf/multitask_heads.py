"""Does the scene type live in a trained multi-task encoder, and which head gets it out?

``python -m perf.multitask_heads CHECKPOINT [--data-root DIR] [--epochs 8]`` freezes the encoder
of a multi-task checkpoint (models.unet.Res16UNet34C) and, on its stride-16 output:

- fits a logistic regression on each scan's globally averaged features (train scans without
  augmentation, as a probe of what the features hold, not a head the network could train);
- trains several classification heads side by side, one encoder pass per batch: the paper's
  head (conv k3 s2, BN, conv k3 s2, BN, ReLU, pooling, linear) at Adam 1e-3 (stage 2 of the
  schedule) and 1e-4, the same head on train scans without augmentation, and global average
  pooling -> linear.

It prints the probe's validation accuracy and, per epoch, each head's train loss and validation
accuracy. The data settings (voxels, points, augmentation, split) are the checkpoint's own.
Why: the quick profile's multi-task row stays below ResNet14; this tells a weak encoder from a
head that cannot use it.
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from benchmark.train.checkpoints import load_module
from datamodules.datamodule import ScanNetDataModule
from models.sparse import GlobalAvgPool, sparse_input
from models.unet import ClassificationHead


class PooledLinear(nn.Module):
    def __init__(self, width: int, num_classes: int):
        super().__init__()
        self.pool, self.linear = GlobalAvgPool(), nn.Linear(width, num_classes)

    def forward(self, x):
        return self.linear(self.pool(x))


def heads(width: int, num_classes: int) -> dict[str, tuple[nn.Module, float, bool]]:
    """name -> (head, Adam learning rate, trained on augmented scans)."""
    return {
        "paper head, Adam 1e-3": (ClassificationHead(width, num_classes=num_classes), 1e-3, True),
        "paper head, Adam 1e-4": (ClassificationHead(width, num_classes=num_classes), 1e-4, True),
        "paper head, Adam 1e-3, no augmentation": (ClassificationHead(width, num_classes=num_classes), 1e-3, False),
        "paper head at stride 1, Adam 1e-3": (ClassificationHead(width, num_classes=num_classes, stride=1), 1e-3, True),
        "pooling -> linear, Adam 1e-3": (PooledLinear(width, num_classes), 1e-3, True),
    }


def checkpoint_data(checkpoint: str, data_root: str | None = None) -> dict:
    """The datamodule settings a checkpoint was trained with (Lightning stores them), on ``data_root``
    where one is given. For this suite's own checkpoints only, as ``load_module(trusted=True)``:
    the file is unpickled."""
    hp = dict(torch.load(checkpoint, map_location="cpu", weights_only=False, mmap=True)["datamodule_hyper_parameters"])
    hp.pop("_instantiator", None)
    if data_root:
        hp["data_root"] = data_root
    return hp


def run(net: nn.Module, data: dict, epochs: int = 8, seed: int = 0, log=print) -> dict:
    """``net``: a Res16UNet34C; ``data``: ScanNetDataModule arguments (augmentation included).
    Returns {"probe": val accuracy, head name: [val accuracy per epoch]} (fractions)."""
    from sklearn.linear_model import LogisticRegression
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    torch.manual_seed(seed)
    net.eval()
    for p in net.parameters():
        p.requires_grad_(False)
    augmented, plain = (ScanNetDataModule(**{**data, "augment": augment}) for augment in (data.get("augment"), None))
    for dm in (augmented, plain):
        dm.setup("fit")
    width, num_classes = net.encoder.out_dims[-1], net.cls_head.linear.out_features

    def top(batch):
        with torch.no_grad():
            x, _ = sparse_input(batch, net.voxel_size, net.in_channels)
            return net.encoder(x)[-1]

    def pooled(loader):
        X, y = [], []
        for b in loader:
            X.append(GlobalAvgPool()(top(b)).numpy())
            y.append(b.label.numpy())
        return np.concatenate(X), np.concatenate(y)

    val = list(plain.val_dataloader())
    Xt, yt = pooled(plain.train_dataloader())
    Xv, yv = pooled(val)
    probe = make_pipeline(StandardScaler(), LogisticRegression(max_iter=3000, C=0.1)).fit(Xt, yt)
    result: dict = {"probe": float((probe.predict(Xv) == yv).mean())}
    log(f"logistic regression on pooled stride-16 features: val acc {100 * result['probe']:.1f} % "
        f"({len(yt)} train / {len(yv)} val scans)")

    trained = heads(width, num_classes)
    opts = {k: torch.optim.Adam(h.parameters(), lr=lr) for k, (h, lr, _) in trained.items()}
    for k in trained:
        result[k] = []
    for epoch in range(epochs):
        start, loss_sum, seen = time.perf_counter(), dict.fromkeys(trained, 0.0), dict.fromkeys(trained, 0)
        for aug, dm in ((True, augmented), (False, plain)):
            names = [k for k, (_, _, a) in trained.items() if a == aug]
            if not names:
                continue
            loader = dm.train_dataloader()
            loader.sampler.set_epoch(epoch)
            for b in loader:
                z = top(b)
                for k in names:
                    head = trained[k][0].train()
                    loss = F.cross_entropy(head(z), b.label)
                    opts[k].zero_grad()
                    loss.backward()
                    opts[k].step()
                    loss_sum[k] += float(loss.detach()) * b.batch_size
                    seen[k] += b.batch_size
        correct, total = dict.fromkeys(trained, 0), 0
        with torch.no_grad():
            for b in val:
                z, total = top(b), total + b.batch_size
                for k, (head, _, _) in trained.items():
                    correct[k] += int((head.eval()(z).argmax(1) == b.label).sum())
        for k in trained:
            result[k].append(correct[k] / total)
        log(f"epoch {epoch + 1} ({time.perf_counter() - start:.0f} s): " + "; ".join(
            f"{k}: loss {loss_sum[k] / max(seen[k], 1):.2f}, val {100 * correct[k] / total:.1f} %" for k in trained))
    return result


def checkpoint_parser(prog: str, doc: str, example: str, epochs: int | None = None) -> argparse.ArgumentParser:
    """The arguments the multi-task diagnostics take: a checkpoint, its data root, seed, and epochs
    for those that train (``epochs``: its default)."""
    p = argparse.ArgumentParser(prog=prog, description=doc.splitlines()[0])
    p.add_argument("checkpoint", help=f"a multi-task checkpoint (e.g. {example})")
    p.add_argument("--data-root", help="data root (default: the checkpoint's own)")
    if epochs is not None:
        p.add_argument("--epochs", type=int, default=epochs)
    p.add_argument("--seed", type=int, default=0)
    return p


def load(args: argparse.Namespace):
    """(the checkpoint's module, its datamodule settings with ``--data-root`` applied)."""
    return load_module(args.checkpoint, trusted=True), checkpoint_data(args.checkpoint, args.data_root)


def main(argv: list[str] | None = None) -> None:
    a = checkpoint_parser("python -m perf.multitask_heads", __doc__, "runs/table1/<key>-s0/best_seg.ckpt", 8).parse_args(argv)
    module, data = load(a)
    run(module.network, data, a.epochs, a.seed)


if __name__ == "__main__":
    main()

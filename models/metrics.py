"""Scene-type metrics: accuracy and the ScanNet benchmark's mIoU / mean recall, two protocols.

Everything is computed from one 21 x 21 confusion matrix ``cm[target, prediction]`` over class
indices 0..20 (= ScanNet id - 1); targets outside 0..20 (IGNORE = -100: unknown type) are
left out. The matrix is the only state, summed over processes under DDP.

- ``acc``: correct / evaluated scans, over every scan with a known type (any of the 21).
- **official** (the ScanNet benchmark's ``evaluate_scene_type.py``; keys ``miou``, ``mrecall``,
  ``iou/<name>``, ``recall/<name>``): scans whose ground truth is not one of the 13 benchmark
  classes are skipped; a prediction outside the 13 is "unknown", so it is wrong but no false
  positive of any class. Per benchmark class c: IoU = TP / (TP + FP + FN) with FP counted only
  over scans whose ground truth is another benchmark class; recall = TP / (TP + FN). A class
  with an empty denominator is NaN, as in that script (IoU: no ground truth and no prediction;
  recall: no ground truth), and the means skip NaN (NaN only when every class is NaN).
- **authors** (the paper's code; keys ``miou_authors``, ``mrecall_authors``, ``iou_authors/..``,
  ``recall_authors/..``): IoU = TP / (row + column - TP) on the full 21 x 21 matrix, so scans of
  the 8 other types predicted as c are false positives too; recall = TP / row. Means over all 13
  classes, an empty class counting 0 (their code adds machine epsilon to every cell, which
  gives such a class 1/41 and 1/21, i.e. about 0).

Recall is the same number under both protocols wherever it is defined.
"""
from __future__ import annotations

from pathlib import Path

import torch
from torch import Tensor
from torchmetrics import Metric

from datamodules.scannet import BENCHMARK_SCENE_TYPES, NUM_SCENE_TYPES, SHORT_NAMES

BENCHMARK_INDICES: tuple[int, ...] = tuple(i - 1 for i in BENCHMARK_SCENE_TYPES)
_BENCH_NAMES = tuple(SHORT_NAMES[i] for i in BENCHMARK_SCENE_TYPES)


def confusion_matrix(target: Tensor, pred: Tensor, num_classes: int = NUM_SCENE_TYPES) -> Tensor:
    """int64 ``cm[target, pred]``; targets outside 0..num_classes-1 are skipped."""
    target = torch.as_tensor(target).reshape(-1).long()
    pred = torch.as_tensor(pred).reshape(-1).long().to(target.device)
    if target.shape != pred.shape:
        raise ValueError(f"{len(target)} targets but {len(pred)} predictions")
    keep = (target >= 0) & (target < num_classes)
    target, pred = target[keep], pred[keep]
    if ((pred < 0) | (pred >= num_classes)).any():
        raise ValueError(f"predicted class index outside 0..{num_classes - 1}")
    return torch.bincount(target * num_classes + pred, minlength=num_classes**2).view(num_classes, num_classes)


def official_scores(cm: Tensor) -> tuple[Tensor, Tensor]:
    """(IoU, recall) of the 13 benchmark classes under the official protocol, float64, NaN = empty."""
    cm = cm.double()
    bench = torch.tensor(BENCHMARK_INDICES, device=cm.device)
    rows = cm[bench]  # ground truth in the benchmark; every prediction column (others = unknown)
    tp = rows[torch.arange(len(bench)), bench]
    fn = rows.sum(1) - tp
    fp = rows[:, bench].sum(0) - tp
    iou = tp / (tp + fp + fn)  # 0/0 -> NaN
    recall = tp / (tp + fn)
    return iou, recall


def authors_scores(cm: Tensor) -> tuple[Tensor, Tensor]:
    """(IoU, recall) of the 13 benchmark classes on the full matrix, float64, empty = 0."""
    cm = cm.double()
    bench = torch.tensor(BENCHMARK_INDICES, device=cm.device)
    tp = cm.diagonal()[bench]
    row, col = cm.sum(1)[bench], cm.sum(0)[bench]
    iou = torch.nan_to_num(tp / (row + col - tp), nan=0.0)
    recall = torch.nan_to_num(tp / row, nan=0.0)
    return iou, recall


def scene_type_scores(cm: Tensor) -> dict[str, Tensor]:
    """Every metric of the module docstring from one confusion matrix, plus ``confmat`` itself."""
    cm = torch.as_tensor(cm)
    total = cm.sum()
    acc = cm.diagonal().sum().double() / total if total > 0 else torch.tensor(float("nan"), dtype=torch.float64)
    iou, recall = official_scores(cm)
    iou_a, recall_a = authors_scores(cm)
    out: dict[str, Tensor] = {
        "acc": acc, "miou": torch.nanmean(iou), "mrecall": torch.nanmean(recall),
        "miou_authors": iou_a.mean(), "mrecall_authors": recall_a.mean(),
    }
    for j, name in enumerate(_BENCH_NAMES):
        out[f"iou/{name}"], out[f"recall/{name}"] = iou[j], recall[j]
        out[f"iou_authors/{name}"], out[f"recall_authors/{name}"] = iou_a[j], recall_a[j]
    out["confmat"] = cm.clone()
    return out


class SceneTypeMetrics(Metric):
    """Accumulates the confusion matrix; ``compute()`` returns :func:`scene_type_scores`.

    ``update(preds, target)``: ``preds`` are class indices (B,) or scores (B, 21) (argmax is
    taken); ``target`` are class indices (B,), -100 for unknown. Log everything but
    ``confmat`` (a tensor) as scalars.
    """

    is_differentiable = False
    higher_is_better = True
    full_state_update = False

    def __init__(self, num_classes: int = NUM_SCENE_TYPES, **kwargs) -> None:
        super().__init__(**kwargs)
        if num_classes != NUM_SCENE_TYPES:
            raise ValueError(f"scene-type metrics need all {NUM_SCENE_TYPES} classes, got {num_classes}")
        self.num_classes = num_classes
        self.add_state("confmat", default=torch.zeros(num_classes, num_classes, dtype=torch.long),
                       dist_reduce_fx="sum")

    def update(self, preds: Tensor, target: Tensor) -> None:
        if preds.ndim == 2:
            if preds.shape[1] != self.num_classes:
                raise ValueError(f"expected scores for {self.num_classes} classes, got {preds.shape[1]}")
            preds = preds.argmax(1)
        self.confmat += confusion_matrix(target, preds, self.num_classes).to(self.confmat.device)

    def compute(self) -> dict[str, Tensor]:
        return scene_type_scores(self.confmat)


def plot_confusion(cm, path: str | Path, title: str | None = None) -> Path:
    """Write the 21 x 21 confusion matrix as a PNG: rows ground truth, columns prediction.

    Cells are coloured by the fraction of their row (per-class recall on the diagonal) with the
    colour-blind-safe 'cividis' map and labelled with counts; benchmark classes are marked '*'.
    """
    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure  # no pyplot: no global state, no display backend

    cm = np.asarray(torch.as_tensor(cm).cpu(), dtype=np.int64)
    n = cm.shape[0]
    if cm.shape != (n, n):
        raise ValueError(f"confusion matrix must be square, got {cm.shape}")
    rows = cm.sum(1, keepdims=True)
    frac = np.divide(cm, rows, out=np.zeros(cm.shape), where=rows > 0)
    labels = [f"{SHORT_NAMES[i + 1]}{' *' if i in BENCHMARK_INDICES else ''}" for i in range(n)]

    # fixed margins for the longest label: every run writes three of these, and a constrained
    # layout's extra draw doubled the plot's time (most of a smoke run's bookkeeping)
    fig = Figure(figsize=(9.5, 8.5))
    fig.subplots_adjust(left=0.16, right=0.97, bottom=0.17, top=0.95)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    im = ax.imshow(frac, cmap="cividis", vmin=0.0, vmax=1.0)
    fig.colorbar(im, ax=ax, shrink=0.8, pad=0.02, label="fraction of the ground-truth row")
    for i, j in zip(*np.nonzero(cm)):
        ax.text(j, i, str(cm[i, j]), ha="center", va="center", fontsize=7,
                color="black" if frac[i, j] > 0.6 else "white")
    ax.set_xticks(range(n), labels, rotation=90, fontsize=8)
    ax.set_yticks(range(n), labels, fontsize=8)
    ax.set_xlabel("predicted scene type")
    ax.set_ylabel("ground-truth scene type")
    ax.set_title(title or f"scene types, {int(cm.sum())} scans (* = benchmark class)")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return path

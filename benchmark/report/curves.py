"""Learning curves from MLflow's metric histories: does every row converge?

Lightning logs ``epoch`` beside every metric it logs, so each point of ``train/loss`` (once per
epoch) and ``val/acc`` (once per validation) is placed at its epoch through the ``epoch``
history's steps. ``late_gain`` is how much a row still gained at the end: the best validation
accuracy in the last quarter of its epochs minus the best before it (percentage points); a row
that has converged gains about nothing there.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from benchmark import tracking


def history(run_id: str, key: str) -> pd.Series:
    """epoch (1-based) -> the metric's value at the end of that epoch."""
    client = tracking.client()
    epochs = {m.step: m.value for m in client.get_metric_history(run_id, "epoch")}
    points = {}
    for m in client.get_metric_history(run_id, key):
        if m.step in epochs:
            points[int(epochs[m.step]) + 1] = m.value
    return pd.Series(points, dtype=float).sort_index()


def late_gain(val_acc: pd.Series) -> float:
    """Best accuracy (%) in the last quarter of the epochs minus the best before it."""
    if len(val_acc) < 2:
        return np.nan
    last = val_acc.index.max()
    cut = last - max(1, round(last / 4))
    early, late = val_acc[val_acc.index <= cut], val_acc[val_acc.index > cut]
    if early.empty or late.empty:
        return np.nan
    return float(100 * (late.max() - early.max()))


def curves(runs: dict[str, list]) -> dict[str, dict[str, pd.Series]]:
    """row -> {train/loss, val/acc} histories of its first run (trained rows only)."""
    out = {}
    for row, rs in runs.items():
        loss = history(rs[0].info.run_id, "train/loss")
        if loss.empty:  # a baseline: no epochs
            continue
        out[row] = {"train/loss": loss, "val/acc": history(rs[0].info.run_id, "val/acc")}
    return out


def learning_curves_figure(data: dict[str, dict[str, pd.Series]], path: Path, title: str) -> Path:
    from benchmark.report import plots

    fig, (a, b) = plots.plt.subplots(1, 2, figsize=(11, 4.2))
    for i, (row, h) in enumerate(data.items()):
        colour, style = plots.OKABE_ITO[i % 8], "-" if i < 8 else "--"
        a.plot(h["train/loss"].index, h["train/loss"].values, style, color=colour, label=row)
        b.plot(h["val/acc"].index, 100 * h["val/acc"].values, style, marker=".", color=colour, label=row)
    a.set_xlabel("epoch")
    a.set_ylabel("training loss")
    a.set_yscale("log")
    b.set_xlabel("epoch")
    b.set_ylabel("validation accuracy [%]")
    for ax in (a, b):
        ax.grid(alpha=0.3)
    b.legend(fontsize=7, ncol=2)
    fig.suptitle(title)
    return plots.save(fig, path)

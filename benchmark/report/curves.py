"""Learning curves from MLflow's metric histories: does every row converge?

Lightning logs ``epoch`` beside every metric it logs, so each point of ``train/loss`` (once per
epoch) and ``val/acc`` (once per validation) is placed at its epoch through the ``epoch``
history's steps. ``late_gain`` is how much a row still gained at the end: the best validation
accuracy in the last quarter of its epochs minus the best before it (percentage points); a row
that has converged gains about nothing there.
"""
from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pandas as pd

from benchmark.store import tracking


def history(run_id: str, key: str) -> pd.Series:
    """epoch (1-based) -> the metric's value at the end of that epoch."""
    epochs = dict(_metric_history(tracking.tracking_uri(), run_id, "epoch"))
    points = {}
    for step, value in _metric_history(tracking.tracking_uri(), run_id, key):
        if step in epochs:
            points[int(epochs[step]) + 1] = value
    return pd.Series(points, dtype=float).sort_index()


@functools.lru_cache(maxsize=4096)
def _metric_history(uri: str, run_id: str, key: str) -> tuple[tuple[int, float], ...]:
    """(step, value) of a finished run's metric, fetched once per process: Table 1's report reads
    every run's ``epoch`` and ``val/acc`` for the convergence columns and again for the curves."""
    return tuple((m.step, m.value) for m in tracking.client().get_metric_history(run_id, key))


CONVERGED_PP = 1.0  # the suite's convergence rule: a row that still gains more is undertrained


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


def curves(runs: dict[str, list], specs: list | None = None) -> dict[str, list[dict]]:
    """network (the row's Method) -> one entry per trained run: its row, input, seed and
    ``train/loss`` and ``val/acc`` histories (baselines, which have no epochs, are left out)."""
    about = {s.row: s for s in specs or []}
    out: dict[str, list[dict]] = {}
    for row, rs in runs.items():
        spec = about.get(row)
        for r in rs:
            loss = history(r.info.run_id, "train/loss")
            if loss.empty:  # a baseline: no epochs
                continue
            out.setdefault(spec.method if spec else row, []).append({
                "row": row, "input": spec.input if spec else "", "seed": int(r.data.tags.get(tracking.SEED, 0)),
                "train/loss": loss, "val/acc": history(r.info.run_id, "val/acc")})
    return out


def learning_curves_figure(data: dict[str, list[dict]], path: Path, title: str) -> Path:
    """One column per network: validation accuracy above, training loss below, shared axes. The
    input is the colour (one per input across the figure), the seed the line style; one legend."""
    from matplotlib.lines import Line2D
    from matplotlib.ticker import MaxNLocator

    from benchmark.report import plots

    inputs = list(dict.fromkeys(c["input"] for cs in data.values() for c in cs))
    seeds = sorted({c["seed"] for cs in data.values() for c in cs})
    colour = {inp: plots.OKABE_ITO[i % 8] for i, inp in enumerate(inputs)}
    styles = ["-", "--", ":", "-."]
    style = {s: styles[i % len(styles)] for i, s in enumerate(seeds)}
    n = len(data)
    fig, axes = plots.plt.subplots(2, n, figsize=(2.6 * n + 1.2, 5.6), sharex=True, sharey="row", squeeze=False)
    for j, (network, runs) in enumerate(data.items()):
        top, bottom = axes[0, j], axes[1, j]
        for c in runs:
            kw = {"color": colour[c["input"]], "ls": style[c["seed"]], "lw": 1.4}
            top.plot(c["val/acc"].index, 100 * c["val/acc"].values, marker=".", ms=4, **kw)
            bottom.plot(c["train/loss"].index, c["train/loss"].values, **kw)
        top.set_title(network, fontsize=10)
        bottom.set_xlabel("epoch")
        bottom.xaxis.set_major_locator(MaxNLocator(integer=True))
        for ax in (top, bottom):
            ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("validation accuracy [%]")
    axes[1, 0].set_ylabel("training loss")
    axes[1, 0].set_yscale("log")
    handles = [Line2D([], [], color=colour[i], lw=2, label=i or "input") for i in inputs]
    handles += [Line2D([], [], color="0.3", ls=style[s], label=f"seed {s}") for s in seeds]
    fig.legend(handles=handles, loc="upper center", ncol=len(handles), frameon=False, fontsize=9,
               bbox_to_anchor=(0.5, 0.955))
    fig.suptitle(title, y=0.995)
    fig.tight_layout(rect=(0, 0, 1, 0.92))
    return plots.save(fig, path)

"""Figures with matplotlib: labelled axes with units, legends, a colour-blind-safe palette
(Okabe-Ito for lines and bars, cividis for matrices). Every function writes one PNG atomically."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

OKABE_ITO = ["#0072B2", "#E69F00", "#009E73", "#D55E00", "#CC79A7", "#56B4E9", "#F0E442", "#000000"]


def save(fig, path: Path) -> Path:
    from benchmark.store.files import atomic_write

    try:
        return atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=130, bbox_inches="tight"))
    finally:
        plt.close(fig)


def line_plot(series: dict[str, tuple[list, list]], path: Path, xlabel: str, ylabel: str, title: str,
              logx: bool = False, reference: dict[str, tuple[list, list]] | None = None) -> Path:
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for i, (name, (x, y)) in enumerate(series.items()):
        ax.plot(x, y, marker="o", color=OKABE_ITO[i % 8], label=name)
    for i, (name, (x, y)) in enumerate((reference or {}).items()):
        ax.plot(x, y, ls="--", marker=".", color=OKABE_ITO[(i + 4) % 8], alpha=0.7, label=name)
    if logx:
        ax.set_xscale("log", base=2)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save(fig, path)


def grouped_bars(groups: list[str], series: dict[str, list[float]], path: Path, ylabel: str, title: str) -> Path:
    fig, ax = plt.subplots(figsize=(max(6.4, 0.55 * len(groups)), 4.2))
    width = 0.8 / max(1, len(series))
    x = np.arange(len(groups))
    for i, (name, vals) in enumerate(series.items()):
        ax.bar(x + i * width - 0.4 + width / 2, vals, width, label=name, color=OKABE_ITO[i % 8])
    ax.set_xticks(x, groups, rotation=45, ha="right")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    return save(fig, path)


def heatmap(matrix: np.ndarray, rows: list[str], cols: list[str], path: Path, title: str, label: str) -> Path:
    fig, ax = plt.subplots(figsize=(0.5 * len(cols) + 3, 0.35 * len(rows) + 2))
    lim = np.nanmax(np.abs(matrix)) if np.isfinite(matrix).any() else 1.0
    im = ax.imshow(matrix, cmap="PuOr", vmin=-lim, vmax=lim, aspect="auto")  # diverging, colour-blind safe
    ax.set_xticks(range(len(cols)), cols, rotation=60, ha="right", fontsize=8)
    ax.set_yticks(range(len(rows)), rows, fontsize=8)
    ax.set_xlabel("scene type (recall change)")
    ax.set_ylabel("object class removed")
    ax.set_title(title)
    fig.colorbar(im, ax=ax, label=label)
    return save(fig, path)


def top_view(ax, xyz: np.ndarray, rgb: np.ndarray | None, title: str, size: float = 1.0) -> None:
    c = rgb / 255.0 if rgb is not None else OKABE_ITO[0]
    ax.scatter(xyz[:, 0], xyz[:, 1], s=size, c=c, linewidths=0)
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=8)
    ax.set_xlabel("x [m]", fontsize=7)
    ax.set_ylabel("y [m]", fontsize=7)
    ax.tick_params(labelsize=6)


def scene_grid(scenes: list[tuple[np.ndarray, np.ndarray | None, str]], path: Path, title: str, cols: int = 4,
               size: float = 1.0) -> Path:
    rows = max(1, int(np.ceil(len(scenes) / cols)))
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 3.0 * rows), squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for ax, (xyz, rgb, name) in zip(axes.flat, scenes):
        ax.axis("on")
        top_view(ax, xyz, rgb, name, size)
    fig.suptitle(title)
    fig.tight_layout()
    return save(fig, path)


def hard_samples(samples: list[tuple[np.ndarray, np.ndarray, str, np.ndarray, list[str]]], path: Path) -> Path:
    """Each sample: (xyz, rgb, title, class scores (21,), class names) -> scene beside its scores."""
    fig, axes = plt.subplots(len(samples), 2, figsize=(10, 3.2 * len(samples)), squeeze=False)
    for (ax_scene, ax_bar), (xyz, rgb, title, probs, names) in zip(axes, samples):
        top_view(ax_scene, xyz, rgb, title)
        order = np.argsort(probs)[::-1][:8]
        ax_bar.barh(range(len(order))[::-1], probs[order], color=OKABE_ITO[0])
        ax_bar.set_yticks(range(len(order))[::-1], [names[i] for i in order], fontsize=8)
        ax_bar.set_xlabel("class probability")
        ax_bar.set_xlim(0, 1)
    fig.tight_layout()
    return save(fig, path)

"""Optimisers with the fused (single-kernel) update where torch has one for the device.

The default per-parameter Adam update makes several passes over every parameter (sqrt, div,
addcdiv, lerp, ...); on CPU the fused kernel is ~3x faster (21 M parameters: 74 -> 24 ms per
step on one core), and it was up to a third of a ResNet14 training step. Same algorithm and
hyper-parameters; the rounding of the update can differ in the last bits.
"""
from __future__ import annotations

import torch

OPTIMIZERS = {"adam": torch.optim.Adam, "adamw": torch.optim.AdamW, "sgd": torch.optim.SGD}


def make_optimizer(name: str, params, **kwargs) -> torch.optim.Optimizer:
    key = name.lower()
    if key not in OPTIMIZERS:
        raise ValueError(f"unknown optimizer {name!r} ({' or '.join(OPTIMIZERS)})")
    params = list(params)
    try:
        return OPTIMIZERS[key](params, **kwargs, fused=True)
    except (RuntimeError, ValueError, TypeError):  # no fused kernel for this device or dtype
        return OPTIMIZERS[key](params, **kwargs)

"""bfloat16 mixed precision of a model's forward, and the ops that must stay in float32.

``precision: bf16-mixed`` (a model setting, so that a checkpoint carries it into evaluation and
``scenebench classify``) runs the forward under ``torch.autocast``: matmuls and convolutions in
bfloat16, reductions and BatchNorm in float32, weights and optimiser state in float32. On a CPU
it pays only where the CPU multiplies bfloat16 natively (AVX512-BF16 or AMX); elsewhere oneDNN
emulates it, slower than float32, so the forward runs in float32 there and says so once.

Geometry stays in float32: a bfloat16 coordinate of a 5 m room has a resolution of 2-3 cm,
the size of the radii and neighbourhoods the point networks test, so neighbour searches and
farthest-point sampling run with autocast off (:func:`full_precision`).
"""
from __future__ import annotations

import functools
import warnings
from collections.abc import Callable
from contextlib import nullcontext
from typing import TypeVar

import torch

PRECISIONS = ("32", "bf16-mixed")
F = TypeVar("F", bound=Callable)


def check_precision(precision: str) -> str:
    if precision not in PRECISIONS:
        raise ValueError(f"unknown precision {precision!r}; choose from {PRECISIONS}")
    return precision


@functools.cache
def native_bf16(device_type: str) -> bool:
    """Whether this device multiplies bfloat16 in hardware (so that bf16-mixed is faster)."""
    if device_type == "cuda":
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    if device_type == "cpu":
        return bool(torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported())
    return False


def effective_precision(precision: str, device_type: str) -> str:
    """What a forward on ``device_type`` runs at: ``precision``, or 32 where bf16 is emulated."""
    if check_precision(precision) == "bf16-mixed" and not native_bf16(device_type):
        _say_float32(device_type)
        return "32"
    return precision


@functools.cache
def _say_float32(device_type: str) -> None:  # once a process, not once a forward
    warnings.warn(f"precision bf16-mixed: this {device_type} has no native bfloat16, running in float32",
                  stacklevel=3)


def describe(precision: str, device_type: str) -> str:
    """What a run's forward ran at, for its ``precision.effective`` tag: ``bf16-mixed (native
    bfloat16)``, ``32 (float32 fallback: no native bfloat16)`` or ``32``."""
    effective = effective_precision(precision, device_type)
    if effective == "bf16-mixed":
        return "bf16-mixed (native bfloat16)"
    return "32 (float32 fallback: no native bfloat16)" if precision == "bf16-mixed" else "32"


def autocast(precision: str, device_type: str):
    """The context a forward at ``precision`` runs in."""
    if effective_precision(precision, device_type) == "bf16-mixed":
        return torch.autocast(device_type, dtype=torch.bfloat16)
    return nullcontext()


def full_precision(fn: F) -> F:
    """Run ``fn`` with autocast off and its floating-point tensor arguments in float32."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        devices = [d for d in ("cpu", "cuda") if torch.is_autocast_enabled(d)]
        if not devices:
            return fn(*args, **kwargs)

        def up(x):
            return x.float() if torch.is_tensor(x) and x.is_floating_point() and x.dtype != torch.float64 else x

        with torch.autocast(devices[0], enabled=False):
            return fn(*[up(a) for a in args], **{k: up(v) for k, v in kwargs.items()})

    return wrapper  # type: ignore[return-value]

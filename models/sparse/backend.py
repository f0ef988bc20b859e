"""Optional spconv backend for the gather-matmul-scatter step on CUDA.

The pure-PyTorch path is the default and the reference. With
``SCENEBENCH_SPARSE_BACKEND=spconv`` (or ``set_backend("spconv")``), convolutions whose
features live on a CUDA device run spconv's fused gather-GEMM-scatter on *our* kernel maps,
so coordinates, kernel offsets and output sites (MinkowskiEngine's semantics) stay exactly
those of the PyTorch path; only the arithmetic moves. Everything else (maps, pooling, BN)
is unchanged. spconv is not installed on the CPU machines this suite is developed on, so
this path is exercised only where it is.
"""
from __future__ import annotations

import os

import torch
from torch import Tensor

from models.sparse.coords import KernelMap

_BACKENDS = ("torch", "spconv")
_backend = os.environ.get("SCENEBENCH_SPARSE_BACKEND", "torch")


def set_backend(name: str) -> None:
    global _backend
    if name not in _BACKENDS:
        raise ValueError(f"unknown sparse backend {name!r}; choose from {_BACKENDS}")
    if name == "spconv":
        _spconv()  # fail here, not in the middle of a forward
    _backend = name


def get_backend() -> str:
    return _backend


def _spconv():
    try:
        from spconv.constants import ALL_WEIGHT_IS_KRSC, FILTER_HWIO
        from spconv.core import ConvAlgo
        from spconv.pytorch import functional
    except ImportError as e:
        raise ImportError("the spconv backend needs spconv 2.x (pip install spconv-cu12x)") from e
    return functional, ConvAlgo, ALL_WEIGHT_IS_KRSC, FILTER_HWIO


def use_spconv(feats: Tensor) -> bool:
    return _backend == "spconv" and feats.is_cuda


def _pairs(kmap: KernelMap, device) -> tuple[Tensor, Tensor]:
    """spconv's pair format: int32 (2, K, max count) padded with -1, and counts (K,)."""
    if "spconv" not in kmap.cache:
        width = max(max(kmap.counts), 1)
        pairs = torch.full((2, kmap.volume, width), -1, dtype=torch.int32, device=device)
        ins, outs = kmap.pairs()
        for k, n in enumerate(kmap.counts):
            pairs[0, k, :n] = ins[k]
            pairs[1, k, :n] = outs[k]
        kmap.cache["spconv"] = (pairs, torch.tensor(kmap.counts, dtype=torch.int32, device=device))
    return kmap.cache["spconv"]


def spconv_conv(feats: Tensor, weight: Tensor, kmap: KernelMap) -> Tensor:
    functional, algo, krsc, hwio = _spconv()
    # Our weight is (K, C_in, C_out); hand spconv its layout and let autograd map gradients back.
    if krsc:
        filters = weight.permute(2, 0, 1).contiguous()
    elif hwio:
        filters = weight.contiguous()
    else:
        filters = weight.transpose(1, 2).contiguous()
    pairs, counts = _pairs(kmap, feats.device)
    # The regular (not "subm") op: it makes no assumption about the order of the pairs.
    return functional.indice_conv(feats.contiguous(), filters, pairs, counts, kmap.n_out, algo.Native)

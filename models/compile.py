"""``torch.compile`` (inductor) of a backbone, in place, with the eager code as the fallback.

Measured on the 2-core CPU machine (``make bench``, section ``compile``: results/bench/compile): no backbone of the suite
trains faster compiled on CPU. The point networks' own ops already fuse what inductor would
(factorised first layers, a lean max-pool backward, fused edge convolutions) and the sparse nets'
inputs change shape every batch, so the compiled step is slower and its first call costs 16-240 s.
Hence off by default (``model.init_args.compile: false``); on a GPU it may pay, so it is one flag.

``nn.Module.compile`` keeps the parameter names (no ``_orig_mod.`` prefix), so checkpoints of
compiled and eager runs are interchangeable. ``suppress_errors``: a graph that dynamo or inductor
cannot build runs eagerly instead of failing the run.
"""
from __future__ import annotations

from torch import nn


def compile_in_place(module: nn.Module) -> nn.Module:
    import torch._dynamo

    torch._dynamo.config.suppress_errors = True
    module.compile()
    return module

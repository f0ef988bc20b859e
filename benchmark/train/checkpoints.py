"""Checkpoints: writing them atomically, and the one place they are read.

A checkpoint of this suite carries its model and input settings as plain data (``scenebench``
entry, set by the CLI), so it is rebuilt with ``torch.load(weights_only=True)``: no pickled code
from the file runs, and only classes of the ``models`` package are built from its names.
Lightning checkpoints of other origin load through :func:`load_module`, held to
``weights_only=True`` unless the caller vouches for the file.
"""
from __future__ import annotations

import importlib
import os
import pickle
from pathlib import Path

import torch
from lightning.pytorch.plugins.io import TorchCheckpointIO

from benchmark.errors import UsageError
from benchmark.train import timing


def instantiate(spec: dict):
    """An object from a ``class_path`` / ``init_args`` spec; only classes of the models package."""
    module, name = spec["class_path"].rsplit(".", 1)
    if module.split(".")[0] != "models":  # a checkpoint names classes: only our own may be built
        raise UsageError(f"checkpoint names class {spec['class_path']!r} outside the models package")
    cls = getattr(importlib.import_module(module), name)
    args = dict(spec.get("init_args") or {})
    for k, v in args.items():
        if isinstance(v, dict) and "class_path" in v:
            args[k] = instantiate(v)
    return cls(**args)


def load_model(checkpoint: Path):
    if not checkpoint.is_file():
        raise UsageError(f"{checkpoint}: no such checkpoint")
    try:
        ckpt = torch.load(checkpoint, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any unreadable file is the same fault for the user
        raise UsageError(f"{checkpoint}: not a readable checkpoint ({type(e).__name__})") from None
    cfg = ckpt.get("scenebench")
    if not cfg:
        raise UsageError(f"{checkpoint}: not a scenebench checkpoint (no model settings inside)")
    model = instantiate(cfg["model"])
    model.load_state_dict(ckpt["state_dict"])
    return model.eval(), cfg["data"]


class AtomicCheckpointIO(TorchCheckpointIO):
    """Checkpoints are written beside their final name, synced, then renamed over it.

    Lightning's own save stages the file in the system temporary folder and moves it into
    place; where that folder is another file system (a tmpfs /tmp) the move is a copy onto the
    old file, so a kill or a full disk during it destroys the last good checkpoint. Loading
    holds a checkpoint to plain tensors and containers (``weights_only``), as check_checkpoint does.
    """

    def save_checkpoint(self, checkpoint: dict, path, storage_options=None) -> None:
        if storage_options is not None:
            raise TypeError(f"{type(self).__name__} takes no storage_options")
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        try:
            with timing.spent("checkpoint"), open(tmp, "wb") as f:
                torch.save(checkpoint, f)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except BaseException as e:
            tmp.unlink(missing_ok=True)
            if isinstance(e, OSError) and e.filename is None:  # a failed write() names no file
                e.filename = str(path)
            raise

    def load_checkpoint(self, path, *args, weights_only: bool | None = None, **kwargs) -> dict:
        return super().load_checkpoint(path, *args, weights_only=True if weights_only is None else weights_only,
                                       **kwargs)


def check_checkpoint(path: str, model) -> None:
    """A checkpoint of another architecture is a usage error, not a 200-line state-dict diff."""
    if path in ("best", "last", "hpc", "registry"):
        return
    if not Path(path).is_file():
        raise UsageError(f"{path}: no such checkpoint")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)["state_dict"]
    except Exception as e:  # noqa: BLE001 - any unreadable file is the same fault for the user
        raise UsageError(f"{path}: not a readable Lightning checkpoint ({type(e).__name__})") from None
    mine = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    theirs = {k: tuple(v.shape) for k, v in state.items()}
    if mine != theirs:
        differ = sorted(set(mine.items()) ^ set(theirs.items()))
        raise UsageError(f"{path}: checkpoint is for another architecture ({len(differ)} parameters differ, "
                         f"first: {differ[0][0]})")


def _multitask_class():
    from models.multitask import MultiTaskSceneNet

    return MultiTaskSceneNet


def _checkpoint_keys(path: Path) -> set[str]:
    try:
        return set(torch.load(path, map_location="cpu", weights_only=True))
    except Exception:  # noqa: BLE001 - not loadable as plain data: not one of ours
        return set()


def load_module(checkpoint_path: str | Path, model_cls=None, trusted: bool = False,
                            map_location="cpu"):
    """A LightningModule from a checkpoint (``model_cls``, default the multi-task net), loaded with
    ``weights_only=True`` first.

    ``weights_only=True`` refuses anything but tensors and plain containers, which is what a
    checkpoint from an unknown source must be held to. A checkpoint that our own training
    wrote may pickle more than that (hyper-parameters as config objects); ``trusted=True``
    (used for checkpoints found through our own MLflow runs) then retries with
    ``weights_only=False``, which can run arbitrary code from the file.
    """
    path = Path(checkpoint_path)
    if not path.is_file():
        raise UsageError(f"{path}: no such checkpoint")
    if model_cls is None and "scenebench" in _checkpoint_keys(path):
        # Our own checkpoints carry their model settings as plain data (the CLI stores them):
        # rebuilt with weights_only=True, nothing from the file is unpickled as code.
        model, _ = load_model(path)
        return model.to(map_location)
    cls = model_cls or _multitask_class()
    try:
        return cls.load_from_checkpoint(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as e:
        if not trusted:
            raise UsageError(f"{path}: checkpoint holds more than weights ({e}); load it with "
                                "trusted=True only if this suite wrote it") from None
        return cls.load_from_checkpoint(path, map_location=map_location, weights_only=False)



"""Faults injected into a real ``scenebench fit`` process through ``--trainer.callbacks+=...``.

The disk faults intercept Python-level writes (``open(..., 'w')`` file objects and
``os.sendfile``, which ``shutil.copyfile`` uses) into the run folder, whatever code does the
writing: half of the first write reaches the disk, then the process dies (``kill``) or gets
ENOSPC from then on (``full``), as on a real full disk. Writes elsewhere (the temporary
directory, the MLflow store) are left alone, so a checkpoint written to a temporary file on
another file system and then copied into the run folder is caught during that copy.
"""
from __future__ import annotations

import builtins
import errno
import os
import signal
import time
from pathlib import Path

from lightning.pytorch import Callback


def _die() -> None:
    os.kill(os.getpid(), signal.SIGKILL)


class KillMidEpoch(Callback):
    """SIGKILL after training batch ``batch`` of epoch ``epoch``: a death in the middle of an epoch."""

    affects_results = False  # the resumed run, without this callback, is the same run (benchmark/train/lightning_cli.py)

    def __init__(self, epoch: int = 1, batch: int = 1):
        self.epoch, self.batch = epoch, batch

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx: int) -> None:
        if trainer.current_epoch == self.epoch and batch_idx == self.batch:
            _die()


class SlowSteps(Callback):
    """Sleep ``$SCENEBENCH_TEST_STEP_SLEEP`` seconds before each training step (unset: no delay),
    so a test can act while a run trains; an environment variable keeps the run's config, and so
    its identity, the same with and without the delay."""

    affects_results = False

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx: int) -> None:
        time.sleep(float(os.environ.get("SCENEBENCH_TEST_STEP_SLEEP", "0")))


class _DiskFault(Callback):
    mode = "kill"
    affects_results = False

    def __init__(self, epoch: int = 1):
        self.epoch = epoch

    def on_train_epoch_start(self, trainer, pl_module) -> None:
        if trainer.current_epoch == self.epoch:
            install(Path(trainer.default_root_dir).resolve(), self.mode)


class KillMidCheckpointWrite(_DiskFault):
    """From epoch ``epoch`` on, SIGKILL half-way through the first write into the run folder."""

    mode = "kill"


class FullDiskAtCheckpoint(_DiskFault):
    """From epoch ``epoch`` on, the run folder's file system is full (ENOSPC after a partial write)."""

    mode = "full"


def install(folder: Path, fault_mode: str):
    """Patch writes into ``folder``; returns the function that undoes it."""
    folder = str(folder) + os.sep
    state = {"full": False}
    real_open, real_sendfile = builtins.open, os.sendfile

    def inside(path) -> bool:
        try:
            return os.path.abspath(os.fspath(path)).startswith(folder)
        except TypeError:  # an fd
            return False

    def fault(path: str) -> None:
        if fault_mode == "kill":
            _die()
        state["full"] = True
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), path)

    class FaultyFile:
        def __init__(self, f, path):
            self._f, self._path = f, path

        def write(self, data):
            if state["full"]:
                fault(self._path)
            view = memoryview(data).cast("B")
            self._f.write(view[: len(view) // 2])
            self._f.flush()
            fault(self._path)

        def __getattr__(self, name):
            return getattr(self._f, name)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self._f.close()

    def faulty_open(file, mode="r", *args, **kwargs):
        f = real_open(file, mode, *args, **kwargs)
        if any(c in mode for c in "wax+") and inside(file):
            return FaultyFile(f, os.fspath(file))
        return f

    def faulty_sendfile(out_fd, in_fd, offset, count):
        path = os.readlink(f"/proc/self/fd/{out_fd}")
        if not inside(path):
            return real_sendfile(out_fd, in_fd, offset, count)
        if not state["full"]:
            real_sendfile(out_fd, in_fd, offset, max(1, count // 2))
        fault(path)

    def undo() -> None:
        builtins.open, os.sendfile = real_open, real_sendfile

    builtins.open = faulty_open
    os.sendfile = faulty_sendfile
    return undo

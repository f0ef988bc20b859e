"""A callback that SIGKILLs its own training process: a real, unannounced death mid-run."""
import os
import signal

from lightning.pytorch import Callback


class KillAtEpochStart(Callback):
    affects_results = False  # the resumed run, without this callback, is the same run (benchmark/train/lightning_cli.py)

    def __init__(self, epoch: int = 1):
        self.epoch = epoch

    def on_train_epoch_start(self, trainer, pl_module) -> None:
        if trainer.current_epoch == self.epoch:
            os.kill(os.getpid(), signal.SIGKILL)

"""Callbacks on a real Lightning Trainer: a resumed fit's first line names the restored epoch; the last epoch is validated."""
import re

import lightning.pytorch as pl
import torch
from lightning.pytorch.callbacks import ModelCheckpoint
from lightning.pytorch.demos.boring_classes import BoringModel

from benchmark.train.callbacks import ProgressLines, ValidateLastEpoch


def _trainer(run_dir, epochs, *callbacks):
    # validation every second epoch and no sanity check, as the quick profile: last.ckpt is then
    # written at validation end, before the epoch's end hooks, and Lightning runs those hooks again
    # when it resumes
    return pl.Trainer(max_epochs=epochs, check_val_every_n_epoch=2, limit_train_batches=2, limit_val_batches=1,
                      num_sanity_val_steps=0, callbacks=[ModelCheckpoint(dirpath=run_dir, save_last=True), *callbacks],
                      logger=False, enable_progress_bar=False, enable_model_summary=False,
                      default_root_dir=run_dir)


def test_resumed_fit_names_the_restored_epoch_instead_of_timing_it(tmp_path, capsys):
    _trainer(tmp_path, 2, ProgressLines("[t]")).fit(BoringModel())
    first = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("[t]")]
    assert first[0].startswith("[t] epoch 1/2") and first[-1] == "[t] done", first
    _trainer(tmp_path, 3, ProgressLines("[t]")).fit(BoringModel(), ckpt_path=tmp_path / "last.ckpt")
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("[t]")]
    assert lines[0] == "[t] resumed after epoch 2/3", lines
    assert lines[1].startswith("[t] epoch 3/3"), lines
    seconds = [int(s) for s in re.findall(r"\((\d+) s\)", "\n".join(first + lines))]
    assert seconds and max(seconds) < 600, "epoch times, not seconds since 1970"


def test_the_last_epoch_is_validated_and_checkpointed_whatever_the_interval(tmp_path):
    class Model(BoringModel):
        def __init__(self):
            super().__init__()
            self.validated = []

        def on_validation_epoch_end(self):
            self.validated.append(self.current_epoch)

    def fit(epochs, *extra):
        model, run_dir = Model(), tmp_path / f"{epochs}-{len(extra)}"
        _trainer(run_dir, epochs, *extra).fit(model)
        return model.validated, torch.load(run_dir / "last.ckpt", weights_only=False)["epoch"]

    assert fit(3) == ([1], 1), "Lightning alone: epoch 3 neither validated nor in last.ckpt"
    assert fit(3, ValidateLastEpoch()) == ([1, 2], 2)
    assert fit(4, ValidateLastEpoch()) == ([1, 3], 3), "an interval that ends on the last epoch: unchanged"

"""StagedMultiTaskSchedule with a real Trainer and the real U-Net: frozen means frozen, and a run
resumed in the middle of a stage ends exactly where a straight run ends."""
import copy

import lightning as L
import pytest
import torch
from lightning.pytorch import Callback
from lightning.pytorch.callbacks import ModelCheckpoint

from benchmark.train.callbacks import StepSeeder
from datamodules.datamodule import ScanNetDataModule
from models.multitask import MultiTaskSceneNet, StagedMultiTaskSchedule
from models.unet import Res16UNet34C

pytestmark = pytest.mark.slow

STAGES = [
    {"name": "segmentation", "epochs": 1, "alpha": 0.0, "freeze": [],
     "optimizer": {"name": "sgd", "lr": 0.05, "momentum": 0.9}, "scheduler": "poly"},
    {"name": "classifier", "epochs": 2, "alpha": 1.0, "freeze": ["encoder", "decoder", "seg_head"],
     "optimizer": {"name": "adam", "lr": 1e-3}, "scheduler": "none"},
    {"name": "finetune", "epochs": 1, "alpha": 0.5, "freeze": [],
     "optimizer": {"name": "adam", "lr": 1e-5}, "scheduler": "none"},
]


def _setup(root, seed=0):
    torch.manual_seed(seed)
    model = MultiTaskSceneNet(Res16UNet34C(in_channels=3))
    dm = ScanNetDataModule(data_root=str(root), input="voxels", voxel_size=0.25, use_color=True, batch_size=4,
                           augment={"rotation": True}, seed=seed)
    dm.prepared = True
    return model, dm


def _trainer(tmp, *callbacks, max_epochs=4, stages=None, batches=3):
    return L.Trainer(max_epochs=max_epochs, accelerator="cpu", devices=1, logger=False, enable_progress_bar=False,
                     enable_model_summary=False, num_sanity_val_steps=0, deterministic="warn",
                     limit_train_batches=batches, use_distributed_sampler=False, default_root_dir=str(tmp),
                     callbacks=[StagedMultiTaskSchedule(copy.deepcopy(stages or STAGES)), StepSeeder(0), *callbacks])


def _state(module):
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


class Watch(Callback):
    def __init__(self):
        self.seen = {}

    def on_train_epoch_start(self, trainer, pl_module):
        self.seen[("start", trainer.current_epoch)] = (_state(pl_module.network.encoder),
                                                       _state(pl_module.network.cls_head), pl_module.alpha)

    def on_train_epoch_end(self, trainer, pl_module):
        self.seen[("end", trainer.current_epoch)] = (_state(pl_module.network.encoder),
                                                     _state(pl_module.network.cls_head), pl_module.alpha)


def _equal(a, b):
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_stage_two_freezes_encoder_weights_and_batchnorm_statistics(tiny_dataset, tmp_path):
    root, _ = tiny_dataset
    model, dm = _setup(root)
    watch = Watch()
    _trainer(tmp_path, watch).fit(model, datamodule=dm)
    assert [watch.seen[("start", e)][2] for e in range(4)] == [0.0, 1.0, 1.0, 0.5]
    enc_before, head_before, _ = watch.seen[("start", 1)]
    enc_after, head_after, _ = watch.seen[("end", 2)]
    assert any("running_mean" in k for k in enc_before), "BN statistics are part of what must not move"
    assert _equal(enc_before, enc_after), "stage 2: encoder weights and BN statistics unchanged"
    assert not _equal(head_before, head_after), "stage 2: the classification head trains"
    assert not _equal(watch.seen[("start", 0)][0], enc_before), "stage 1 trains the encoder"
    assert not _equal(enc_after, watch.seen[("end", 3)][0]), "stage 3 trains everything again"


class StopAfter(Callback):
    def __init__(self, epoch):
        self.epoch = epoch

    def on_train_epoch_end(self, trainer, pl_module):
        if trainer.current_epoch == self.epoch:
            trainer.should_stop = True


def test_resume_in_the_middle_of_a_stage_equals_a_straight_run(tiny_dataset, tmp_path):
    root, _ = tiny_dataset
    straight, dm = _setup(root)
    _trainer(tmp_path / "a").fit(straight, datamodule=dm)

    first, dm = _setup(root)
    ckpt = ModelCheckpoint(dirpath=tmp_path / "b", save_last=True)
    _trainer(tmp_path / "b", ckpt, StopAfter(1)).fit(first, datamodule=dm)  # stops inside stage 2 (epochs 1-2)
    resumed, dm = _setup(root, seed=0)
    torch.manual_seed(123)  # whatever the process did before, the resumed run must not depend on it
    _trainer(tmp_path / "b").fit(resumed, datamodule=dm, ckpt_path=str(tmp_path / "b" / "last.ckpt"))
    assert resumed.stage_index == 2
    assert _equal(_state(straight), _state(resumed))

"""StagedMultiTaskSchedule with the stages of the packaged configs, a real Trainer and the real U-Net:
each stage's optimiser, learning rate and poly decay step by step, what trains and what is frozen,
and a resume from the checkpoint at a stage boundary (tests/benchmark/train/test_callbacks.py covers the
freeze of stage 2 over whole epochs and a resume in the middle of a stage)."""
import copy
import math
from pathlib import Path

import pytest
import torch
import yaml
from lightning.pytorch import Callback
from lightning.pytorch.callbacks import ModelCheckpoint

from models.multitask import PARTS, StagedMultiTaskSchedule
from tests.models.test_multitask import StopAfter, _setup
from tests.models.test_multitask import _trainer as multitask_trainer

CONFIGS = Path(__file__).resolve().parents[2] / "benchmark" / "configs"
BATCHES = 2  # training batches per epoch (limit_train_batches)


def _config_stages(path: Path) -> list[dict]:
    [cb] = [c for c in yaml.safe_load(path.read_text())["trainer"]["callbacks"]
            if c["class_path"] == "models.multitask.StagedMultiTaskSchedule"]
    return cb["init_args"]["stages"]


def test_packaged_stages_are_the_papers_three_stages_in_every_profile():
    model = _config_stages(CONFIGS / "model" / "multitask_color.yaml")
    profiles = {p.parent.name: _config_stages(p) for p in sorted(CONFIGS.glob("profile/*/multitask.yaml"))}
    assert set(profiles) == {"smoke", "quick"}
    epochs = {"paper": [100, 100, 100], "smoke": [1, 1, 1], "quick": [3, 4, 14]}
    # quick fine-tunes at Adam 1e-3 decayed to zero: 1e-5 (the authors') and 1e-4 barely move the
    # net in its few steps (profile/quick/multitask.yaml has the pilots)
    stage3_lr = {"paper": 0.00001, "smoke": 0.00001, "quick": 0.001}
    stage3_scheduler = {"paper": "none", "smoke": "none", "quick": "poly"}
    # quick batches its classifier stages by 16 (profile/quick/multitask.yaml says why)
    batch = {"paper": [None] * 3, "smoke": [None] * 3, "quick": [None, 16, 16]}
    for name, stages in {"paper": model, **profiles}.items():
        assert [s["epochs"] for s in stages] == epochs[name], name
        assert stages[2]["optimizer"]["lr"] == stage3_lr[name], name
        assert stages[2]["scheduler"] == stage3_scheduler[name], name
        assert [s["scheduler"] for s in stages[:2]] == [s["scheduler"] for s in model[:2]], name
        assert [s.get("batch_size") for s in stages] == batch[name], name
        # otherwise only the epochs differ between profiles: optimisers, loss weights and freezing are the paper's,
        # and so are the first two stages' rates and schedules
        def same(stage):
            return {k: (v if k != "optimizer" else {**v, "lr": None}) for k, v in stage.items()
                    if k not in ("epochs", "batch_size", "scheduler")}

        assert [same(s) for s in stages] == [same(s) for s in model], name
        assert [s["optimizer"]["lr"] for s in stages[:2]] == [s["optimizer"]["lr"] for s in model[:2]], name
        schedule = StagedMultiTaskSchedule(copy.deepcopy(stages))
        assert schedule.total_epochs == sum(epochs[name])
        a, b = epochs[name][0], epochs[name][0] + epochs[name][1]
        assert [schedule.stage_at(e) for e in (0, a - 1, a, b - 1, b, sum(epochs[name]) - 1)] == [0, 0, 1, 1, 2, 2]
    s1, s2, s3 = model
    assert (s1["alpha"], s2["alpha"], s3["alpha"]) == (0.0, 1.0, 0.5)
    # the paper's text (every model at Adam 1e-3); the authors' code: SGD 0.1, momentum 0.9
    assert s1["optimizer"] == {"name": "adam", "lr": 0.001}
    assert s1["scheduler"] == "poly" and s2["scheduler"] == s3["scheduler"] == "none"
    assert s2["optimizer"] == {"name": "adam", "lr": 0.001} and s3["optimizer"] == {"name": "adam", "lr": 0.00001}
    assert s1["freeze"] == s3["freeze"] == [] and s2["freeze"] == ["encoder", "decoder", "seg_head"]


# The smoke profile's stages, stage 1 over two epochs so that its poly decay spans an epoch boundary,
# and with the authors' SGD (the configs' Adam 1e-3 is stage 2's too): every stage its own optimiser.
STAGES = _config_stages(CONFIGS / "profile" / "smoke" / "multitask.yaml")
STAGES[0]["epochs"] = 2
STAGES[0]["optimizer"] = {"name": "sgd", "lr": 0.1, "momentum": 0.9, "weight_decay": 0.0001}
STAGE_OF_EPOCH = [0, 0, 1, 2]
POLY_STEPS = 2 * BATCHES  # stage 1: two epochs of two steps


def _trainer(tmp, *callbacks):
    return multitask_trainer(tmp, *callbacks, max_epochs=1, stages=STAGES, batches=BATCHES)


class Record(Callback):
    """Per training step: the optimiser, its hyper-parameters, what it updates and what gets gradients."""

    def __init__(self):
        self.steps = []

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
        [opt] = trainer.optimizers
        in_opt = {id(p) for g in opt.param_groups for p in g["params"]}
        net = pl_module.network
        self.steps.append({
            "epoch": trainer.current_epoch, "step": trainer.global_step, "stage": pl_module.stage_index,
            "optimizer": type(opt), "group": {k: v for k, v in opt.param_groups[0].items() if k != "params"},
            "schedulers": len(trainer.lr_scheduler_configs), "alpha": pl_module.alpha,
            "in_optimizer": {part: [id(p) in in_opt for p in getattr(net, part).parameters()] for part in PARTS},
            "requires_grad": {part: [p.requires_grad for p in getattr(net, part).parameters()] for part in PARTS},
            "training": {part: getattr(net, part).training for part in PARTS},
            "optimizer_covers_module": in_opt == {id(p) for p in pl_module.parameters() if p.requires_grad}})

    def on_before_optimizer_step(self, trainer, pl_module, optimizer):
        self.steps[-1]["has_grad"] = {part: [p.grad is not None for p in getattr(pl_module.network, part).parameters()]
                                      for part in PARTS}


def _state(module):
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


def _poly_lr(t):
    """The poly decay of models/multitask.py: lr0 (1 - t / steps)^0.9 over the stage's optimiser steps."""
    return STAGES[0]["optimizer"]["lr"] * max(0.0, 1 - t / POLY_STEPS) ** 0.9


@pytest.fixture(scope="module")
def straight(tiny_dataset, tmp_path_factory):
    root, _ = tiny_dataset
    model, dm = _setup(root)
    record = Record()
    trainer = _trainer(tmp_path_factory.mktemp("straight"), record)
    trainer.fit(model, datamodule=dm)
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items() if k.startswith("val/")}
    return model, record.steps, metrics


@pytest.mark.slow
def test_each_stage_has_its_optimiser_learning_rate_and_trainable_parts(straight):
    _, steps, _ = straight
    assert [s["step"] for s in steps] == list(range(4 * BATCHES))
    assert [s["stage"] for s in steps] == [STAGE_OF_EPOCH[s["epoch"]] for s in steps]
    for s in steps:
        stage = STAGES[s["stage"]]
        cfg = stage["optimizer"]
        assert s["optimizer"] is {"sgd": torch.optim.SGD, "adam": torch.optim.Adam}[cfg["name"]], s["step"]
        assert s["alpha"] == stage["alpha"]
        assert s["schedulers"] == (1 if stage["scheduler"] == "poly" else 0)
        assert s["group"]["weight_decay"] == cfg.get("weight_decay", 0)
        if cfg["name"] == "sgd":
            assert s["group"]["momentum"] == cfg["momentum"]
        frozen = set(stage["freeze"])
        for part in PARTS:
            assert all(x == (part not in frozen) for x in s["requires_grad"][part]), (s["step"], part)
            assert all(x == (part not in frozen) for x in s["in_optimizer"][part]), (s["step"], part)
            assert s["training"][part] == (part not in frozen), (s["step"], part)
        assert s["optimizer_covers_module"]
    # the learning rate at each stage's first step is the stage's own
    first = {s["stage"]: s for s in reversed(steps)}
    assert [first[i]["group"]["lr"] for i in range(3)] == pytest.approx([0.1, 1e-3, 1e-5], rel=1e-12)
    assert [first[i]["step"] for i in range(3)] == [0, 2 * BATCHES, 3 * BATCHES]


@pytest.mark.slow
def test_stage_one_decays_by_poly_over_its_own_steps(straight):
    _, steps, _ = straight
    lrs = [s["group"]["lr"] for s in steps if s["stage"] == 0]
    assert len(lrs) == POLY_STEPS
    assert lrs == pytest.approx([_poly_lr(t) for t in range(POLY_STEPS)], rel=1e-9)
    assert lrs[BATCHES] == pytest.approx(0.1 * 0.5 ** 0.9, rel=1e-9), "the decay goes on across the epoch boundary"
    assert lrs[-1] > 0
    for i in (1, 2):  # the Adam stages keep their rate
        assert {s["group"]["lr"] for s in steps if s["stage"] == i} == {STAGES[i]["optimizer"]["lr"]}


@pytest.mark.slow
def test_frozen_parts_get_no_gradients_and_stage_one_none_for_the_classifier(straight):
    _, steps, _ = straight
    for s in steps:
        stage = s["stage"]
        for part in PARTS:
            grads = s["has_grad"][part]
            if stage == 1:
                assert any(grads) == (part == "cls_head"), (s["step"], part)
            elif stage == 0:  # alpha 0: the segmentation loss alone, no gradient reaches the classifier
                assert any(grads) == (part != "cls_head"), (s["step"], part)
            else:
                assert all(grads), (s["step"], part)


@pytest.mark.slow
def test_resume_at_a_stage_boundary_starts_the_next_stage_like_a_straight_run(straight, tiny_dataset, tmp_path):
    root, _ = tiny_dataset
    reference, ref_steps, ref_metrics = straight

    first, dm = _setup(root)
    ckpt = ModelCheckpoint(dirpath=tmp_path, save_last=True)
    _trainer(tmp_path, ckpt, StopAfter(1)).fit(first, datamodule=dm)  # epochs 0-1: all of stage 1
    saved = torch.load(tmp_path / "last.ckpt", map_location="cpu", weights_only=False)
    assert saved["epoch"] == 1 and saved["global_step"] == POLY_STEPS and saved["scenebench_stage"] == 0
    assert "momentum_buffer" in next(iter(saved["optimizer_states"][0]["state"].values())), "stage 1's SGD"

    resumed, dm = _setup(root)
    torch.manual_seed(321)  # whatever ran before in the process must not matter
    record = Record()
    trainer = _trainer(tmp_path, record)
    trainer.fit(resumed, datamodule=dm, ckpt_path=str(tmp_path / "last.ckpt"))
    assert [s["step"] for s in record.steps] == list(range(POLY_STEPS, 4 * BATCHES))
    for got, want in zip(record.steps, ref_steps[POLY_STEPS:], strict=True):
        assert got["optimizer"] is want["optimizer"] and got["group"] == want["group"], got["step"]
        assert got["in_optimizer"] == want["in_optimizer"] and got["training"] == want["training"]
    assert record.steps[0]["optimizer"] is torch.optim.Adam and record.steps[0]["group"]["lr"] == 1e-3
    assert resumed.stage_index == 2
    ref = _state(reference)
    got = _state(resumed)
    assert ref.keys() == got.keys() and all(torch.equal(ref[k], got[k]) for k in ref)
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items() if k.startswith("val/")}
    assert metrics.keys() == ref_metrics.keys() and "val/acc" in metrics and "val/seg_miou" in metrics
    for k, v in ref_metrics.items():
        assert (math.isnan(v) and math.isnan(metrics[k])) or metrics[k] == v, k


class BatchSizes(Callback):
    def __init__(self):
        self.seen = []

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
        self.seen.append((trainer.current_epoch, batch.batch_size))


@pytest.mark.slow
def test_a_stage_can_batch_its_own_way_and_a_resume_keeps_it(tiny_dataset, tmp_path):
    """Stage 2 (two epochs) at batch 2, stages 1 and 3 at the datamodule's 4: stopped after the
    first epoch of stage 2 and resumed, the run batches 4, 2 | 2, 4 epoch by epoch."""
    root, _ = tiny_dataset
    stages = copy.deepcopy(STAGES)
    stages[0]["epochs"], stages[1]["epochs"], stages[1]["batch_size"] = 1, 2, 2
    ckpt = ModelCheckpoint(dirpath=tmp_path, save_last=True)
    first, dm = _setup(root)
    sizes = BatchSizes()
    multitask_trainer(tmp_path, ckpt, sizes, StopAfter(1), stages=stages, batches=BATCHES).fit(first, datamodule=dm)
    assert sizes.seen == [(0, 4), (0, 4), (1, 2), (1, 2)]
    resumed, dm = _setup(root)
    sizes = BatchSizes()
    multitask_trainer(tmp_path, sizes, stages=stages, batches=BATCHES).fit(
        resumed, datamodule=dm, ckpt_path=str(tmp_path / "last.ckpt"))
    assert sizes.seen == [(2, 2), (2, 2), (3, 4), (3, 4)]
    assert dm.hparams.batch_size == 4

"""perf.predicted_histogram: Table 1's predicted class histogram of a checkpoint outside an experiment."""
import lightning as L
import torch

from benchmark.train.baselines import evaluate_baseline
from datamodules.datamodule import ScanNetDataModule
from models.multitask import MultiTaskSceneNet, StagedMultiTaskSchedule
from models.unet import Res16UNet34C
from perf.predicted_histogram import main, predicted_histogram


def test_the_checkpoints_own_data_settings_label_the_scans(tiny_dataset, tmp_path, capsys):
    root, _ = tiny_dataset
    torch.manual_seed(0)
    dm = ScanNetDataModule(data_root=str(root), input="voxels", voxel_size=0.25, use_color=True, batch_size=4)
    stage = {"name": "segmentation", "epochs": 1, "alpha": 0.0, "freeze": [],
             "optimizer": {"name": "adam", "lr": 1e-3}, "scheduler": "none"}
    trainer = L.Trainer(max_epochs=1, limit_train_batches=1, limit_val_batches=0, accelerator="cpu", devices=1,
                        logger=False, enable_checkpointing=False, enable_progress_bar=False,
                        enable_model_summary=False, default_root_dir=tmp_path,
                        callbacks=[StagedMultiTaskSchedule([stage])])
    module = MultiTaskSceneNet(Res16UNet34C(in_channels=3))
    module.scenebench_config = {  # what `scenebench fit` stores: the checkpoint rebuilds its own model
        "model": {"class_path": "models.multitask.MultiTaskSceneNet",
                  "init_args": {"network": {"class_path": "models.unet.Res16UNet34C", "init_args": {"in_channels": 3}}}},
        "data": {"input": "voxels", "voxel_size": 0.25, "use_color": True}}
    trainer.fit(module, dm)
    ckpt = str(tmp_path / "seg.ckpt")
    trainer.save_checkpoint(ckpt)

    result = predicted_histogram(ckpt, seed=0)
    assert result.settings["segmentation_voxel_size"] == 0.25 and result.settings["segmentation_use_color"]
    assert (result.settings["n_train"], result.settings["n_eval"]) == (len(dm.splits["train"]), len(dm.splits["val"]))
    # the same number as the baseline given Table 1's settings by hand
    by_hand = evaluate_baseline("class_histogram_predicted", {"data_root": str(root), "voxel_size": 0.25,
                                                              "batch_size": 4}, 0, checkpoint=ckpt, trusted=True,
                                predict_kwargs={"input": "voxels", "voxel_size": 0.25, "use_color": True})
    assert (result.main.confusion == by_hand.main.confusion).all()
    assert [r[:2] for r in result.main.rows] == [r[:2] for r in by_hand.main.rows]
    assert 0.0 <= result.main.metrics["acc"] == by_hand.main.metrics["acc"] <= 1.0

    main([ckpt])
    assert f"accuracy {100 * result.main.metrics['acc']:.1f} %" in capsys.readouterr().out

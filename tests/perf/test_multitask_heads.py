"""perf.multitask_heads: heads trained side by side on a frozen multi-task encoder."""
import torch

from models.unet import Res16UNet34C
from perf.multitask_heads import checkpoint_data, heads, run


def test_heads_train_on_the_frozen_encoder_and_report_every_epoch(tiny_dataset):
    root, _ = tiny_dataset
    torch.manual_seed(0)
    net = Res16UNet34C(in_channels=3)
    before = {k: v.clone() for k, v in net.encoder.state_dict().items()}
    lines = []
    data = {"data_root": str(root), "input": "voxels", "voxel_size": 0.25, "use_color": True, "batch_size": 4,
            "augment": {"rotation": True}}
    result = run(net, data, epochs=2, log=lines.append)
    assert 0.0 <= result["probe"] <= 1.0
    for name in heads(256, 21):
        assert len(result[name]) == 2 and all(0.0 <= a <= 1.0 for a in result[name])
    assert "logistic regression" in lines[0] and lines[1].startswith("epoch 1") and lines[2].startswith("epoch 2")
    assert all(torch.equal(before[k], v) for k, v in net.encoder.state_dict().items())  # frozen: weights and BN stats


def test_checkpoint_data_is_the_datamodule_settings_without_lightning_bookkeeping(tmp_path):
    path = tmp_path / "m.ckpt"
    torch.save({"datamodule_hyper_parameters": {"data_root": "data/quick", "voxel_size": 0.1,
                                                "_instantiator": "lightning.pytorch.cli.instantiate_module"}}, path)
    assert checkpoint_data(str(path)) == {"data_root": "data/quick", "voxel_size": 0.1}

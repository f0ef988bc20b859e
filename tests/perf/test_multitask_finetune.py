"""perf.multitask_finetune: more end-to-end epochs on a multi-task net, validated every epoch."""
import torch

from models.multitask import MultiTaskSceneNet
from models.unet import Res16UNet34C
from perf.multitask_finetune import run


def test_finetuning_moves_every_part_and_validates_each_epoch(tiny_dataset):
    root, _ = tiny_dataset
    torch.manual_seed(0)
    module = MultiTaskSceneNet(Res16UNet34C(in_channels=3))
    module.eval()  # as benchmark.train.checkpoints.load_module returns it
    before = {k: v.clone() for k, v in module.network.state_dict().items() if v.is_floating_point()}
    lines = []
    data = {"data_root": str(root), "input": "voxels", "voxel_size": 0.25, "use_color": True, "batch_size": 4}
    rows = run(module, data, epochs=2, log=lines.append)
    assert [r["epoch"] for r in rows] == [1, 2] and all(0.0 <= r["acc"] <= 1.0 and 0.0 <= r["seg_miou"] <= 1.0
                                                        for r in rows)
    assert lines[0].startswith("epoch 1") and "seg mIoU" in lines[0]
    after = module.network.state_dict()
    for part in ("encoder.", "decoder.", "seg_head.", "cls_head."):  # stage 3 freezes nothing
        assert any(not torch.equal(before[k], after[k]) for k in before if k.startswith(part)), part
    stats = [k for k in before if k.startswith("encoder.") and k.endswith("running_mean")]
    assert stats and all(not torch.equal(before[k], after[k]) for k in stats)  # BatchNorm trained in train mode

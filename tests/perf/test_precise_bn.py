"""perf.precise_bn: BatchNorm statistics recomputed over training batches, weights untouched."""
import torch

from datamodules.datamodule import ScanNetDataModule
from models.multitask import MultiTaskSceneNet
from models.unet import Res16UNet34C
from perf.precise_bn import recompute_statistics, run


def _module():
    torch.manual_seed(0)
    module = MultiTaskSceneNet(Res16UNet34C(in_channels=3))
    module.eval()  # as benchmark.train.checkpoints.load_module returns it
    return module


def test_only_the_running_statistics_change(tiny_dataset):
    root, _ = tiny_dataset
    module = _module()
    before = {k: v.clone() for k, v in module.network.state_dict().items() if v.is_floating_point()}
    dm = ScanNetDataModule(data_root=str(root), input="voxels", voxel_size=0.25, use_color=True, batch_size=4)
    dm.prepared = True
    dm.setup("fit")
    recompute_statistics(module, dm, batches=1)
    after = module.network.state_dict()
    stats = [k for k in before if k.endswith(("running_mean", "running_var"))]
    assert stats and all(not torch.equal(before[k], after[k]) for k in stats)
    assert all(torch.equal(before[k], after[k]) for k in before if k not in stats), "weights untouched"
    assert not module.training


def test_run_validates_before_and_after(tiny_dataset):
    root, _ = tiny_dataset
    data = {"data_root": str(root), "input": "voxels", "voxel_size": 0.25, "use_color": True, "batch_size": 4}
    before, after = run(_module(), data, batches=1)
    for m in (before, after):
        assert set(m) == {"val/acc", "val/seg_miou"} and all(0.0 <= v <= 1.0 for v in m.values())

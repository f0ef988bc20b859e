"""ScanNetDataModule end to end: batches independent of the worker count, and the evaluation-scene
edits (crop, class removal) checked point by point against the cache files."""
import numpy as np
import pytest
import torch

from tests.datamodules.test_datamodule import _dm


def _assert_same_batch(a, b):
    assert a.scene_id == b.scene_id
    for name in ("xyz", "feats", "offsets", "label", "sem"):
        torch.testing.assert_close(getattr(a, name), getattr(b, name), rtol=0, atol=0, msg=name)
    assert a.voxel_size == b.voxel_size


def _epoch(dm, epoch):
    loader = dm.train_dataloader()
    loader.sampler.set_epoch(epoch)
    return list(loader)


@pytest.mark.parametrize("inp", ["points", "voxels"])
def test_batches_do_not_depend_on_num_workers(tiny_dataset, inp):
    root, _ = tiny_dataset
    kw = {"input": inp, "voxel_size": 0.2, "use_color": True}
    serial, workers = _dm(root, num_workers=0, **kw), _dm(root, num_workers=2, **kw)
    assert workers.train_dataloader().num_workers == 2
    epochs = []
    for epoch in (0, 1):
        a, b = _epoch(serial, epoch), _epoch(workers, epoch)
        assert len(a) == len(b) == len(serial.splits["train"]) // 4
        for x, y in zip(a, b):
            _assert_same_batch(x, y)
        epochs.append(a)
    # the two epochs really differ (other order, other augmentation), so the comparison means something
    assert [x.scene_id for x in epochs[0]] != [x.scene_id for x in epochs[1]]
    a, b = list(serial.val_dataloader()), list(workers.val_dataloader())
    assert sum(x.batch_size for x in a) == len(serial.splits["val"])
    assert [s for x in a for s in x.scene_id] == serial.splits["val"]
    for x, y in zip(a, b, strict=True):
        _assert_same_batch(x, y)
    if inp == "points":
        assert int(a[0].counts.max()) == 256  # no augmentation at evaluation: the whole FPS prefix
    else:
        coords, _ = a[0].sparse()
        assert len(torch.unique(coords, dim=0)) == len(coords)


def _scenes(loader):
    """scene id -> (xyz, feats, sem, label) of every scene of one pass over ``loader``."""
    out = {}
    for batch in loader:
        for j, sid in enumerate(batch.scene_id):
            lo, hi = int(batch.offsets[j]), int(batch.offsets[j + 1])
            out[sid] = (batch.xyz[lo:hi].numpy(), batch.feats[lo:hi].numpy(), batch.sem[lo:hi].numpy(),
                        int(batch.label[j]))
    return out


def _expected(d, keep):
    """Independent of the datamodule: the kept cache points, centred on their own xy box."""
    xyz = d["xyz"][keep].astype(np.float32)
    centre = (xyz[:, :2].min(0) + xyz[:, :2].max(0)) / 2
    xyz[:, :2] -= centre
    return xyz, d["rgb"][keep].astype(np.float32) / 255.0 - 0.5, d["sem"][keep].astype(np.int64)


def _assert_scene(got, want, label):
    xyz, feats, sem, lab = got
    assert len(xyz) == len(want[0])
    np.testing.assert_allclose(xyz, want[0], rtol=0, atol=1e-6)
    np.testing.assert_allclose(feats, want[1], rtol=0, atol=1e-7)
    np.testing.assert_array_equal(sem, want[2])
    assert lab == label


def test_crop_and_class_removal_edit_exactly_the_evaluation_scenes(tiny_dataset):
    from datamodules.prepare import load_cached

    root, types = tiny_dataset
    kw = {"num_points": None, "augment": None, "use_color": True, "batch_size": 4}
    plain = _dm(root, **kw)
    crop = _dm(root, crop_ratio=0.5, **kw)
    floor = 1  # train id of NYU40 "floor": in every scene
    removed = _dm(root, remove_class=floor, **kw)
    cached = {sid: load_cached(root / "cache" / f"{sid}.npz") for sid in types}

    val_crop, val_removed = _scenes(crop.val_dataloader()), _scenes(removed.val_dataloader())
    assert sorted(val_crop) == sorted(val_removed) == sorted(plain.splits["val"])
    for sid in plain.splits["val"]:
        d = cached[sid]
        n = len(d["xyz"])
        lo, hi = d["xyz"][:, :2].min(0), d["xyz"][:, :2].max(0)
        box = (d["xyz"][:, 0] <= lo[0] + 0.5 * (hi[0] - lo[0])) & (d["xyz"][:, 1] <= lo[1] + 0.5 * (hi[1] - lo[1]))
        assert 0 < box.sum() < n / 2  # a real crop: the corner quarter of the floor plan and its walls
        _assert_scene(val_crop[sid], _expected(d, box), types[sid] - 1)
        kept = d["sem"] != floor
        assert 0 < kept.sum() < n
        _assert_scene(val_removed[sid], _expected(d, kept), types[sid] - 1)
        assert floor not in val_removed[sid][2] and len(val_removed[sid][2]) == n - (d["sem"] == floor).sum()
    # the unedited evaluation scenes are every cached point
    for sid, got in _scenes(plain.val_dataloader()).items():
        _assert_scene(got, _expected(cached[sid], slice(None)), types[sid] - 1)

    # training scenes are never edited: same draws as without edits, every cached point
    for epoch in (0, 1):
        reference = _epoch(plain, epoch)
        for dm in (crop, removed):
            for x, y in zip(reference, _epoch(dm, epoch), strict=True):
                _assert_same_batch(x, y)
    train = _scenes(plain.train_dataloader())
    assert len(train) == 4 * (len(plain.splits["train"]) // 4)
    for sid, got in train.items():
        _assert_scene(got, _expected(cached[sid], slice(None)), types[sid] - 1)

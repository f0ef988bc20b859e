import numpy as np
import pytest
import torch

from datamodules.datamodule import DataError, EpochSampler, ScanNetDataModule, crop_corner
from datamodules.preprocess import centre_xy, voxelize_random
from datamodules.splits import shared_space_count

AUG = {"rotation": True, "scale": True, "translation": True, "jitter": True, "dropout": True, "cutout": True}


def _dm(root, **kw):
    args = {"data_root": str(root), "split": "rooms", "num_points": 256, "batch_size": 4, "augment": AUG, "seed": 0}
    args.update(kw)
    dm = ScanNetDataModule(**args)
    dm.setup()
    return dm


def test_rooms_split_has_no_leakage_and_covers_every_scan(tiny_dataset):
    root, types = tiny_dataset
    dm = _dm(root)
    assert shared_space_count(dm.splits["train"], dm.splits["val"]) == 0 == dm.leakage
    assert sorted(dm.splits["train"] + dm.splits["val"]) == sorted(types)


def test_a_test_list_in_the_data_root_or_given_is_the_labelled_test_part(tiny_dataset, tmp_path):
    from datamodules.splits import TEST_LIST

    root, types = tiny_dataset
    assert not _dm(root).labelled_test and _dm(root).splits["test"] == [], "no list: no labelled test"
    held = sorted(types)[-4:]
    listed = tmp_path / "held.txt"
    listed.write_text("\n".join(held) + "\n")
    dm = _dm(root, test_list=str(listed))
    assert dm.labelled_test and dm.splits["test"] == held
    assert not set(held) & set(dm.splits["train"] + dm.splits["val"])
    assert len(dm.test_dataloader().dataset) == 4
    auto = tmp_path / "root"  # `auto`: the data root's own test_scans.txt
    auto.mkdir()
    (auto / "cache").symlink_to(root / "cache")
    (auto / TEST_LIST).write_text("\n".join(held) + "\n")
    assert _dm(auto).splits["test"] == held and _dm(auto, test_list=None).splits["test"] == []
    listed.write_text("scene0999_00\n")
    with pytest.raises(DataError, match=r"held.txt: 1 test scans are not in .* \(first: scene0999_00\)"):
        _dm(root, test_list=str(listed))


def test_point_batches_are_fps_prefixes_and_eval_is_deterministic(tiny_dataset):
    from datamodules.prepare import load_cached

    root, _ = tiny_dataset
    dm = _dm(root)
    batch = next(iter(dm.val_dataloader()))
    assert batch.xyz.shape == (4 * 256, 3) and batch.feats.shape == (4 * 256, 0)
    sid = batch.scene_id[0]
    d = load_cached(root / "cache" / f"{sid}.npz")
    first = d["xyz"][d["fps"][:256]]
    np.testing.assert_allclose(batch.xyz[:256].numpy(), centre_xy(first), atol=1e-6)
    xy = batch.xyz[:256, :2].numpy()
    np.testing.assert_allclose(xy.min(0) + xy.max(0), 0, atol=1e-5)  # centred in xy, z untouched
    np.testing.assert_array_equal(batch.xyz[:256, 2].numpy(), first[:, 2])
    assert batch.label[0] == d["scene_type"] - 1
    again = next(iter(dm.val_dataloader()))
    torch.testing.assert_close(again.xyz, batch.xyz)


def test_train_draws_depend_on_seed_and_epoch_only(tiny_dataset):
    root, _ = tiny_dataset
    a, b = _dm(root), _dm(root, num_workers=0)
    la, lb = a.train_dataloader(), b.train_dataloader()
    for loader, epoch in ((la, 1), (lb, 1)):
        loader.sampler.set_epoch(epoch)
    xa, xb = next(iter(la)), next(iter(lb))
    torch.testing.assert_close(xa.xyz, xb.xyz)
    la.sampler.set_epoch(2)
    assert not torch.equal(next(iter(la)).xyz[:10], xa.xyz[:10])
    # dropout of 12.5 % happened: fewer points than asked, per scene
    assert int(xa.counts.max()) <= 256 - 32


def test_voxel_input_one_point_per_voxel_and_colour_features(tiny_dataset):
    root, _ = tiny_dataset
    dm = _dm(root, input="voxels", voxel_size=0.2, use_color=True, augment=None)
    batch = next(iter(dm.val_dataloader()))
    assert batch.feats.shape[1] == 3 and float(batch.feats.abs().max()) <= 0.5
    coords, _ = batch.sparse()
    assert len(torch.unique(coords, dim=0)) == len(coords)


def test_voxelize_random_picks_one_point_per_voxel():
    rng = np.random.default_rng(0)
    xyz = rng.uniform(0, 1, (5000, 3)).astype(np.float32)
    idx = voxelize_random(xyz, 0.25, rng)
    assert len(idx) == 64
    cells = np.floor(xyz[idx] / 0.25).astype(int)
    assert len(np.unique(cells, axis=0)) == 64


def test_crop_keeps_the_corner_box():
    xyz = np.stack(np.meshgrid(np.linspace(0, 1, 11), np.linspace(0, 1, 11), [0.0, 1.0]), -1).reshape(-1, 3)
    m = crop_corner(xyz, 0.5)
    assert m.sum() == 6 * 6 * 2 and xyz[m, :2].max() <= 0.5


def test_sampler_shards_without_duplicates_or_padding():
    s = EpochSampler(10, shuffle=True, seed=1)
    full = [i for _, i, _ in s]
    assert sorted(full) == list(range(10))


def test_missing_data_root_is_a_clear_error(tmp_path):
    dm = ScanNetDataModule(data_root=str(tmp_path / "nowhere"))
    with pytest.raises(DataError, match="no scans/ folder"):
        dm.prepare_data()
    with pytest.raises(DataError, match="no cache manifest"):
        dm.setup()


@pytest.mark.parametrize("n", [1, 5, 7, 31, 32])
@pytest.mark.parametrize("world", [2, 3])
@pytest.mark.parametrize("shuffle", [True, False])
def test_sampler_gives_every_rank_the_same_count_and_every_scene_once(n, world, shuffle):
    shards = [list(EpochSampler(n, shuffle, seed=3, rank=r, world=world)) for r in range(world)]
    assert len({len(s) for s in shards}) == 1, "unequal shards hang a DDP run"
    assert all(len(s) == len(EpochSampler(n, shuffle, seed=3, rank=r, world=world)) for r, s in enumerate(shards))
    real = sorted(i for s in shards for _, i, pad in s if not pad)
    assert real == list(range(n)), "every scene exactly once apart from the padding"
    pads = [i for s in shards for _, i, pad in s if pad]
    assert len(pads) == -n % world


def test_padding_items_of_an_evaluation_carry_no_labels(tiny_dataset):
    from datamodules.batch import PADDING_ID
    from datamodules.scannet import IGNORE

    root, _ = tiny_dataset
    ds = _dm(root)._dataset("val", False)
    real, pad = ds[(0, 1, False)], ds[(0, 1, True)]
    np.testing.assert_array_equal(real["xyz"], pad["xyz"])
    assert real["label"] != IGNORE and real["scene_id"] == ds.scene_ids[1]
    assert pad["label"] == IGNORE and pad["scene_id"] == PADDING_ID and (pad["sem"] == IGNORE).all()
    train = _dm(root)._dataset("train", True)
    assert train[(0, 1, True)]["scene_id"] == train.scene_ids[1], "padding trains like any other item"

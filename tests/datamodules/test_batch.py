import numpy as np
import torch

from datamodules.batch import collate


def _sample(n, c, label, sid, seed):
    rng = np.random.default_rng(seed)
    return {"xyz": rng.uniform(0, 2, (n, 3)).astype(np.float32), "feats": rng.normal(size=(n, c)).astype(np.float32),
            "sem": rng.integers(0, 20, n), "label": label, "scene_id": sid}


def test_collate_offsets_and_padded_view_with_unequal_counts():
    b = collate([_sample(5, 3, 1, "a", 0), _sample(3, 3, 4, "b", 1)])
    assert b.offsets.tolist() == [0, 5, 8] and b.label.tolist() == [1, 4] and b.scene_id == ["a", "b"]
    xyz, feats, _ = b.padded()
    assert xyz.shape == (2, 5, 3) and feats.shape == (2, 5, 3)
    # the short scene is padded with its own points, cyclically: its max is unchanged
    torch.testing.assert_close(xyz[1, 3:], b.xyz[5:7])
    torch.testing.assert_close(xyz[1].max(0).values, b.xyz[5:].max(0).values)
    assert b.batch_index.tolist() == [0] * 5 + [1] * 3


def test_sparse_view_non_negative_coords_per_scene_and_constant_feature_without_colour():
    s1, s2 = _sample(50, 0, 0, "a", 0), _sample(40, 0, 2, "b", 1)
    s2["xyz"] -= 10.0  # scenes anywhere in space
    b = collate([s1, s2])
    coords, feats = b.sparse(0.5)
    assert coords.dtype == torch.int32 and coords.shape == (90, 4)
    assert coords[:, 1:].min() == 0 and (coords[:50, 0] == 0).all() and (coords[50:, 0] == 1).all()
    for k in (0, 1):
        assert coords[coords[:, 0] == k, 1:].min() == 0
    torch.testing.assert_close(feats, torch.ones(90, 1))
    expected = np.floor(s1["xyz"] / 0.5).astype(int)
    np.testing.assert_array_equal(coords[:50, 1:].numpy(), expected - expected.min(0))

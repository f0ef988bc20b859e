import numpy as np
import pytest

from datamodules.transforms import (
    CornerCutout,
    Jitter,
    RandomDropout,
    RandomRotationZ,
    RandomScale,
    RandomTranslation,
    build_augmentation,
)


@pytest.fixture
def scene():
    rng = np.random.default_rng(0)
    n = 4000
    return {"xyz": rng.uniform(0, 4, (n, 3)).astype(np.float32), "rgb": rng.integers(0, 255, (n, 3)).astype(np.uint8),
            "sem": rng.integers(0, 20, n).astype(np.int64), "scene_type": 3}


def rng(seed=1):
    return np.random.default_rng(seed)


def test_rotation_keeps_z_colour_and_xy_norms(scene):
    out = RandomRotationZ()(scene, rng())
    np.testing.assert_array_equal(out["xyz"][:, 2], scene["xyz"][:, 2])
    np.testing.assert_array_equal(out["rgb"], scene["rgb"])
    np.testing.assert_allclose(np.linalg.norm(out["xyz"][:, :2], axis=1), np.linalg.norm(scene["xyz"][:, :2], axis=1),
                               rtol=1e-5)
    assert not np.allclose(out["xyz"][:, :2], scene["xyz"][:, :2])


def test_scale_is_isotropic_within_range(scene):
    for seed in range(20):
        out = RandomScale(0.8, 1.25)(scene, rng(seed))
        ratio = out["xyz"] / scene["xyz"]
        assert np.allclose(ratio, ratio[0, 0], rtol=1e-5)
        assert 0.8 <= ratio[0, 0] <= 1.25


def test_translation_is_one_shift_bounded(scene):
    out = RandomTranslation(0.2)(scene, rng())
    d = out["xyz"] - scene["xyz"]
    assert np.allclose(d, d[0], atol=1e-5) and np.abs(d[0]).max() <= 0.2


def test_jitter_is_small_and_clipped(scene):
    d = Jitter(0.01, 0.05)(scene, rng())["xyz"] - scene["xyz"]
    assert np.abs(d).max() <= 0.05 + 1e-6
    assert 0.008 < d.std() < 0.012


def test_dropout_removes_exactly_one_eighth_and_keeps_labels_aligned(scene):
    out = RandomDropout(0.125)(scene, rng())
    assert len(out["xyz"]) == len(scene["xyz"]) - 500
    # every kept point is a row of the original, with its own colour and label
    key = {tuple(p): (tuple(c), s) for p, c, s in zip(scene["xyz"], scene["rgb"], scene["sem"])}
    for p, c, s in zip(out["xyz"][:200], out["rgb"][:200], out["sem"][:200]):
        assert key[tuple(p)] == (tuple(c), s)


def test_cutout_empties_one_corner(scene):
    out = CornerCutout(0.2, 0.2)(scene, rng(5))
    xy = out["xyz"][:, :2]
    lo, hi = scene["xyz"][:, :2].min(0), scene["xyz"][:, :2].max(0)
    size = 0.2 * (hi - lo)
    corners = [(cx, cy) for cx in (0, 1) for cy in (0, 1)]
    empty = []
    for cx, cy in corners:
        inx = xy[:, 0] > hi[0] - size[0] if cx else xy[:, 0] < lo[0] + size[0]
        iny = xy[:, 1] > hi[1] - size[1] if cy else xy[:, 1] < lo[1] + size[1]
        empty.append(not (inx & iny).any())
    assert sum(empty) == 1
    assert len(out["xyz"]) < len(scene["xyz"])


def test_build_augmentation_switches_and_rejects_unknown(scene):
    aug = build_augmentation({"rotation": True, "dropout": {"ratio": 0.5}, "scale": False})
    assert [type(t).__name__ for t in aug.transforms] == ["RandomRotationZ", "RandomDropout"]
    assert len(aug(scene, rng())["xyz"]) == 2000
    assert build_augmentation(None).transforms == []
    with pytest.raises(ValueError, match="unknown augmentation"):
        build_augmentation({"flip": True})


def test_same_seed_same_result(scene):
    aug = build_augmentation({"rotation": True, "scale": True, "jitter": True, "dropout": True, "cutout": True})
    a, b = aug(scene, rng(7)), aug(scene, rng(7))
    np.testing.assert_array_equal(a["xyz"], b["xyz"])

"""The embedded synthetic dataset: ScanNet layout, determinism, coverage of types and classes,
re-scans, alignment, atomic writing."""

from __future__ import annotations

import hashlib
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from plyfile import PlyData

import datamodules.synthetic as synth
from datamodules.scannet import (
    IGNORE,
    NUM_SCENE_TYPES,
    NUM_SEMANTIC_CLASSES,
    SCENE_TYPE_IDS,
    nyu40_to_train,
    read_meta,
    read_scan,
    scan_files,
)
from datamodules.synthetic import allocate, generate, make_scan, plan

TINY = 0.02  # scale: a few hundred to a few thousand points per scan


def _digest(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def small_set():
    """The in-memory scans of a default-sized smallest complete set (120 scans)."""
    specs = plan(120, seed=0)
    return specs, [make_scan(s, seed=0, scale=TINY) for s in specs]


# --- allocation and plan ----------------------------------------------------------------------
@pytest.mark.parametrize("n", [120, 300, 1513])
def test_allocation_is_complete_and_imbalanced(n):
    counts = allocate(n)
    assert sum(counts.values()) == n and set(counts) == set(range(1, NUM_SCENE_TYPES + 1))
    assert min(counts.values()) >= 2
    many = [SCENE_TYPE_IDS[t] for t in ("Office", "Bedroom / Hotel", "Bathroom", "Living room / Lounge")]
    few = [SCENE_TYPE_IDS[t] for t in ("Copy/Mail Room", "Laundry Room", "Storage/Basement/Garage")]
    assert min(counts[t] for t in many) > 2 * max(counts[t] for t in few)


def test_small_sets_still_get_scans():
    assert sum(allocate(5).values()) == 5 and sum(allocate(21).values()) == 21
    assert set(allocate(42).values()) >= {2}


def test_plan_groups_scans_into_spaces():
    specs = plan(300, seed=0)
    assert [s.scene_id for s in specs] == sorted({s.scene_id for s in specs})
    assert all(s.scene_id == f"scene{s.space:04d}_{s.rescan:02d}" for s in specs)
    per_space = Counter(s.space for s in specs)
    assert max(per_space.values()) >= 2 and 1.5 < len(specs) / len(per_space) < 2.5
    for t in range(1, NUM_SCENE_TYPES + 1):  # both sides of a room-disjoint split can hold every type
        assert len({s.space for s in specs if s.scene_type == t}) >= 2
    assert all(len({s.scene_type for s in specs if s.space == sp}) == 1 for sp in per_space)
    assert plan(300, seed=0) == specs and plan(300, seed=1) != specs


def test_the_test_rooms_are_another_draw_of_new_spaces(tmp_path):
    """The held-out test: same allocation and space sizes, spaces numbered from 5000 (none shared
    with the training draw), other rooms (its own random streams), listed in test_scans.txt."""
    from datamodules.splits import TEST_LIST, read_list

    train, test = plan(300, seed=0), plan(300, seed=0, first_space=synth.TEST_FIRST_SPACE)
    assert plan(300, seed=0, first_space=0) == train, "the training draw is unchanged"
    assert min(s.space for s in test) == synth.TEST_FIRST_SPACE and not {s.space for s in train} & {s.space for s in test}
    assert Counter(s.scene_type for s in test) == Counter(s.scene_type for s in train), "the same allocation"
    assert [s.scene_type for s in test] != [s.scene_type for s in train], "its own plan stream"
    a, b = make_scan(train[0], scale=TINY), make_scan(test[0], scale=TINY)
    assert a.room != b.room
    ids = synth.generate_test(tmp_path, 30, scale=TINY)
    assert read_list(tmp_path / TEST_LIST) == ids and all(i >= "scene5000" for i in ids)
    assert sorted(p.name for p in (tmp_path / "scans").iterdir()) == ids
    with pytest.raises(ValueError, match="4-digit"):
        plan(12_000, seed=0, first_space=synth.TEST_FIRST_SPACE)


# --- contents --------------------------------------------------------------------------------
def test_every_scene_type_and_semantic_class_occurs(small_set):
    specs, scans = small_set
    types = Counter(s.scene_type for s in specs)
    assert set(types) == set(range(1, NUM_SCENE_TYPES + 1)) and min(types.values()) >= 2
    sem = np.concatenate([m.scan.sem for m in scans])
    assert set(np.unique(sem)) == set(range(NUM_SEMANTIC_CLASSES)) | {IGNORE}
    labels = np.concatenate([m.labels_nyu40 for m in scans])
    assert 0 in labels and 40 in labels  # unannotated and otherprop: both ignored
    assert 0.02 < np.mean(sem == IGNORE) < 0.3


def test_scene_types_have_their_own_size_and_objects(small_set):
    specs, scans = small_set
    by_type: dict[int, list] = {}
    for s, m in zip(specs, scans):
        by_type.setdefault(s.scene_type, []).append(m)

    def area(t):
        return np.median([m.room[0] * m.room[1] for m in by_type[SCENE_TYPE_IDS[t]]])

    def share(t, cls):  # fraction of the type's scans with that class
        return np.mean([np.any(m.scan.sem == cls) for m in by_type[SCENE_TYPE_IDS[t]]])

    assert area("Bathroom") < area("Bedroom / Hotel") < area("Bookstore / Library")
    assert area("Closet") < area("Office") < area("Lobby")
    hall = by_type[SCENE_TYPE_IDS["Hallway"]]
    assert all(min(m.room[:2]) <= 2.4 or m.floor_area < 0.8 * m.room[0] * m.room[1] for m in hall)  # or L
    assert share("Bathroom", 16) > 0.7 and share("Bedroom / Hotel", 3) > 0.7  # toilet, bed
    assert share("Bookstore / Library", 9) == 1.0  # bookshelf
    # no marker object decides the type: beds, sinks and tables occur in several types
    for cls, n_types in ((3, 2), (17, 3), (6, 6), (4, 10)):
        assert sum(share(t, cls) > 0 for t in SCENE_TYPE_IDS) >= n_types


def test_point_counts_follow_scale():
    spec = plan(120, seed=0)[7]
    full = [len(make_scan(s, seed=0, scale=1.0).scan.xyz) for s in plan(120, seed=0)[:6]]
    assert 15_000 < np.mean(full) < 150_000 and max(full) <= 160_000
    small = len(make_scan(spec, seed=0, scale=0.05).scan.xyz)
    large = len(make_scan(spec, seed=0, scale=0.1).scan.xyz)
    assert 1.8 < large / small < 2.2  # the same scan, twice as dense


def test_rescans_share_the_space_but_differ_as_visits():
    specs = plan(120, seed=0)
    space = next(sp for sp, k in Counter(s.space for s in specs).items() if k >= 2)
    a, b = [make_scan(s, seed=0, scale=TINY) for s in specs if s.space == space][:2]
    assert a.room == b.room and a.scan.scene_type == b.scan.scene_type
    assert a.meta["axisAlignment"] != b.meta["axisAlignment"]  # another pose
    assert len(a.scan.xyz) != len(b.scan.xyz)  # another coverage
    # the same furniture: similar class make-up, in the same place
    ha = np.bincount(a.scan.sem[a.scan.sem >= 0], minlength=20) / np.sum(a.scan.sem >= 0)
    hb = np.bincount(b.scan.sem[b.scan.sem >= 0], minlength=20) / np.sum(b.scan.sem >= 0)
    assert np.abs(ha - hb).sum() < 0.5


# --- on disk -------------------------------------------------------------------------------------
def test_round_trip_through_the_reader(tmp_path):
    ids = generate(tmp_path, 4, seed=3, scale=TINY)
    root = tmp_path / "scans"
    assert sorted(p.name for p in root.iterdir()) == ids
    for spec in plan(4, seed=3):
        made = make_scan(spec, seed=3, scale=TINY)
        scan = read_scan(root / spec.scene_id)
        assert scan.scene_id == spec.scene_id and scan.scene_type == spec.scene_type
        np.testing.assert_array_equal(scan.rgb, made.scan.rgb)
        np.testing.assert_array_equal(scan.sem, nyu40_to_train(made.labels_nyu40))
        np.testing.assert_allclose(scan.xyz, made.aligned, atol=1e-4)  # axisAlignment undoes the pose
        files = scan_files(root / spec.scene_id)
        labels = PlyData.read(str(files["labels"]))["vertex"]["label"]
        np.testing.assert_array_equal(labels, made.labels_nyu40)
        meta = read_meta(files["txt"])
        assert meta["sceneType"] == made.meta["sceneType"] and len(meta["axisAlignment"].split()) == 16


def test_same_seed_same_bytes_whatever_the_workers(tmp_path):
    generate(tmp_path / "a", 6, seed=5, scale=TINY, workers=1)
    generate(tmp_path / "b", 6, seed=5, scale=TINY, workers=2)
    generate(tmp_path / "c", 6, seed=6, scale=TINY, workers=1)
    a, b, c = (_digest(tmp_path / k) for k in "abc")
    assert a == b
    assert a.keys() == c.keys() and all(a[k] != c[k] for k in a)


def _bbox_area(xy: np.ndarray, theta: float) -> float:
    c, s = np.cos(theta), np.sin(theta)
    r = xy @ np.array([[c, -s], [s, c]])
    lo, hi = np.percentile(r, [0.5, 99.5], axis=0)
    return float(np.prod(hi - lo))


def test_axis_alignment_puts_the_floor_at_zero_and_the_walls_on_the_axes(tmp_path):
    specs = [s for s in plan(120, seed=0) if s.scene_type != SCENE_TYPE_IDS["Misc."]][:12:2]
    for spec in specs:
        made = make_scan(spec, seed=0, scale=0.05)
        synth.write(spec, tmp_path, seed=0, scale=0.05)
        scan = read_scan(tmp_path / spec.scene_id)
        floor = scan.xyz[scan.sem == 1]
        assert abs(np.median(floor[:, 2])) < 0.01 and np.percentile(floor[:, 2], 1) > -0.05
        walls = scan.xyz[scan.sem == 0, :2]
        lo, hi = np.percentile(walls, [1, 99], axis=0)
        w, d, _ = made.room
        assert np.all(lo > -0.05) and np.all(hi < np.array([w, d]) + 0.05)
        aligned = _bbox_area(scan.xyz[:, :2], 0.0)
        assert all(aligned <= _bbox_area(scan.xyz[:, :2], np.radians(a)) * 1.01 for a in range(3, 90, 3))
        pose = np.linalg.inv(np.array([float(v) for v in made.meta["axisAlignment"].split()]).reshape(4, 4))
        yaw = np.arctan2(pose[1, 0], pose[0, 0])  # the raw frame is the aligned one turned by yaw
        raw = made.scan.xyz[:, :2].astype(np.float64)
        assert _bbox_area(raw, yaw) == pytest.approx(aligned, rel=1e-3)


def test_a_killed_write_leaves_no_complete_looking_folder(tmp_path, monkeypatch):
    def dies(scan_dir, *args, **kwargs):
        Path(scan_dir).mkdir(parents=True)
        (Path(scan_dir) / f"{Path(scan_dir).name}_vh_clean_2.ply").write_bytes(b"ply\n")
        raise KeyboardInterrupt

    monkeypatch.setattr(synth, "write_scan", dies)
    with pytest.raises(KeyboardInterrupt):
        generate(tmp_path, 2, scale=TINY)
    assert not list((tmp_path / "scans").glob("scene*"))
    monkeypatch.undo()
    ids = generate(tmp_path, 2, scale=TINY)  # a rerun clears the debris and completes
    assert sorted(p.name for p in (tmp_path / "scans").iterdir()) == ids


def test_bad_arguments_are_refused(tmp_path):
    with pytest.raises(ValueError):
        generate(tmp_path, 0)
    with pytest.raises(ValueError):
        generate(tmp_path, 3, scale=0)

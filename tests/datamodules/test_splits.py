import pytest

from datamodules.splits import (
    SplitError,
    make_split,
    read_list,
    rooms_split,
    shared_space_count,
    shipped_list,
    space_id,
)


def test_shipped_lists_have_the_published_sizes():
    assert [len(shipped_list("official", p)) for p in ("train", "val", "test")] == [1201, 312, 100]
    assert [len(shipped_list("paper", p)) for p in ("train", "val", "test")] == [1013, 500, 100]


def test_paper_split_leaks_350_of_500_and_official_none():
    assert shared_space_count(shipped_list("paper", "train"), shipped_list("paper", "val")) == 350
    assert shared_space_count(shipped_list("official", "train"), shipped_list("official", "val")) == 0


def _fake_scannet():
    """Every official train+val scan with a scene type derived from its space id."""
    ids = shipped_list("official", "train") + shipped_list("official", "val")
    return {s: 1 + int(space_id(s)[5:]) % 21 for s in ids}


def test_rooms_split_keeps_spaces_together_and_is_stratified():
    avail = _fake_scannet()
    sp = rooms_split(avail, val_fraction=0.3, seed=3)
    assert shared_space_count(sp["train"], sp["val"]) == 0
    assert sorted(sp["train"] + sp["val"]) == sorted(avail)
    for t in range(1, 22):
        n_val = sum(avail[s] == t for s in sp["val"])
        n_all = sum(v == t for v in avail.values())
        assert 0 < n_val < n_all
    assert rooms_split(avail, seed=3) == sp
    assert rooms_split(avail, seed=4) != sp


def test_paper_split_on_rooms_of_the_paper_reports_leakage():
    avail = _fake_scannet()
    sp = make_split("paper", avail)
    assert (len(sp["train"]), len(sp["val"])) == (1013, 500)
    assert shared_space_count(sp["train"], sp["val"]) == 350


def test_listed_scan_that_is_missing_is_an_error():
    avail = _fake_scannet()
    avail.pop("scene0000_00")
    with pytest.raises(SplitError, match="not in the data"):
        make_split("official", avail)


def test_split_list_cannot_escape_the_data_root(tmp_path):
    bad = tmp_path / "list.txt"
    bad.write_text("scene0000_00\n../../etc/passwd\n")
    with pytest.raises(SplitError, match="invalid scene id"):
        read_list(bad)


def test_a_labelled_test_list_is_held_out_of_every_split():
    avail = _fake_scannet()
    test = sorted(avail)[:40]
    for split in ("rooms", "scans"):
        sp = make_split(split, avail, test_ids=test)
        assert sp["test"] == test and not set(test) & set(sp["train"] + sp["val"])
        assert sorted(sp["train"] + sp["val"] + sp["test"]) == sorted(avail)
    rest = {k: v for k, v in avail.items() if k not in test}
    assert make_split("rooms", avail, test_ids=test)["val"] == make_split("rooms", rest)["val"]
    with pytest.raises(SplitError, match="test list are in its train or val"):  # a list split must not name them
        make_split("official", avail, test_ids=test)


def test_unknown_split_name():
    with pytest.raises(SplitError, match="unknown split"):
        make_split("nope", {})


def test_scans_split_has_the_rooms_split_sizes_and_leaks_rescans():
    from collections import Counter

    from datamodules.splits import rooms_split, scans_split, shared_space_count

    types = {f"scene{s:04d}_{r:02d}": (2, 3, 13, 18)[s % 4] for s in range(40) for r in range(3)}
    types.update({f"scene{900 + s:04d}_00": 0 for s in range(3)})
    rooms, scans = rooms_split(types, seed=1), scans_split(types, seed=1)
    assert Counter(types[s] for s in rooms["val"]) == Counter(types[s] for s in scans["val"])
    assert sorted(scans["train"] + scans["val"]) == sorted(rooms["train"] + rooms["val"])
    assert scans["test"] == rooms["test"] and not set(scans["train"]) & set(scans["val"])
    assert shared_space_count(rooms["train"], rooms["val"]) == 0
    assert shared_space_count(scans["train"], scans["val"]) > len(scans["val"]) // 2, "re-scans of train rooms"
    assert scans_split(types, seed=1) == scans, "seeded"

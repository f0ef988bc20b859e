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


def test_unknown_split_name():
    with pytest.raises(SplitError, match="unknown split"):
        make_split("nope", {})

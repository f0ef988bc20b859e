"""Train / val / test splits: the official ScanNet v2 lists, the paper's lists, ``rooms`` and ``scans``.

``paper`` re-splits official train+val *by scan*, so 350 of its 500 val scans are re-scans of a
space that is also in train (docs/facts.md section 6). ``rooms`` is our leakage-free split: all
scans of one space (``sceneXXXX`` of ``sceneXXXX_YY``) land on one side, stratified by scene
type, seeded, for any dataset root. ``scans`` is the paper's protocol for any dataset root: the
same scans and the same number of val scans per type as ``rooms``, drawn by scan, so re-scans of
training rooms land in val (the leakage structure of ``paper``); Table 1 on both says how much
that leakage inflates each row.

A *labelled test list* (``test_scans.txt`` in the data root, or ``data.test_list``) holds scans out
of every split: they are neither trained nor validated on, and form the test part, whose labels
are then known (the embedded data writes one of new rooms; on real ScanNet it is the user's).
Without one, the test part is the unlabelled scans (ScanNet's benchmark test set).
"""
from __future__ import annotations

import re
from collections import defaultdict
from importlib.resources import files
from pathlib import Path

import numpy as np

SPLIT_NAMES = ("official", "paper", "rooms", "scans")
_LIST_FILES = {"official": "scannetv2_{}.txt", "paper": "paper_{}.txt"}
TEST_LIST = "test_scans.txt"  # in a data root: its labelled test list
_SCENE_ID = re.compile(r"^scene\d{4}_\d{2}$")


class SplitError(ValueError):
    pass


def space_id(scene_id: str) -> str:
    """``scene0042_01`` -> ``scene0042``: the room; its ``_01`` suffix is one re-scan."""
    return scene_id.rsplit("_", 1)[0]


def root_test_list(root: Path | str) -> Path | None:
    """A data root's own labelled test list (``TEST_LIST`` in it), if it has one."""
    path = Path(root) / TEST_LIST
    return path if path.is_file() else None


def check_scene_id(scene_id: str, source: str) -> str:
    # A split list is data from outside: an id like "../../etc" must never become a path.
    if not _SCENE_ID.match(scene_id):
        raise SplitError(f"{source}: invalid scene id {scene_id!r} (expected sceneXXXX_YY)")
    return scene_id


def read_list(path: Path | str) -> list[str]:
    path = Path(path)
    try:
        lines = path.read_text().split()
    except OSError as e:
        raise SplitError(f"{path}: cannot read split list ({e.strerror or e})") from None
    return [check_scene_id(s, str(path)) for s in lines]


def shipped_list(split: str, part: str) -> list[str]:
    name = _LIST_FILES[split].format(part)
    res = files("datamodules") / "splits" / name
    return [check_scene_id(s, name) for s in res.read_text().split()]


def rooms_split(scene_types: dict[str, int], val_fraction: float = 0.3, seed: int = 0,
                test_ids: list[str] | None = None) -> dict[str, list[str]]:
    """Room-disjoint split of labelled scans, stratified by scene type.

    Each space is assigned the scene type of its first scan; within each type, spaces are
    shuffled with ``seed`` and the first ``round(val_fraction * n)`` (at least one when a type
    has two or more spaces) go to val. Scans with scene type 0 (unknown) form the test part.
    """
    spaces: dict[str, list[str]] = defaultdict(list)
    for sid in sorted(scene_types):
        spaces[space_id(sid)].append(sid)
    by_type: dict[int, list[str]] = defaultdict(list)
    unlabelled: list[str] = []
    for sp, scans in sorted(spaces.items()):
        t = scene_types[scans[0]]
        (by_type[t] if t else unlabelled).append(sp)
    rng = np.random.default_rng(seed)
    train, val = [], []
    for t in sorted(by_type):
        sps = list(by_type[t])
        rng.shuffle(sps)
        n_val = round(val_fraction * len(sps))
        if len(sps) >= 2:
            n_val = min(max(n_val, 1), len(sps) - 1)
        for i, sp in enumerate(sps):
            (val if i < n_val else train).extend(spaces[sp])
    test = sorted(test_ids) if test_ids is not None else sorted(s for sp in unlabelled for s in spaces[sp])
    return {"train": sorted(train), "val": sorted(val), "test": test}


def scans_split(scene_types: dict[str, int], val_fraction: float = 0.3, seed: int = 0) -> dict[str, list[str]]:
    """By-scan split with the val size per scene type of :func:`rooms_split` (same seed and
    fraction): within each type the labelled scans are shuffled and that many go to val, whatever
    room they belong to. Scans of unknown type form the test part, as there."""
    rooms = rooms_split(scene_types, val_fraction=val_fraction, seed=seed)
    want: dict[int, int] = defaultdict(int)
    for sid in rooms["val"]:
        want[scene_types[sid]] += 1
    by_type: dict[int, list[str]] = defaultdict(list)
    for sid in sorted(scene_types):
        if scene_types[sid]:
            by_type[scene_types[sid]].append(sid)
    rng = np.random.default_rng([seed, 1])
    train, val = [], []
    for t in sorted(by_type):
        scans = list(by_type[t])
        rng.shuffle(scans)
        val += scans[: want[t]]
        train += scans[want[t]:]
    return {"train": sorted(train), "val": sorted(val), "test": rooms["test"]}


def make_split(split: str, available: dict[str, int], seed: int = 0, val_fraction: float = 0.3,
               strict: bool = True, test_ids: list[str] | None = None) -> dict[str, list[str]]:
    """Scene ids per part. ``available`` maps every scene id present in the cache to its type.

    For the list-based splits, ids that are listed but not available raise (``strict``) so a
    missing scan is never silently skipped. ``test_ids``: a labelled test list, held out of train
    and val (the rest is split as without it) and the test part.
    """
    if test_ids is not None:
        held = set(test_ids)
        drawn = split in ("rooms", "scans")  # a drawn split is drawn from the rest; a list must not name them
        out = make_split(split, {k: v for k, v in available.items() if k not in held} if drawn else available,
                         seed, val_fraction, strict)
        overlap = [s for s in out["train"] + out["val"] if s in held]
        if overlap:
            raise SplitError(f"split {split}: {len(overlap)} scans of the test list are in its train or val "
                             f"list (first: {overlap[0]})")
        return {**out, "test": sorted(held)}
    if split == "rooms":
        return rooms_split(available, val_fraction=val_fraction, seed=seed)
    if split == "scans":
        return scans_split(available, val_fraction=val_fraction, seed=seed)
    if split not in _LIST_FILES:
        raise SplitError(f"unknown split {split!r}; choose one of {', '.join(SPLIT_NAMES)}")
    out = {}
    for part in ("train", "val", "test"):
        ids = shipped_list(split, part)
        missing = [s for s in ids if s not in available]
        if missing and strict and part != "test":
            raise SplitError(f"split {split}/{part}: {len(missing)} listed scans are not in the data "
                             f"(first: {missing[0]})")
        out[part] = [s for s in ids if s in available]
    return out


def shared_space_count(train: list[str], val: list[str]) -> int:
    """How many val scans are re-scans of a space that also occurs in train (leakage)."""
    train_spaces = {space_id(s) for s in train}
    return sum(space_id(s) in train_spaces for s in val)

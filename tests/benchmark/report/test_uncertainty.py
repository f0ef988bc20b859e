"""Seed-aware intervals (benchmark/report/uncertainty.py), checked by simulation: rows with a known
true difference, seed noise and scan noise; the 95 % interval must cover the truth in 93-97 % of
the simulated experiments, where the scans-only interval of the old findings visibly under-covers
once the seeds dominate. The draws are seeded: the coverages below are the same on every run."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from benchmark.report.uncertainty import interval, scans_only

EXPERIMENTS = 2000  # a coverage of 0.95 is then measured to about +-0.5 pp (one standard error)


def _runs(rng, accuracy: float, seeds: int, scans: np.ndarray, sd_seed: float, shift=None) -> np.ndarray:
    """One row's per-scan correctness (scans x seeds): each seed's model is ``accuracy`` plus its
    own seed effect; a scan's difficulty (``scans``) is shared by every row and seed. As arrays
    (the thousands of simulated experiments); the reports pass frames indexed by scene id."""
    effects = rng.normal(0, sd_seed, seeds) if shift is None else np.asarray(shift)
    p = np.clip(accuracy + effects[None, :] + scans[:, None], 0, 1)
    return (rng.uniform(size=p.shape) < p).astype(float)


def _coverage(make, stat, truth: float, **kw) -> tuple[float, float]:
    rng = np.random.default_rng(2026)
    hit = hit_scans = 0
    for _ in range(EXPERIMENTS):
        columns, groups = make(rng)
        iv = interval(columns, stat, groups, **kw)
        hit += iv.low <= truth <= iv.high
        old = scans_only(columns, stat)
        hit_scans += old.low <= truth <= old.high
    return hit / EXPERIMENTS, hit_scans / EXPERIMENTS


def test_two_seeds_a_row_cover_a_true_difference_where_scans_only_do_not():
    """Two rows 3 pp apart, two seeds each (the quick profile), 1500 test scans: the seed noise
    (2.5 pp a seed) dominates the scans' part."""
    def make(rng):
        scans = rng.uniform(-0.15, 0.15, 1500)
        return {"a": _runs(rng, 0.72, 2, scans, 0.025), "b": _runs(rng, 0.69, 2, scans, 0.025)}, None

    seed_aware, scans = _coverage(make, lambda a: a["a"] - a["b"], 3.0)
    assert 0.93 <= seed_aware <= 0.97, seed_aware
    assert scans < 0.8, f"the scans-only interval covers {scans}: it ignores the seeds"


def test_the_coverage_holds_when_the_scans_dominate_and_for_a_maximum():
    """400 scans and little seed noise; a C1-like claim: one row against the best of three others
    (the truth: 2 pp over the best)."""
    def make(rng):
        scans = rng.uniform(-0.15, 0.15, 400)
        rows = {"top": 0.74, "x": 0.72, "y": 0.65, "z": 0.60}
        return {r: _runs(rng, acc, 2, scans, 0.005) for r, acc in rows.items()}, None

    seed_aware, _ = _coverage(make, lambda a: a["top"] - max(a["x"], a["y"], a["z"]), 2.0)
    assert 0.93 <= seed_aware <= 0.97, seed_aware


def test_evaluations_of_the_same_checkpoints_share_their_seed_effects():
    """A crop-like study: each seed's model scored on complete and on cropped scans (one group);
    the difference between the two conditions has far less seed noise than either accuracy."""
    def make(rng):
        scans = rng.uniform(-0.15, 0.15, 800)
        columns, groups = {}, {}
        for model, acc in (("m1", 0.72), ("m2", 0.66)):
            effects = rng.normal(0, 0.04, 2)
            columns[f"{model}@1.0"] = _runs(rng, acc, 2, scans, 0, shift=effects)
            columns[f"{model}@0.5"] = _runs(rng, acc - 0.2, 2, scans, 0, shift=effects)
            groups[f"{model}@1.0"] = groups[f"{model}@0.5"] = model
        return columns, groups

    def loss(a):
        return np.mean([a[f"{m}@1.0"] - a[f"{m}@0.5"] for m in ("m1", "m2")])

    seed_aware, _ = _coverage(make, loss, 20.0)
    assert 0.93 <= seed_aware <= 0.97, seed_aware


def test_one_seed_rows_borrow_the_seed_variance_of_another_protocol_or_say_they_cannot():
    rng = np.random.default_rng(0)
    scans = rng.uniform(-0.15, 0.15, 600)
    two = {"a": _runs(rng, 0.72, 2, scans, 0.03), "b": _runs(rng, 0.69, 2, scans, 0.03)}
    full = interval(two, lambda a: a["a"] - a["b"])
    assert full.seed_dof == 2 and full.seed_unit > 0
    frames = {k: pd.DataFrame(v, index=[f"scene{i:04d}_00" for i in range(len(v))]) for k, v in two.items()}
    assert interval(frames, lambda a: a["a"] - a["b"]) == full, "frames and arrays alike"
    one = {k: v[:, [0]] for k, v in two.items()}
    assert np.isnan(interval(one, lambda a: a["a"] - a["b"]).low), "no seed variance: no interval"
    borrowed = interval(one, lambda a: a["a"] - a["b"], fallback=(full.seed_unit, full.seed_dof))
    assert borrowed.low < borrowed.estimate < borrowed.high
    assert borrowed.high - borrowed.low > full.high - full.low, "one seed a row knows less than two"
    assert borrowed.estimate == pytest.approx(100 * (one["a"].mean() - one["b"].mean()))


def test_the_rescans_of_a_room_are_one_draw():
    """Frames indexed by scene id: a room's re-scans count as one draw of the scan part. A set
    whose every room has two scans with the same outcomes carries the information of half as many
    scans: its scan part is sqrt(2) times that of the same outcomes under distinct rooms."""
    rng = np.random.default_rng(5)
    outcomes = (rng.uniform(size=(300, 2)) < 0.7).astype(float)  # 300 rooms x 2 seeds
    twice = np.repeat(outcomes, 2, axis=0)
    paired = [f"scene{5000 + i // 2:04d}_{i % 2:02d}" for i in range(600)]
    apart = [f"scene{5000 + i:04d}_00" for i in range(600)]
    stat = lambda a: a["a"]
    rooms = interval({"a": pd.DataFrame(twice, index=paired)}, stat)
    scans = interval({"a": pd.DataFrame(twice, index=apart)}, stat)
    assert rooms.se_scan == pytest.approx(np.sqrt(2) * scans.se_scan, rel=0.01)
    assert rooms.estimate == scans.estimate and rooms.se_seed == scans.se_seed
    assert interval({"a": twice}, stat).se_scan == pytest.approx(scans.se_scan), "arrays: every scan its own room"

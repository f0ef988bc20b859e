"""benchmark.report.compare: pairwise verdicts, calibrated by simulation, and the written files.

The simulation draws two models scored on the same scans of rooms (re-scans of a room share its
difficulty), each trained with a few seeds whose effects differ between the models. A scan is
right where its latent difficulty (room + scan + the run's own noise, variance 1) lies below the
model's level plus the seed's effect, so a model's true accuracy is
Phi(mu / sqrt(1 + sd_seed^2)) and the true difference is known exactly.
Bounds: a null pair declared different in at most 5 % of experiments (plus two Monte Carlo
standard errors), the interval covering the true d (0 and 3 pp) in 93-97 %, and a true difference
of the mdd detected in 75-85 % of experiments.
"""
import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats as st

from benchmark.report.compare import compare_frame, compare_pair, describe, pair, seeds_needed, write_compare

TAU_ROOM, TAU_SCAN = 0.6, 0.5  # latent difficulty shared by the re-scans of a room, and by one scan's runs
REPS = 800


def _level(acc: float, sd: float) -> float:
    """The latent level whose true accuracy is ``acc`` under seed effects of sd ``sd``."""
    return float(st.norm.ppf(acc) * math.sqrt(1 + sd ** 2))


def _true(mu: float, sd: float) -> float:
    return 100 * float(st.norm.cdf(mu / math.sqrt(1 + sd ** 2)))


class Sim:
    def __init__(self, rooms: int, per_room: int, seeds: int, sd_a: float, sd_b: float):
        self.rooms, self.per_room, self.seeds, self.sd = rooms, per_room, seeds, {"a": sd_a, "b": sd_b}
        self.ids = [f"scene{r:04d}_{k:02d}" for r in range(rooms) for k in range(per_room)]

    def draw(self, rng, mu: dict[str, float]) -> dict[str, pd.DataFrame]:
        n = self.rooms * self.per_room
        shared = np.repeat(rng.normal(0, TAU_ROOM, self.rooms), self.per_room) + rng.normal(0, TAU_SCAN, n)
        own = math.sqrt(1 - TAU_ROOM ** 2 - TAU_SCAN ** 2)
        out = {}
        for m in ("a", "b"):
            effect = rng.normal(0, self.sd[m], self.seeds)
            right = shared[:, None] + rng.normal(0, own, (n, self.seeds)) < mu[m] + effect[None, :]
            out[m] = pd.DataFrame(right.astype(float), index=self.ids, columns=range(self.seeds))
        return out


# rooms, scans a room, seeds, seed sd of a and of b (latent; 0.02 / 0.06 are about 0.7 / 2.1 pp of
# accuracy at 70 %): the quick profile's 1500 test scans, and seed spreads as Table 1's (0.05-2.2 pp)
SCENARIOS = {
    "2 seeds, equal spreads, one scan a room": (1500, 1, 2, 0.04, 0.04),
    "2 seeds, unequal spreads, re-scanned rooms": (750, 2, 2, 0.02, 0.06),
    "5 seeds, unequal spreads, re-scanned rooms": (500, 3, 5, 0.02, 0.06),
}


def _run(sim: Sim, mu: dict[str, float], seed: int, reps: int = REPS) -> list[dict]:
    rng = np.random.default_rng(seed)
    return [compare_pair("a", "b", sim.draw(rng, mu)) for _ in range(reps)]


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_a_null_pair_is_rarely_called_different_and_the_interval_covers_the_truth(name):
    sim = Sim(*SCENARIOS[name])
    mu = {"a": _level(0.70, sim.sd["a"]), "b": _level(0.70, sim.sd["b"])}
    lines = _run(sim, mu, 1)
    mc = 2 * math.sqrt(0.05 * 0.95 / REPS)
    false = np.mean([r["verdict"] != "no detectable difference" for r in lines])
    assert false <= 0.05 + mc, f"{name}: {false:.3f} of null pairs declared different"
    truth = _true(mu["a"], sim.sd["a"]) - _true(mu["b"], sim.sd["b"])
    assert abs(truth) < 1e-9
    covered = np.mean([r["ci_low"] <= truth <= r["ci_high"] for r in lines])
    assert 0.93 <= covered <= 0.97, f"{name}: coverage {covered:.3f}"
    p = np.array([r["p_better"] for r in lines])
    assert abs(np.median(p) - 0.5) < 0.05, "a null pair: P(a > b) about a half"


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_a_difference_of_a_few_points_is_covered_and_never_turned_round(name):
    sim = Sim(*SCENARIOS[name])
    mu = {"a": _level(0.73, sim.sd["a"]), "b": _level(0.70, sim.sd["b"])}
    truth = _true(mu["a"], sim.sd["a"]) - _true(mu["b"], sim.sd["b"])
    assert truth == pytest.approx(3.0)
    lines = _run(sim, mu, 4)
    covered = np.mean([r["ci_low"] <= truth <= r["ci_high"] for r in lines])
    assert 0.93 <= covered <= 0.97, f"{name}: coverage {covered:.3f} at d = {truth:.2f}"
    assert np.mean([r["verdict"] == "b better" for r in lines]) <= 0.025 + 2 * math.sqrt(0.025 * 0.975 / REPS)


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_a_true_difference_of_the_mdd_is_detected_80_percent_of_the_time(name):
    sim = Sim(*SCENARIOS[name])
    base = _level(0.70, sim.sd["b"])
    null = _run(sim, {"a": _level(0.70, sim.sd["a"]), "b": base}, 2, reps=300)
    mdd = float(np.mean([r["mdd"] for r in null]))
    assert 0.5 < mdd < 29, mdd  # a true accuracy of 70 + mdd must stay below 100 %
    mu = {"a": _level(0.70 + mdd / 100, sim.sd["a"]), "b": base}
    assert _true(mu["a"], sim.sd["a"]) - _true(mu["b"], sim.sd["b"]) == pytest.approx(mdd, abs=1e-6)
    lines = _run(sim, mu, 3)
    detected = np.mean([r["verdict"] == "a better" for r in lines])
    assert 0.75 <= detected <= 0.85, f"{name}: a true difference of the mdd ({mdd:.2f} pp) detected {detected:.3f}"
    assert np.mean([r["p_low"] > 0.5 for r in lines]) == pytest.approx(detected, abs=0.02), \
        "p_low clears 0.5 exactly where the interval clears 0"


def test_seeds_needed_is_what_brings_the_mdd_below_the_difference():
    z = st.norm.ppf(0.975) + st.norm.ppf(0.8)
    unit, se_scan, d = 4.0, 0.5, 2.5  # pp², pp, pp
    s = seeds_needed(d, unit, se_scan)
    assert z * math.sqrt(2 * unit / s + se_scan ** 2) < d <= z * math.sqrt(2 * unit / (s - 1) + se_scan ** 2)
    assert math.isnan(seeds_needed(z * se_scan * 0.9, unit, se_scan)), "inside the scans' own resolution: no seeds do"
    assert seeds_needed(z * se_scan * 1.0001, unit, se_scan) == math.inf


def _scored(rows: dict[str, np.ndarray]) -> dict[str, list]:
    """row -> Scored runs from scans x seeds correctness (targets all 1, predictions 1 or 2)."""
    from benchmark.report.predictions import Scored

    ids = [f"scene{i // 2:04d}_{i % 2:02d}" for i in range(len(next(iter(rows.values()))))]
    out = {}
    for row, x in rows.items():
        out[row] = [Scored(s, pd.DataFrame({"scene_id": ids, "target": 1, "prediction": np.where(x[:, s] > 0, 1, 2)}))
                    for s in range(x.shape[1])]
    return out


def test_every_pair_once_in_row_order_turned_round_on_request_and_written(tmp_path):
    rng = np.random.default_rng(0)
    n = 400
    rows = {"strong": rng.random((n, 2)) < 0.85, "weak": rng.random((n, 2)) < 0.55, "also_weak": rng.random((n, 2)) < 0.56}
    runs = _scored({k: v.astype(float) for k, v in rows.items()})
    df = compare_frame(runs, "rooms", order=["strong", "weak", "also_weak", "absent"])
    assert list(zip(df["a"], df["b"])) == [("strong", "weak"), ("strong", "also_weak"), ("weak", "also_weak")]
    first = df.iloc[0]
    assert first["d"] == pytest.approx(100 * (rows["strong"].mean() - rows["weak"].mean()))
    assert first["verdict"] == "a better" and first["p_low"] > 0.5
    assert df.iloc[2]["verdict"] == "no detectable difference"
    back = pair(df, "weak", "strong", "rooms")
    assert back["d"] == pytest.approx(-first["d"]) and back["verdict"] == "b better"
    assert back["ci_low"] == pytest.approx(-first["ci_high"]) and back["p_better"] == pytest.approx(1 - first["p_better"])
    assert pair(df, "weak", "absent", "rooms") is None
    text = describe(pair(df, "weak", "also_weak", "rooms"), "rooms")
    assert "no detectable difference" in text and ("seeds a row" in text or "no number of seeds" in text)
    files = write_compare(df, tmp_path, "unit")
    assert [f.name for f in files] == ["compare.csv", "compare.md", "compare.png"] and all(f.is_file() for f in files)
    again = pd.read_csv(tmp_path / "compare.csv")
    assert list(again.columns[:3]) == ["protocol", "a", "b"] and len(again) == 3
    assert set(again["verdict"]) <= {"a better", "b better", "no detectable difference"}


def test_compare_reads_the_committed_predictions_where_the_store_has_no_runs(tmp_path):
    """`scenebench compare` on a fresh store: the committed quick predictions, recomputed here."""
    from pathlib import Path

    from benchmark.report.findings import by_seed
    from benchmark.report.predictions import FilesSource
    from tests.conftest import run_cli

    repo = Path(__file__).resolve().parents[3]
    results = repo / "results"
    p = run_cli(["compare", "pointnet2_xyz", "resnet14_xyz", "--results", str(results)], tmp_path, tmp_path / "m.db")
    assert p.returncode == 0, p.stderr[-2000:]
    runs = FilesSource(results / "quick").table1("table1")
    cols = {r: by_seed(runs[r]) for r in ("pointnet2_xyz", "resnet14_xyz")}
    d = 100 * (cols["pointnet2_xyz"].to_numpy().mean() - cols["resnet14_xyz"].to_numpy().mean())
    assert f"d = {d:+.1f} pp" in p.stdout and "verdict: " in p.stdout and "P(pointnet2_xyz > resnet14_xyz)" in p.stdout
    assert "results/quick/predictions" in p.stdout
    by_scan = run_cli(["compare", "pointnet2_xyz", "resnet14_xyz", "--protocol", "by_scan", "--results", str(results)],
                      tmp_path, tmp_path / "m.db")
    assert by_scan.returncode == 0 and "by-scan split" in by_scan.stdout and "95 % interval [" in by_scan.stdout, \
        "one seed a row: the seeds' part from the room-disjoint runs"
    bad = run_cli(["compare", "pointnet2_xyz", "no_such_row", "--results", str(results)], tmp_path, tmp_path / "m.db")
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1 and "no_such_row" in bad.stderr

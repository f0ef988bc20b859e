"""The committed quick answer (results/quick) recomputed from its committed predictions alone:
Table 1's numbers, the doubling test's gains and every finding. A report that wrote a number its
predictions do not give, or predictions that were not committed with their table, fail here."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

QUICK = Path(__file__).resolve().parents[3] / "results" / "quick"
CONVERGED_PP = 1.0  # the rule, pinned before the doubling test ran


def _accuracy(path: Path) -> float:
    """% of the scans with a known type predicted right (what val_best/acc and acc count)."""
    p = pd.read_csv(path)
    p = p[p["target"] > 0]
    return 100 * float((p["target"] == p["prediction"]).mean())


def _seeds(folder: Path) -> dict[int, Path]:
    return {int(f.name.removeprefix("seed").split(".")[0]): f for f in sorted(folder.glob("seed*.csv.gz"))}


def test_table1s_numbers_are_its_test_and_validation_predictions():
    from benchmark.report.predictions import table1_from_files

    table = pd.read_csv(QUICK / "table1.csv").set_index("row")
    test = table1_from_files(QUICK).set_index("row")
    val = table1_from_files(QUICK, split="val").set_index("row")
    assert set(test.index) == set(table.index)
    for col in ("acc", "miou", "acc_std", "miou_std", "seeds"):
        np.testing.assert_allclose(table[col].astype(float), test.loc[table.index, col].astype(float), atol=1e-3,
                                   err_msg=col)
    np.testing.assert_allclose(table["val_acc"], val.loc[table.index, "acc"], atol=1e-3)


def test_every_doubling_gain_is_the_doubled_runs_validation_minus_the_rows_own():
    table = pd.read_csv(QUICK / "table1.csv").set_index("row")
    doubled = QUICK / "predictions" / "val" / "convergence"
    rows = sorted(d.name for d in doubled.iterdir() if d.is_dir())
    trained = table.index[table["params_m"].notna()]
    assert set(rows) == set(trained), "every trained row is doubled, and only those"
    for row in rows:
        twice, own = _seeds(doubled / row), _seeds(QUICK / "predictions" / "val" / row)
        assert set(twice) <= set(own) and 0 in twice, row
        gain = np.mean([_accuracy(twice[k]) - _accuracy(own[k]) for k in twice])
        assert table.loc[row, "doubling_gain"] == pytest.approx(gain, abs=1e-3), row
        assert table.loc[row, "doubling_seeds"] == len(twice), row
        assert bool(table.loc[row, "converged"]) == (gain < CONVERGED_PP), row
        assert (QUICK / "predictions" / "test" / "convergence" / row).is_dir(), row


def test_every_finding_is_recomputed_from_the_committed_predictions():
    from benchmark.report.findings import findings
    from benchmark.report.predictions import FilesSource

    committed = pd.read_csv(QUICK / "findings.csv")
    again = findings("quick", source=FilesSource(QUICK))
    both = committed.merge(again, on=["claim", "protocol"], suffixes=("", "_again"), validate="one_to_one")
    assert len(both) == len(committed) == len(again)
    for col in ("d", "ci_low", "ci_high"):
        np.testing.assert_allclose(both[col], both[f"{col}_again"], atol=0.006, equal_nan=True, err_msg=col)
    assert list(both["verdict"]) == list(both["verdict_again"])

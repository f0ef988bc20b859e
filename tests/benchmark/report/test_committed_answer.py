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
    from benchmark.report.predictions import folder, read_rows, scores

    table = pd.read_csv(QUICK / "table1.csv").set_index("row")
    doubled = read_rows(folder(QUICK, "convergence", "val"))
    own = read_rows(folder(QUICK, "table1", "val"))
    trained = table.index[table["params_m"].notna()]
    assert set(doubled) == set(trained), "every trained row is doubled, and only those"
    for row, twice in doubled.items():
        assert set(twice) <= set(own[row]) and 0 in twice, row
        gain = np.mean([scores(twice[k])[0] - scores(own[row][k])[0] for k in twice])
        assert table.loc[row, "doubling_gain"] == pytest.approx(gain, abs=1e-3), row
        assert table.loc[row, "doubling_seeds"] == len(twice), row
        assert bool(table.loc[row, "converged"]) == (gain < CONVERGED_PP), row
        assert folder(QUICK, "convergence", "test").joinpath(row).is_dir(), row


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

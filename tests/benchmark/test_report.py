"""Report helpers: the best model of a study, and the three table formats."""
import numpy as np
import pandas as pd

from benchmark.report import best_model, write_table


def test_best_model_is_the_highest_accuracy_and_ignores_missing():
    df = pd.DataFrame({"model": ["a", "b", "c"], "acc": [40.0, np.nan, 55.5]})
    assert best_model(df)["model"] == "c"
    assert best_model(df.assign(acc=[40.0, 40.0, np.nan]))["model"] == "a", "ties: the earlier row"


def test_write_table_writes_csv_markdown_and_latex_with_the_format(tmp_path):
    df = pd.DataFrame({"row": ["x"], "method": ["M"], "bathroom": [0.5], "run_ids": ["r1"]})
    write_table(df, tmp_path, "t", "Caption.", floatfmt=".3f")
    assert pd.read_csv(tmp_path / "t.csv").loc[0, "run_ids"] == "r1"
    md = (tmp_path / "t.md").read_text()
    assert md.startswith("Caption.") and "0.500" in md and "r1" not in md
    tex = (tmp_path / "t.tex").read_text()
    assert "\\begin{tabular}" in tex and "0.500" in tex and "\\caption{Caption.}" in tex
    assert not list(tmp_path.glob(".*")), "no temporary file left behind"


def test_tables_print_empty_cells_as_a_dash_and_are_readable_by_all(tmp_path):
    import os
    import stat

    df = pd.DataFrame({"method": ["M", "N"], "acc": [51.25, np.nan], "seeds": [1, 0]})
    write_table(df, tmp_path, "t", "Caption.")
    md = (tmp_path / "t.md").read_text()
    import re

    assert "nan" not in md.lower() and re.search(r"\|\s+-\s+\|", md) and "51.2" in md
    assert "nan" not in (tmp_path / "t.tex").read_text().lower()
    umask = os.umask(0)
    os.umask(umask)
    for suffix in ("csv", "md", "tex"):
        mode = stat.S_IMODE((tmp_path / f"t.{suffix}").stat().st_mode)
        assert mode == 0o666 & ~umask, oct(mode)

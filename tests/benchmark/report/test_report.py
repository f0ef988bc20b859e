"""Report helpers: the best model of a study, and the three table formats."""
import numpy as np
import pandas as pd

from benchmark.report import best_model, write_table


def test_best_model_is_the_highest_accuracy_and_ignores_missing():
    df = pd.DataFrame({"model": ["a", "b", "c"], "acc": [40.0, np.nan, 55.5]})
    assert best_model(df)["model"] == "c"
    assert best_model(df.assign(acc=[40.0, 40.0, np.nan]))["model"] == "a", "ties: the earlier row"


def test_write_table_writes_csv_markdown_and_latex_with_the_format(tmp_path):
    df = pd.DataFrame({"row": ["x"], "method": ["M"], "bathroom": [0.5], "run_keys": ["k1"], "run_ids": ["r1"]})
    write_table(df, tmp_path, "t", "Caption.", floatfmt=".3f")
    csv = pd.read_csv(tmp_path / "t.csv")
    assert csv.loc[0, "run_keys"] == "k1" and "run_ids" not in csv, "a store's run ids are in no file"
    md = (tmp_path / "t.md").read_text()
    assert md.startswith("Caption.") and "0.500" in md and "r1" not in md and "k1" not in md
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


def test_learning_curves_have_a_column_per_network_with_inputs_as_colours_and_seeds_as_styles(tmp_path, monkeypatch):
    import pandas as pd

    from benchmark.report import curves, plots

    made = []
    monkeypatch.setattr(plots, "save", lambda fig, path: made.append(fig) or path)
    epochs = pd.Series([0.2, 0.4, 0.5], index=[1, 2, 3])
    data = {net: [{"row": f"{net}_{i}", "input": i, "seed": s, "train/loss": 3 - epochs, "val/acc": epochs + s / 10}
                  for i in ("XYZ only", "XYZ+colour") for s in (0, 1)] for net in ("PointNet", "DGCNN", "Multi-task")}
    curves.learning_curves_figure(data, tmp_path / "c.png", "Learning curves")
    [fig] = made
    axes = fig.axes
    assert len(axes) == 6 and [a.get_title() for a in axes[:3]] == ["PointNet", "DGCNN", "Multi-task"]
    assert all(len(a.lines) == 4 for a in axes), "both inputs and both seeds in every panel"
    top = [a for a in axes[:3]]
    assert len({a.get_ylim() for a in top}) == 1 and len({a.get_xlim() for a in axes}) == 1, "shared axes"
    lines = axes[0].lines
    assert len({ln.get_color() for ln in lines}) == 2 and len({ln.get_linestyle() for ln in lines}) == 2
    [legend] = fig.legends
    assert [t.get_text() for t in legend.get_texts()] == ["XYZ only", "XYZ+colour", "seed 0", "seed 1"]

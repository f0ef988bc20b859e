"""Your own backbone as a Table 1 row: a user package written outside the repository, a rows file,
`scenebench run` trains it beside a paper row under the same profile, and the table shows it."""
from __future__ import annotations

import textwrap

import pandas as pd
import pytest

from benchmark.errors import UsageError
from benchmark.experiments.user_rows import load_user_rows
from tests.conftest import run_cli

MODULE = '''
import torch
from torch import nn


class TinyNet(nn.Module):
    """A user's backbone: per-point MLP and max pooling, on the suite's batch."""

    def __init__(self, width: int = 32, in_channels: int = 0):
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(3 + in_channels, width), nn.ReLU(), nn.Linear(width, width))
        self.out_dim = width

    def forward(self, batch):
        xyz, feats, _ = batch.padded()  # B x N x 3, B x N x C
        return self.mlp(torch.cat([xyz, feats], -1)).amax(1)


class NotAModule:
    out_dim = 4


class WrongShape(TinyNet):
    def forward(self, batch):
        return super().forward(batch)[:, :3]
'''


def _package(tmp_path, cls="TinyNet", module="tinynets"):
    pkg = tmp_path / "mine"
    pkg.mkdir(exist_ok=True)
    (pkg / "tinynets.py").write_text(MODULE)
    rows = pkg / "my_rows.yaml"
    rows.write_text(textwrap.dedent(f"""\
        python_path: [.]
        rows:
          - row: tinynet_xyz
            method: TinyNet (ours)
            input: XYZ only
            backbone: {{class_path: {module}.{cls}, init_args: {{width: 32}}}}
            data: {{input: points, use_color: false}}
            head: {{hidden: [64], dropout: 0.0}}
        """))
    return rows


def test_rows_file_becomes_training_rows(tmp_path):
    [row] = load_user_rows(_package(tmp_path))
    assert row["row"] == "tinynet_xyz" and row["configs"] == [] and row["python_path"] == [str(tmp_path / "mine")]
    assert "--model" in row["overrides"] and "tinynets.TinyNet" in row["overrides"][1]


@pytest.mark.parametrize("cls, module, message", [
    ("TinyNet", "nowhere", "cannot import nowhere.TinyNet"),
    ("NotAModule", "tinynets", "is not an nn.Module class"),
    ("WrongShape", "tinynets", "must return (batch, out_dim) = (2, 32) features, got (2, 3)"),
])
def test_a_broken_user_row_is_one_clear_error(tmp_path, cls, module, message):
    rows = _package(tmp_path, cls, module)
    with pytest.raises(UsageError) as e:
        load_user_rows(rows)
    assert message in str(e.value) and str(rows) in str(e.value) and "\n" not in str(e.value)


@pytest.mark.slow
def test_own_backbone_trains_beside_a_paper_row_and_appears_in_table1(tmp_path, tiny_dataset):
    root, _ = tiny_dataset
    rows = _package(tmp_path)
    exp = tmp_path / "exp.yaml"
    exp.write_text("name: mine\nextra_rows: true\nrows:\n"
                   "  - {row: pointnet_xyz, method: PointNet, input: XYZ only, configs: [model/pointnet_xyz.yaml]}\n")
    cwd, store = tmp_path / "work", tmp_path / "m.db"
    cwd.mkdir()
    common = ["--profile", "smoke", "--data", "scannet", "--scannet-root", str(root), "--extra-rows", str(rows)]
    p = run_cli(["run", str(exp), *common], cwd, store, extra_env={"PYTHONPATH": str(tmp_path / "nothing")})
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-3000:]
    assert "training tinynet_xyz seed 0" in p.stdout and "training pointnet_xyz seed 0" in p.stdout
    from benchmark.experiments.specs import EXTRA_ROWS_ENV
    from benchmark.report import table1_frame
    from benchmark.store.dataset import DataRef

    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{store}")
        mp.setenv(EXTRA_ROWS_ENV, str(rows))
        df = table1_frame(str(exp), "smoke", data=DataRef("scannet", root)).set_index("row")
    assert list(df.index) == ["pointnet_xyz", "tinynet_xyz"]
    mine = df.loc["tinynet_xyz"]
    assert mine["seeds"] == 1 and 0 <= mine["acc"] <= 100 and pd.isna(mine["paper_acc"]), "not a paper row"
    assert mine["method"] == "TinyNet (ours)"
    again = run_cli(["run", str(exp), *common], cwd, store)
    assert "nothing to train" in again.stdout, again.stdout[-2000:]


def test_an_edit_of_the_users_module_makes_its_runs_new_ones(tmp_path, monkeypatch):
    """The run key holds a digest of the source under python_path: a fixed bug trains again; an
    edit outside it, or a comment in the rows file, does not."""
    from benchmark.experiments.specs import EXTRA_ROWS_ENV, run_specs

    rows = _package(tmp_path)
    monkeypatch.setenv(EXTRA_ROWS_ENV, str(rows))

    def key() -> str:
        [spec] = [s for s in run_specs("table1", "smoke") if s.row == "tinynet_xyz"]
        return spec.run_key

    before = key()
    paper = {s.row: s.run_key for s in run_specs("table1", "smoke") if s.row != "tinynet_xyz"}
    rows.write_text(rows.read_text() + "# a comment\n")
    (tmp_path / "elsewhere.py").write_text("x = 1\n")  # not under python_path
    (tmp_path / "mine" / "__pycache__").mkdir()
    (tmp_path / "mine" / "__pycache__" / "stale.py").write_text("y = 2\n")
    assert key() == before
    module = tmp_path / "mine" / "tinynets.py"
    module.write_text(module.read_text().replace("amax(1)", "mean(1)"))
    assert key() != before, "the edited module trains again"
    assert {s.row: s.run_key for s in run_specs("table1", "smoke") if s.row != "tinynet_xyz"} == paper, \
        "the suite's own rows keep their runs"

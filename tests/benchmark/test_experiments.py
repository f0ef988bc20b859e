"""benchmark.experiments: how an experiment's YAML expands into runs."""
from benchmark.experiments import run_specs


def test_a_row_limited_to_profiles_runs_only_there(tmp_path):
    exp = tmp_path / "exp.yaml"
    exp.write_text("name: exp\nsource: table1\nrows:\n"
                   "  - {row: pointnet_xyz, method: PointNet}\n"
                   "  - {row: dgcnn_xyz, method: DGCNN, profiles: [quick, paper]}\n"
                   "evaluate: {key: data.crop_ratio, values: {smoke: [1.0], quick: [1.0, 0.5]}}\n")
    assert [s.row for s in run_specs(str(exp), "smoke")] == ["pointnet_xyz@1.0"]
    assert [s.row for s in run_specs(str(exp), "quick")] == ["pointnet_xyz@1.0", "pointnet_xyz@0.5",
                                                             "dgcnn_xyz@1.0", "dgcnn_xyz@0.5"]


def test_smoke_evaluates_fewer_rows_and_quick_every_deep_row():
    for name in ("table2", "figures"):
        assert len(run_specs(name, "smoke")) == 2
        assert len(run_specs(name, "quick")) == 9
    assert len(run_specs("sparsity-curve", "smoke")) == 4  # 2 rows x 2 point counts
    assert len(run_specs("sparsity-curve", "quick")) == 12

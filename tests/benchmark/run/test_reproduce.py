"""benchmark/run/reproduce.py's comparison: byte-identical files, or the differing scans and accuracies."""
import pandas as pd
import pytest

from benchmark.errors import UsageError
from benchmark.run.reproduce import committed_files, compare, reproduce


def _predictions(path, predictions, targets=(1, 2, 3, 4)):
    rows = []
    for i, (p, t) in enumerate(zip(predictions, targets)):
        probs = [0.0] * 21
        probs[p - 1] = 1.0
        rows.append({"scene_id": f"scene{5000 + i:04d}_00", "target": t, "prediction": p,
                     **{f"prob_{k + 1}": v for k, v in enumerate(probs)}})
    pd.DataFrame(rows).to_csv(path, index=False)
    return path


def test_identical_bytes_are_identical(tmp_path):
    a = _predictions(tmp_path / "a.csv", [1, 2, 3, 1])
    b = _predictions(tmp_path / "b.csv", [1, 2, 3, 1])
    assert compare(a, b) == (True, "identical")


def test_a_different_prediction_names_the_scan_and_the_accuracy_difference(tmp_path):
    a = _predictions(tmp_path / "a.csv", [1, 2, 3, 1])
    b = _predictions(tmp_path / "b.csv", [1, 2, 1, 4])
    same, text = compare(a, b)
    assert not same
    assert text.startswith("2 of 4 scans differ, first: scene5002_00 (3 -> 1), scene5003_00 (1 -> 4)")
    assert "accuracy 75.00 % committed, 75.00 % now (+0.00 pp)" in text
    c = _predictions(tmp_path / "c.csv", [4, 2, 3, 1])
    assert "50.00 % now (-25.00 pp)" in compare(a, c)[1]


def test_other_scans_are_said_so(tmp_path):
    a = _predictions(tmp_path / "a.csv", [1, 2, 3, 1])
    b = _predictions(tmp_path / "b.csv", [1, 2, 3])
    assert compare(a, b) == (False, "other scans: 1 committed only (first ['scene5003_00']), 0 new only (first [])")


def test_the_committed_files_of_a_row_and_a_clear_error_without_them(tmp_path):
    out = tmp_path / "results" / "quick"
    for split in ("test", "val"):
        (out / "predictions" / split / "pointnet_xyz").mkdir(parents=True)
        _predictions(out / "predictions" / split / "pointnet_xyz" / "seed1.csv", [1, 2, 3, 4])
    assert set(committed_files(out, "table1", "pointnet_xyz", 1)) == {"test", "val"}
    assert committed_files(out, "table1", "pointnet_xyz", 0) == {}
    with pytest.raises(UsageError, match="no committed file of row 'pointnet_xyz' seed 0"):
        reproduce("pointnet_xyz", 0, "quick", results=tmp_path / "results")


def test_the_committed_runs_threads_come_from_costs_csv(tmp_path):
    from benchmark.run.reproduce import committed_threads

    (tmp_path / "costs.csv").write_text("experiment,row,runs,seconds,device,matmul_gflops,data,threads\n"
                                        "table1,pointnet_xyz,2,30.0,cpu,50.0,f00d,1\n"
                                        "table1,dgcnn_xyz,2,30.0,cpu,50.0,f00d,1+2\n")
    assert committed_threads(tmp_path, "table1", "pointnet_xyz") == 1
    assert committed_threads(tmp_path, "table1", "dgcnn_xyz") is None, "mixed: the runner's default"
    assert committed_threads(tmp_path, "table1", "resnet14_xyz") is None
    assert committed_threads(tmp_path / "none", "table1", "pointnet_xyz") is None


def test_another_cpu_kind_is_said_before_the_comparison():
    from benchmark.run.reproduce import kind_note
    from benchmark.store.identity import NUMERIC_FLAGS, cpu_kind

    here = cpu_kind()
    assert here.endswith("]") and all(f in NUMERIC_FLAGS for f in here.rsplit("[", 1)[1][:-1].split())
    assert kind_note([here], here) is None, "the same kind: byte identity is expected"
    note = kind_note(["AMD EPYC [avx2 fma]"], here)
    assert "AMD EPYC [avx2 fma]" in note and here in note and "byte identity is not to be expected" in note
    assert "does not say which CPU kind" in kind_note([], here)

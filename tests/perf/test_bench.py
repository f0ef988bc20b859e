"""`make bench` (perf.bench): its result files, and the pieces its numbers rest on."""
import csv
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from perf.bench import MODELS, SECTIONS, Row, compare, parse_wall_time, peak_extra_mib, single, table1_row

REQUIRED = ["benchmark", "ours", "alternative", "ours_value", "alternative_value", "unit", "speedup"]


@pytest.mark.parametrize("text, seconds", [
    ("2712", 2712), ("2712 s\n", 2712), ("45.5 min", 2730), ("0.5 h", 1800), ("45:12", 2712),
    ("1:02:03", 3723), ("real\t44m59.500s\nuser\t80m1.0s", 2699.5), ("wall: 1500.5 seconds", 1500.5),
])
def test_parse_wall_time(text, seconds):
    assert parse_wall_time(text) == pytest.approx(seconds)


def test_parse_wall_time_rejects_text_without_a_number():
    with pytest.raises(ValueError):
        parse_wall_time("not yet")


def test_table1_row_reads_the_file_or_says_not_measured(tmp_path):
    path = tmp_path / "table1_quick_wall.txt"
    missing = table1_row(path)
    assert missing.ours_value is None and missing.met is None and "not measured" in missing.note
    path.write_text("real 40m0.0s\n")
    row = table1_row(path)
    assert row.ours_value == pytest.approx(40.0) and row.unit == "min" and row.met is True
    path.write_text("3900 s")
    assert table1_row(path).met is False  # 65 min is over the 60 min target


def test_speedup_is_better_than_one_when_ours_is_better():
    times = compare("t", "ours", 2.0, "alt", 10.0, "s", min_speedup=4)
    assert times.speedup == pytest.approx(5.0) and times.met is True
    rates = compare("r", "ours", 30.0, "alt", 10.0, "scenes/s", higher_is_better=True, min_speedup=3)
    assert rates.speedup == pytest.approx(3.0) and rates.met is True
    slower = compare("t", "ours", 10.0, "alt", 5.0, "s", min_speedup=1)
    assert slower.speedup == pytest.approx(0.5) and slower.met is False
    assert Row("t", "ours", 1.0, "s", "alt", None).speedup is None
    assert single("m", "ours", 3.9, "GiB", below=4).met is True
    assert single("u", "ours", 19.0, "%", at_least=20).met is False


def test_peak_extra_mib_sees_a_fresh_allocation():
    small = peak_extra_mib(lambda: None)
    big = peak_extra_mib(lambda: np.ones(64 * 2**20 // 8))  # 64 MiB, every page touched
    if big is None:
        pytest.skip("no /proc/self/clear_refs here")
    assert 60 <= big <= 80
    assert small < 8


@pytest.mark.slow
def test_quick_bench_writes_complete_finite_results(tmp_path):
    out = tmp_path / "bench"
    env = dict(os.environ, OMP_NUM_THREADS="1")
    sections = [x for x in SECTIONS if x not in ("compile", "precision")]  # minutes per model: below
    proc = subprocess.run([sys.executable, "-m", "perf.bench", "--quick", "--out", str(out),
                           "--table1-wall", str(tmp_path / "absent.txt"), "--sections", *sections],
                          check=False, capture_output=True, text=True, timeout=600, env=env,
                          cwd=Path(__file__).resolve().parents[2])
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    with open(out / "bench.csv", newline="") as f:
        reader = csv.DictReader(f)
        assert reader.fieldnames[: len(REQUIRED)] == REQUIRED
        rows = list(reader)
    names = [r["benchmark"] for r in rows]
    for part in ("FPS order", "kNN k=20", "ball query SA1", "submanifold conv", "wall time of make table1"):
        assert any(n.startswith(part) for n in names), part
    for model in MODELS:
        for part in ("training step", "training FLOP utilisation", "peak RSS training", "inference latency",
                     "data loading vs training consumption"):
            assert any(n in (f"{part} {model}", f"{part}, {model}") or n.startswith((f"{part} {model} (",
                       f"{part} {model},")) for n in names), (part, model)
    for model in ("PointNet++", "DGCNN"):
        for part in ("training step", "training FLOP utilisation", "peak RSS training"):
            assert any(n.startswith(f"{part} {model}, paper inputs") for n in names), (part, model)
    measured = 0
    for r in rows:
        if "not measured" in r["note"]:  # ocnn without its venv; make table1 without its file
            continue
        measured += 1
        value = float(r["ours_value"])
        assert math.isfinite(value) and value > 0, r
        if r["alternative"]:
            alt, speedup = float(r["alternative_value"]), float(r["speedup"])
            assert math.isfinite(alt) and alt > 0 and math.isfinite(speedup) and speedup > 0, r
            ratio = value / alt if r["unit"] == "scenes/s" else alt / value
            assert speedup == pytest.approx(ratio, rel=5e-3), r  # 4 digits each
        else:
            assert r["alternative_value"] == "" and r["speedup"] == "", r
        assert r["met"] in (("yes", "no") if r["target"] else ("",)), r
    assert measured >= 30
    table1 = next(r for r in rows if r["benchmark"].startswith("wall time of make table1"))
    assert table1["ours_value"] == "" and "not measured" in table1["note"]
    md = (out / "bench.md").read_text()
    for field in ("CPU:", "cores:", "torch:", "threads:", "date:", "load average"):
        assert field in md
    assert md.count("\n| ") == len(rows) + 1  # header + one line per CSV row


@pytest.mark.slow
def test_compile_rows_compare_compiled_and_eager_steps_of_the_same_model(tmp_path):
    out = tmp_path / "bench"
    proc = subprocess.run([sys.executable, "-m", "perf.bench", "--quick", "--out", str(out), "--sections", "compile",
                           "--models", "PointNet"], check=False, capture_output=True, text=True, timeout=600,
                          env=dict(os.environ, OMP_NUM_THREADS="1"), cwd=Path(__file__).resolve().parents[2])
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    with open(out / "bench.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if "torch.compile" in r["benchmark"]]
    assert [r["benchmark"].split(" (")[0] for r in rows] == ["training step PointNet, torch.compile vs eager"]
    r = rows[0]
    assert r["ours"] == "torch.compile (inductor)" and r["alternative"] == "eager"
    assert float(r["ours_value"]) > 0 and float(r["alternative_value"]) > 0
    loss_diff = float(r["note"].rsplit("differs by ", 1)[1])
    assert loss_diff < 1e-3, "same weights, same batch: the compiled loss equals the eager one"


@pytest.mark.slow
def test_precision_rows_compare_bf16_mixed_and_float32_steps_of_the_same_model(tmp_path):
    from models.ops.precision import native_bf16

    out = tmp_path / "bench"
    proc = subprocess.run([sys.executable, "-m", "perf.bench", "--quick", "--out", str(out), "--sections",
                           "precision", "--models", "PointNet"], check=False, capture_output=True, text=True,
                          timeout=600, env=dict(os.environ, OMP_NUM_THREADS="1"),
                          cwd=Path(__file__).resolve().parents[2])
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    with open(out / "bench.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if "bf16-mixed" in r["benchmark"]]
    if not native_bf16("cpu"):
        assert len(rows) == 1 and "not measured: this CPU has no native bfloat16" in rows[0]["note"]
        return
    assert [r["benchmark"].split(" (")[0] for r in rows] == ["training step PointNet, bf16-mixed vs float32"]
    r = rows[0]
    assert r["ours"] == "bf16-mixed" and r["alternative"] == "float32"
    assert float(r["ours_value"]) > 0 and float(r["alternative_value"]) > 0
    loss_diff = float(r["note"].rsplit("differs by ", 1)[1])
    assert 0 < loss_diff < 0.05, "same weights, same batch: the losses differ by bfloat16 rounding only"

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import datamodules.prepare as prep
from datamodules import sampling
from datamodules.prepare import CacheError, PrepareError, cache_path, load_cached, prepare
from datamodules.sampling import fps_order, fps_order_reference, fps_order_torch
from datamodules.scannet import IGNORE, Scan, read_scan, write_scan

REPO = Path(__file__).resolve().parents[2]
K = 256  # FPS length for the small test scans


def make_scan(root: Path, i: int, n: int = 600, scene_type: int = 3, seed: int | None = None, **kw) -> Path:
    rng = np.random.default_rng(i if seed is None else seed)
    xyz = (rng.random((n, 3)) * [5.5, 5.1, 2.4]).astype(np.float32)
    rgb = rng.integers(0, 256, (n, 3), dtype=np.uint8)
    sem = rng.integers(-1, 20, n)
    sem[sem < 0] = IGNORE
    sid = f"scene{i:04d}_00"
    write_scan(root / sid, Scan(sid, xyz, rgb, sem, scene_type), **kw)
    return root / sid


@pytest.fixture
def scans(tmp_path):
    root = tmp_path / "scans"
    dirs = [make_scan(root, i, scene_type=i % 21 + 1) for i in range(4)]
    return root, dirs


def run(scans_dir, out, **kw):
    kw.setdefault("workers", 1)
    kw.setdefault("fps_k", K)
    kw.setdefault("progress", False)
    return prepare(scans_dir, out, **kw)


# --- FPS order ----------------------------------------------------------------------------
@pytest.mark.parametrize("seed, start", [(0, 0), (1, 5), (2, 1234), (3, 2999)])
def test_fps_order_equals_float64_brute_force(seed, start):
    xyz = np.random.default_rng(seed).random((3000, 3)).astype(np.float32) * [5.5, 5.1, 2.4]
    want = fps_order_reference(xyz, 700, start)
    assert want[0] == start and len(np.unique(want)) == 700
    got = fps_order(xyz, 700, start)
    assert got.dtype == np.int64
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(fps_order_torch(xyz, 700, start), want)


def test_fps_order_without_quickfps_uses_the_torch_fallback(monkeypatch):
    xyz = np.random.default_rng(7).random((500, 3)).astype(np.float32)
    monkeypatch.setattr(sampling, "_quickfps", None)
    np.testing.assert_array_equal(fps_order(xyz, 100, 3), fps_order_reference(xyz, 100, 3))


def test_fps_order_with_duplicates_and_short_clouds():
    rng = np.random.default_rng(3)
    base = rng.random((100, 3)).astype(np.float32)
    xyz = np.concatenate([base, base, base[:50]])  # 250 points at 100 distinct positions
    order = fps_order(xyz, 250)
    assert sorted(order.tolist()) == list(range(250))  # a permutation, no repeated index
    first = {tuple(p) for p in xyz[order[:100]]}
    assert len(first) == 100  # every distinct position before any duplicate
    assert len(fps_order(xyz[:10], 16384)) == 10  # fewer points than k: all of them
    assert fps_order(xyz[:1], 5).tolist() == [0]
    with pytest.raises(ValueError):
        fps_order(np.zeros((0, 3), np.float32), 4)
    with pytest.raises(ValueError):
        fps_order(np.full((4, 3), np.nan, np.float32), 4)


# --- building, skipping, fingerprints -----------------------------------------------------
def test_cache_holds_the_scan_and_its_fps_order(scans, tmp_path):
    root, dirs = scans
    out = tmp_path / "cache"
    report = run(root, out)
    assert report.ok and report.built == [d.name for d in dirs] and not report.skipped
    for d in dirs:
        c, s = load_cached(cache_path(out, d.name)), read_scan(d)
        np.testing.assert_array_equal(c["xyz"], s.xyz)
        np.testing.assert_array_equal(c["rgb"], s.rgb)
        np.testing.assert_array_equal(c["sem"], s.sem)
        assert c["scene_type"] == s.scene_type and c["scene_id"] == d.name
        np.testing.assert_array_equal(c["fps"], fps_order_reference(s.xyz, K, 0))
    m = json.loads((out / "manifest.json").read_text())
    assert m["format_version"] == prep.FORMAT_VERSION and m["params"] == {"fps_k": K, "fps_start": 0}
    entry = m["scans"][dirs[0].name]
    assert entry["status"] == "ok" and entry["points"] == 600 and entry["fps"] == K
    ply = dirs[0] / f"{dirs[0].name}_vh_clean_2.ply"
    assert entry["sources"]["ply"] == {"file": ply.name, "size": ply.stat().st_size,
                                       "mtime_ns": ply.stat().st_mtime_ns}
    assert not list(out.glob("*.tmp")) and not list(out.glob(".*.tmp"))


def test_default_fps_length_is_capped_by_the_point_count(tmp_path):
    make_scan(tmp_path / "scans", 0, n=300)
    run(tmp_path / "scans", tmp_path / "c", fps_k=prep.FPS_K)
    assert len(load_cached(cache_path(tmp_path / "c", "scene0000_00"))["fps"]) == 300


def test_rerun_skips_and_fingerprint_changes_rebuild(scans, tmp_path):
    root, dirs = scans
    out = tmp_path / "cache"
    run(root, out)
    mtimes = {p.name: p.stat().st_mtime_ns for p in out.glob("*.npz")}
    again = run(root, out)
    assert again.skipped == [d.name for d in dirs] and not again.built
    assert {p.name: p.stat().st_mtime_ns for p in out.glob("*.npz")} == mtimes

    ply = dirs[1] / f"{dirs[1].name}_vh_clean_2.ply"
    st = ply.stat()
    os.utime(ply, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # same bytes, new mtime
    (dirs[2] / f"{dirs[2].name}.txt").write_bytes(b"sceneType = Kitchen\r\n")  # new size
    third = run(root, out)
    assert third.built == [dirs[1].name, dirs[2].name]
    assert load_cached(cache_path(out, dirs[2].name))["scene_type"] == 14

    other_k = run(root, out, fps_k=K // 2)  # a parameter: the whole cache
    assert other_k.built == [d.name for d in dirs]
    assert len(load_cached(cache_path(out, dirs[0].name))["fps"]) == K // 2


def test_format_version_change_invalidates_everything(scans, tmp_path, monkeypatch):
    root, dirs = scans
    out = tmp_path / "cache"
    run(root, out)
    monkeypatch.setattr(prep, "FORMAT_VERSION", prep.FORMAT_VERSION + 1)
    assert run(root, out).built == [d.name for d in dirs]
    assert json.loads((out / "manifest.json").read_text())["format_version"] == prep.FORMAT_VERSION


def test_two_source_folders_share_one_cache(tmp_path):
    make_scan(tmp_path / "scans", 0)
    make_scan(tmp_path / "scans_test", 1, write_labels=False, scene_type=0)
    run(tmp_path / "scans", tmp_path / "c")
    run(tmp_path / "scans_test", tmp_path / "c")
    m = json.loads((tmp_path / "c" / "manifest.json").read_text())
    assert sorted(m["scans"]) == ["scene0000_00", "scene0001_00"]
    test_scan = load_cached(cache_path(tmp_path / "c", "scene0001_00"))
    assert test_scan["scene_type"] == 0 and (test_scan["sem"] == IGNORE).all()


def test_a_scan_whose_folder_is_gone_leaves_the_cache(tmp_path):
    import shutil

    from benchmark.store.identity import data_fingerprint

    for i in range(3):
        make_scan(tmp_path / "scans", i)
    make_scan(tmp_path / "scans_test", 9, write_labels=False, scene_type=0)
    run(tmp_path / "scans_test", tmp_path / "c")
    run(tmp_path / "scans", tmp_path / "c")
    shutil.rmtree(tmp_path / "scans" / "scene0001_00")  # the dataset made again without it
    report = run(tmp_path / "scans", tmp_path / "c")
    assert report.removed == ["scene0001_00"] and "1 removed" in report.summary()
    assert not cache_path(tmp_path / "c", "scene0001_00").exists()
    m = json.loads((tmp_path / "c" / "manifest.json").read_text())
    assert sorted(m["scans"]) == ["scene0000_00", "scene0002_00", "scene0009_00"], "the other folder's scan stays"
    run(tmp_path / "scans_test", tmp_path / "fresh")
    run(tmp_path / "scans", tmp_path / "fresh")
    assert data_fingerprint(tmp_path / "c") == data_fingerprint(tmp_path / "fresh"), "as a fresh machine's cache"


def test_parallel_workers_give_the_same_files(scans, tmp_path):
    root, dirs = scans
    run(root, tmp_path / "serial")
    report = run(root, tmp_path / "parallel", workers=2)
    assert report.ok and report.built == [d.name for d in dirs]
    for d in dirs:
        a = load_cached(cache_path(tmp_path / "serial", d.name))
        b = load_cached(cache_path(tmp_path / "parallel", d.name))
        for key in ("xyz", "rgb", "sem", "fps"):
            np.testing.assert_array_equal(a[key], b[key])


# --- bad input ----------------------------------------------------------------------------
def _break(d: Path, how: str) -> Path:
    """Damage scan folder ``d``; return the file the error must name."""
    sid = d.name
    ply, labels, txt = d / f"{sid}_vh_clean_2.ply", d / f"{sid}_vh_clean_2.labels.ply", d / f"{sid}.txt"
    if how == "truncated":
        ply.write_bytes(ply.read_bytes()[:-50])
        return ply
    if how == "not_ply":
        ply.write_bytes(b"this is not a mesh\n" * 20)
        return ply
    if how == "label_count":
        labels.write_bytes(ply_with_n_vertices(d, 10))
        return labels
    if how == "unknown_type":
        txt.write_bytes(b"sceneType = Submarine\r\n")
        return txt
    raise AssertionError(how)


def ply_with_n_vertices(d: Path, n: int) -> bytes:
    scan = read_scan(d)
    tmp = d.parent.parent / "_few"  # beside the scans folder, not a scan of it
    write_scan(tmp / d.name, Scan(d.name, scan.xyz[:n], scan.rgb[:n], scan.sem[:n], 1))
    return (tmp / d.name / f"{d.name}_vh_clean_2.labels.ply").read_bytes()


def test_bad_scans_fail_alone_with_one_line_errors(tmp_path):
    root = tmp_path / "scans"
    good = [make_scan(root, i) for i in range(2)]
    ok_test = make_scan(root, 2, write_labels=False, scene_type=0)  # test scan: no labels, no type
    (ok_test / f"{ok_test.name}.txt").write_bytes(b"numDepthFrames = 3\r\n")
    bad = {}
    for i, how in enumerate(["truncated", "not_ply", "label_count", "unknown_type"], start=10):
        d = make_scan(root, i)
        bad[d.name] = (_break(d, how), how)
    nan = make_scan(root, 20)
    xyz = read_scan(nan).xyz
    xyz[3] = [np.nan, 0, np.inf]
    write_scan(nan, Scan(nan.name, xyz, np.zeros_like(xyz, np.uint8), np.full(len(xyz), IGNORE), 2))
    bad[nan.name] = (nan / f"{nan.name}_vh_clean_2.ply", "non-finite")
    empty = make_scan(root, 21, n=0)
    bad[empty.name] = (empty / f"{empty.name}_vh_clean_2.ply", "empty")

    out = tmp_path / "cache"
    report = run(root, out)
    assert report.built == sorted([d.name for d in good] + [ok_test.name])
    assert set(report.failed) == set(bad)
    cause = {"truncated": "not a readable PLY", "not_ply": "not a readable PLY", "label_count": "labelled vertices",
             "unknown_type": "unknown scene type", "non-finite": "non-finite", "empty": "empty cloud"}
    manifest = json.loads((out / "manifest.json").read_text())["scans"]
    for sid, (path, how) in bad.items():
        msg = report.failed[sid]
        assert "\n" not in msg and "Traceback" not in msg and str(path) in msg and cause[how] in msg, msg
        assert manifest[sid]["status"] == "failed" and manifest[sid]["error"] == msg
        assert not cache_path(out, sid).exists()
    t = load_cached(cache_path(out, ok_test.name))
    assert t["scene_type"] == 0 and (t["sem"] == IGNORE).all()
    assert f"{len(bad)} failed" in report.summary()


def test_a_scan_that_breaks_later_loses_its_stale_cache(scans, tmp_path):
    root, dirs = scans
    out = tmp_path / "cache"
    run(root, out)
    _break(dirs[0], "truncated")
    report = run(root, out)
    assert list(report.failed) == [dirs[0].name] and not cache_path(out, dirs[0].name).exists()
    assert report.skipped == [d.name for d in dirs[1:]]


def test_bad_arguments(tmp_path):
    with pytest.raises(PrepareError, match="not a directory"):
        prepare(tmp_path / "nope", tmp_path / "c")
    (tmp_path / "empty").mkdir()
    with pytest.raises(PrepareError, match="no scan folders"):
        prepare(tmp_path / "empty", tmp_path / "c")

def test_concurrent_prepare_waits_or_refuses(tmp_path):
    make_scan(tmp_path / "scans", 0)
    (tmp_path / "c").mkdir()
    held = prep._lock(tmp_path / "c", wait=False)  # as if another prepare were running
    try:
        with pytest.raises(PrepareError, match="another prepare"):
            run(tmp_path / "scans", tmp_path / "c", wait=False)
        result = {}
        waiter = threading.Thread(target=lambda: result.update(r=run(tmp_path / "scans", tmp_path / "c")))
        waiter.start()
        time.sleep(0.3)
        assert waiter.is_alive() and not cache_path(tmp_path / "c", "scene0000_00").exists()
    finally:
        held.close()
    waiter.join(timeout=30)
    assert result["r"].built == ["scene0000_00"]


# --- corrupt cache files ------------------------------------------------------------------
def _corrupt(path: Path, how: str) -> None:
    data = path.read_bytes()
    if how == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif how == "flipped_byte":  # inside the xyz payload: only zip's CRC can tell
        mid = data.index(b"xyz.npy") + 400
        path.write_bytes(data[:mid] + bytes([data[mid] ^ 0xFF]) + data[mid + 1:])
    elif how == "garbage":
        path.write_bytes(b"\x00" * 100)
    elif how in ("wrong_dtype", "missing_key", "bad_fps", "pickled"):
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        if how == "wrong_dtype":
            arrays["xyz"] = arrays["xyz"].astype(np.float64)
        elif how == "missing_key":
            del arrays["sem"]
        elif how == "bad_fps":
            arrays["fps"][1] = arrays["fps"][0]
        else:
            arrays["fingerprint"] = np.array([{"a": 1}], dtype=object)
        with open(path, "wb") as f:
            np.savez(f, **arrays)
    else:
        raise AssertionError(how)


@pytest.mark.parametrize("how", ["truncated", "flipped_byte", "garbage", "wrong_dtype", "missing_key",
                                 "bad_fps", "pickled"])
def test_corrupt_cache_is_detected_and_rebuilt(scans, tmp_path, how):
    root, dirs = scans
    out = tmp_path / "cache"
    run(root, out)
    path = cache_path(out, dirs[1].name)
    good = load_cached(path)
    _corrupt(path, how)
    with pytest.raises(CacheError) as e:
        load_cached(path)
    assert str(path) in str(e.value) and "\n" not in str(e.value)
    report = run(root, out)
    assert report.built == [dirs[1].name] and list(report.corrupt) == [dirs[1].name]
    np.testing.assert_array_equal(load_cached(path)["xyz"], good["xyz"])


# --- a killed run -------------------------------------------------------------------------
KILLED_RUN = """
import os, sys, time
import datamodules.prepare as p
real_replace = os.replace
def slow_replace(src, dst):  # widen the window in which the kill can land mid-write
    time.sleep(0.15)
    real_replace(src, dst)
p.os.replace = slow_replace
p.prepare(sys.argv[1], sys.argv[2], workers=1, fps_k=256, progress=False)
"""


def test_killed_run_leaves_whole_files_and_resumes(tmp_path):
    root, out = tmp_path / "scans", tmp_path / "cache"
    names = [make_scan(root, i, n=400).name for i in range(20)]
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, "-c", KILLED_RUN, str(root), str(out)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    try:
        # kill once 3 files are done and the next is half written (its temporary file exists)
        while len(list(out.glob("*.npz"))) < 3 or not list(out.glob(".*.tmp")):
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() < deadline, "prepare produced no cache files"
            time.sleep(0.01)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    done = sorted(p.stem for p in out.glob("*.npz"))
    assert 3 <= len(done) < len(names) and list(out.glob(".*.tmp"))
    for sid in done:  # every file under a final name is whole
        load_cached(cache_path(out, sid))

    report = run(root, out)
    assert report.ok and report.skipped == done
    assert report.built == sorted(set(names) - set(done))
    assert not list(out.glob(".*.tmp"))  # the killed run's temporary file is gone
    m = json.loads((out / "manifest.json").read_text())
    assert sorted(m["scans"]) == names and all(e["status"] == "ok" for e in m["scans"].values())

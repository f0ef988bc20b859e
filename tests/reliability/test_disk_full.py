"""A full disk while `prepare` writes the cache: one clear line, and every previous file intact.

Two ways to fill the disk: a real 256 KiB tmpfs under the cache (where this process may mount
one: root on Linux) and a patched write that fails with ENOSPC half-way, as a full disk does.
The checkpoint case runs in a real `fit` (test_fit_faults.py).
"""
from __future__ import annotations

import errno
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

import datamodules.prepare as prep
from benchmark.cli import main
from datamodules.prepare import cache_path, load_cached
from tests.datamodules.test_prepare import make_scan

SCANS = 4


def _snapshot(out: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(out.iterdir()) if not p.name.startswith(".")}


def _touch_sources(root: Path) -> None:
    """New mtimes, same bytes: every cache file is stale and must be rewritten."""
    for ply in root.glob("*/*_vh_clean_2.ply"):
        st = ply.stat()
        os.utime(ply, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))


def _fill(out: Path) -> None:
    with open(out / "filler", "wb", buffering=0) as f:
        try:
            while True:
                f.write(b"\0" * 4096)
        except OSError as e:
            assert e.errno == errno.ENOSPC


@pytest.fixture
def small_tmpfs(tmp_path):
    mnt = tmp_path / "cache"
    mnt.mkdir()
    try:
        subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mnt)], check=True,
                       capture_output=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True, timeout=10, check=False)


def _prepare_cli(root: Path, out: Path, capsys) -> tuple[int, str]:
    with pytest.raises(SystemExit) as e:
        main(["prepare", "--scans", str(root), "--out", str(out), "--workers", "1"])
    return e.value.code, capsys.readouterr().err


def _check_full_disk_run(code: int, err: str, out: Path, before: dict[str, bytes]) -> None:
    assert code == 2, err
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith("\rprepare") and "scan/s]" not in ln]
    assert len(lines) == 1 and lines[0].startswith("scenebench: error:") and "Traceback" not in err, err
    assert "No space left on device" in lines[0] and "manifest.json" in lines[0], lines[0]
    after = _snapshot(out)
    after.pop("filler", None)
    assert after == before, "every previous cache file and the manifest are intact"
    assert not list(out.glob(".*.tmp")), "no partial file left behind"


def test_full_tmpfs_during_prepare(tmp_path, small_tmpfs, capsys, monkeypatch):
    root, out = tmp_path / "scans", small_tmpfs
    for i in range(SCANS):
        make_scan(root, i)
    assert _prepare_cli(root, out, capsys)[0] == 0
    before = _snapshot(out)
    _touch_sources(root)
    _fill(out)
    _check_full_disk_run(*_prepare_cli(root, out, capsys), out, before)

    (out / "filler").unlink()  # space again: the same command finishes the job
    assert _prepare_cli(root, out, capsys)[0] == 0
    assert all(load_cached(cache_path(out, d.name)) for d in root.iterdir())


def test_enospc_half_way_through_a_write(tmp_path, capsys, monkeypatch):
    root, out = tmp_path / "scans", tmp_path / "cache"
    for i in range(SCANS):
        make_scan(root, i)
    assert _prepare_cli(root, out, capsys)[0] == 0
    before = _snapshot(out)
    _touch_sources(root)

    real_write = Path.write_text

    def full_savez(f, **arrays):
        f.write(b"PK\x03\x04" + b"\0" * 512)
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    def full_write_text(self, data, *a, **k):
        real_write(self, data[: len(data) // 2], *a, **k)
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    with monkeypatch.context() as m:
        m.setattr(np, "savez", full_savez)
        m.setattr(Path, "write_text", full_write_text)
        _check_full_disk_run(*_prepare_cli(root, out, capsys), out, before)

    # only the cache files fail: each scan is reported, its previous file kept, the run goes on
    with monkeypatch.context() as m:
        m.setattr(np, "savez", full_savez)
        report = prep.prepare(root, out, workers=1, progress=False)
    assert sorted(report.failed) == sorted(d.name for d in root.iterdir())
    assert all("No space left on device" in msg and "\n" not in msg for msg in report.failed.values())
    after = _snapshot(out)
    assert {k: v for k, v in after.items() if k.endswith(".npz")} == \
        {k: v for k, v in before.items() if k.endswith(".npz")}
    assert not list(out.glob(".*.tmp"))

    report = prep.prepare(root, out, workers=1, progress=False)
    assert report.ok and len(report.built) == SCANS


@pytest.mark.parametrize("how", ["tmpfs", "patched"])
def test_full_disk_during_a_checkpoint_write_keeps_the_previous_one(request, tmp_path, how):
    """The checkpoint writer `scenebench fit` installs (test_fit_faults.py kills it mid-write)."""
    import torch

    from benchmark.train.checkpoints import AtomicCheckpointIO
    from tests.reliability.faults import install

    folder = request.getfixturevalue("small_tmpfs") if how == "tmpfs" else tmp_path / "run"
    folder.mkdir(exist_ok=True)
    io, path = AtomicCheckpointIO(), folder / "last.ckpt"
    io.save_checkpoint({"epoch": 0, "state_dict": {"w": torch.zeros(4096)}}, path)
    before = path.read_bytes()
    undo = _fill(folder) if how == "tmpfs" else install(folder, "full")
    try:
        with pytest.raises(OSError) as e:
            io.save_checkpoint({"epoch": 1, "state_dict": {"w": torch.ones(4096)}}, path)
    finally:
        if undo:
            undo()
    assert e.value.errno == errno.ENOSPC and "last.ckpt" in str(e.value.filename)
    assert path.read_bytes() == before
    assert sorted(p.name for p in folder.iterdir()) == sorted(["last.ckpt"] + (["filler"] if how == "tmpfs" else []))
    assert io.load_checkpoint(path)["epoch"] == 0

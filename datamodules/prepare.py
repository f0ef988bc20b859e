"""Scan folders -> one ``.npz`` cache file per scan, in parallel, atomic, resumable, fingerprinted.

Cache file ``<out>/<scene_id>.npz`` (numpy ``savez``, read with ``allow_pickle=False``):

    xyz          float32 (N, 3)  metres, axis-aligned (datamodules.scannet.read_scan)
    rgb          uint8   (N, 3)
    sem          int16   (N,)    semantic train ids 0..19, IGNORE (-100) for the rest
    scene_type   int64   ()      ScanNet id 1..21, 0 when unknown (test scans)
    fps          int64   (K,)    farthest-point order of the first K = min(fps_k, N) points,
                                 starting at point 0: every sparsity level is a prefix of it
    fingerprint  str     ()      JSON: format version, parameters, size and mtime of each source

Each cache file carries its own fingerprint, so a re-run skips a scan exactly when its file is
valid and was built from the same sources with the same parameters, even when a killed run
never got to write the manifest. ``<out>/manifest.json`` is the human- and script-readable
summary: format version, parameters, and per scan its status, sources, error and ``digest`` (a
hash of the cached arrays: what the data fingerprint of a run is made of, so that two datasets
whose scans merely have the same sizes are not taken for one).

Files are written to a temporary name in ``out`` and moved into place with ``os.replace``, so a
killed run leaves whole files or none (leftover temporaries are removed by the next run). A scan
whose folder is gone from the scans folder being prepared leaves the cache and the manifest with
it: otherwise a dataset made again with other settings (or a ScanNet folder with scans removed)
would keep training on the old scans, and its data fingerprint would differ from a fresh
machine's. Bump
``FORMAT_VERSION`` whenever the layout or the reader's output changes: it invalidates every file.
"""
from __future__ import annotations

import hashlib
import json
import multiprocessing
import os
import sys
import time
import zipfile
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from datamodules.errors import CacheError, PrepareError
from datamodules.scannet import (
    IGNORE,
    NUM_SCENE_TYPES,
    NUM_SEMANTIC_CLASSES,
    ScanError,
    read_scan,
    scan_files,
)

FORMAT_VERSION = 1
FPS_K = 16384  # the largest point count of the sparsity study
MANIFEST = "manifest.json"
_LOCK = ".prepare.lock"
_MANIFEST_EVERY_S = 2.0  # the per-file fingerprints make the manifest a summary, not the record


@dataclass
class PrepareReport:
    out_dir: Path
    built: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)  # valid cache with matching fingerprint
    failed: dict[str, str] = field(default_factory=dict)  # scene id -> one-line error
    corrupt: dict[str, str] = field(default_factory=dict)  # scene id -> why its old cache was rebuilt
    removed: list[str] = field(default_factory=list)  # cached scans whose folder is gone from the source

    @property
    def ok(self) -> bool:
        return not self.failed

    def summary(self) -> str:
        n = len(self.built) + len(self.skipped) + len(self.failed)
        lines = [(f"prepared {n} scans into {self.out_dir}: {len(self.built)} built, "
                  f"{len(self.skipped)} up to date, {len(self.failed)} failed"
                  + (f", {len(self.removed)} removed (their folders are gone)" if self.removed else ""))]
        lines += [f"  rebuilt corrupt cache: {msg}" for msg in self.corrupt.values()]
        lines += [f"  failed: {msg}" for msg in self.failed.values()]
        return "\n".join(lines)


def cache_path(out_dir: str | Path, scene_id: str) -> Path:
    return Path(out_dir) / f"{scene_id}.npz"


def _tmp_name(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


def source_fingerprint(scan_dir: str | Path) -> dict:
    """Size and mtime (ns) of each source file of a scan; ``None`` for a missing one."""
    out = {}
    for key, path in scan_files(Path(scan_dir)).items():
        try:
            st = path.stat()
        except FileNotFoundError:
            out[key] = None
        else:
            out[key] = {"file": path.name, "size": st.st_size, "mtime_ns": st.st_mtime_ns}
    return out


def _fingerprint(scan_dir: str | Path, params: dict) -> dict:
    return {"format_version": FORMAT_VERSION, "params": params, "sources": source_fingerprint(scan_dir)}


# --- reading and validating one cache file ------------------------------------------------
_EXPECTED = {"xyz": np.float32, "rgb": np.uint8, "sem": np.int16, "scene_type": np.int64,
             "fps": np.int64, "fingerprint": np.str_}


def load_cached(path: str | Path) -> dict:
    """Read and validate one cache file; raise :class:`CacheError` naming it on any defect.

    Returns the arrays of the module docstring, ``scene_type`` as int, ``fingerprint`` as dict
    and ``scene_id`` (the file's stem). Every array is read in full, so zip's CRC check runs.
    """
    path = Path(path)
    try:
        with open(path, "rb") as f:
            magic = f.read(4)
        if magic != b"PK\x03\x04":  # else np.load would try, and refuse, to unpickle it
            raise CacheError(f"{path}: not an .npz cache file (no zip header)")
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except CacheError:
        raise
    except FileNotFoundError:
        raise CacheError(f"{path}: missing cache file") from None
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as e:
        raise CacheError(f"{path}: unreadable cache file ({type(e).__name__}: {e})") from None

    def bad(cause: str) -> CacheError:
        return CacheError(f"{path}: invalid cache file ({cause})")

    missing = sorted(set(_EXPECTED) - set(data))
    extra = sorted(set(data) - set(_EXPECTED))
    if missing or extra:
        raise bad(f"missing keys {missing}, unexpected keys {extra}")
    for key, dtype in _EXPECTED.items():
        if data[key].dtype.type is not dtype:
            raise bad(f"{key} has dtype {data[key].dtype}, expected {np.dtype(dtype).name}")
    xyz, rgb, sem, fps = data["xyz"], data["rgb"], data["sem"], data["fps"]
    n = len(xyz)
    if xyz.ndim != 2 or xyz.shape[1] != 3 or n == 0:
        raise bad(f"xyz has shape {xyz.shape}, expected (N, 3) with N > 0")
    if rgb.shape != (n, 3) or sem.shape != (n,):
        raise bad(f"rgb {rgb.shape} / sem {sem.shape} do not match {n} points")
    if data["scene_type"].shape != () or data["fingerprint"].shape != ():
        raise bad("scene_type and fingerprint must be scalars")
    if not np.isfinite(xyz).all():
        raise bad("non-finite coordinates")
    if ((sem != IGNORE) & ((sem < 0) | (sem >= NUM_SEMANTIC_CLASSES))).any():
        raise bad("semantic ids outside 0..19 and IGNORE")
    scene_type = int(data["scene_type"])
    if not 0 <= scene_type <= NUM_SCENE_TYPES:
        raise bad(f"scene_type {scene_type} outside 0..{NUM_SCENE_TYPES}")
    if fps.ndim != 1 or not 1 <= len(fps) <= n or fps.min() < 0 or fps.max() >= n:
        raise bad(f"fps order of shape {fps.shape} is not a list of indices into {n} points")
    if len(np.unique(fps)) != len(fps):
        raise bad("fps order repeats an index")
    try:
        fingerprint = json.loads(str(data["fingerprint"]))
    except ValueError:
        raise bad("fingerprint is not JSON") from None
    if not isinstance(fingerprint, dict) or fingerprint.get("format_version") != FORMAT_VERSION:
        raise bad(f"format version is not {FORMAT_VERSION}")
    data["scene_type"], data["fingerprint"], data["scene_id"] = scene_type, fingerprint, path.stem
    return data


def _write_npz_atomic(path: Path, arrays: dict) -> None:
    # No fsync: os.replace is atomic against a killed process; after a power loss a damaged
    # file fails load_cached and is rebuilt.
    tmp = _tmp_name(path)
    try:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
        os.replace(tmp, path)
    except BaseException as e:
        _failed_write(e, tmp)
        raise


def write_text_atomic(path: Path, text: str) -> None:
    """``path`` holds ``text`` or what it held before, never a part (a kill between write and rename)."""
    tmp = _tmp_name(path)
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    except BaseException as e:
        _failed_write(e, tmp)
        raise


def _write_json_atomic(path: Path, obj: dict) -> None:
    write_text_atomic(path, json.dumps(obj, indent=1, sort_keys=True) + "\n")


def _failed_write(e: BaseException, tmp: Path) -> None:
    tmp.unlink(missing_ok=True)
    if isinstance(e, OSError) and e.filename is None:  # a failed write() names no file: say which
        e.filename = str(tmp)


# --- one scan (_build runs in a worker process: top level, so that 'spawn' can pickle it) --
def _one_line(e: BaseException) -> str:
    return (str(e).strip().splitlines() or [""])[0]


def content_digest(arrays: dict) -> str:
    """Hash of a cached scan's content (points, colours, labels, type, FPS order)."""
    h = hashlib.sha256()
    for k in ("xyz", "rgb", "sem", "scene_type", "fps"):
        h.update(np.ascontiguousarray(arrays[k]).tobytes())
    return h.hexdigest()[:16]


def _check(scan_dir: Path, out_dir: Path, params: dict) -> tuple[str, dict, dict | None]:
    """(scene id, manifest entry, fingerprint): the entry's status is 'ok' when the cache is up to
    date, absent when the scan must be built, 'failed' when its sources cannot even be listed."""
    sid = scan_dir.name
    entry: dict = {"dir": os.path.abspath(scan_dir)}
    try:
        fp = _fingerprint(scan_dir, params)  # before reading: an edit during the read shows next time
    except OSError as e:
        entry.update(status="failed", error=f"{scan_dir}: cannot list the scan's files ({e.strerror or e})")
        return sid, entry, None
    entry["sources"] = fp["sources"]
    path = cache_path(out_dir, sid)
    if path.exists():
        try:
            cached = load_cached(path)
        except CacheError as e:
            entry["replaced_corrupt"] = _one_line(e)
        else:
            if cached["fingerprint"] == fp:
                entry.update(status="ok", points=len(cached["xyz"]), fps=len(cached["fps"]),
                             scene_type=cached["scene_type"], digest=content_digest(cached))
    return sid, entry, fp


def _build(scan_dir: str, out_dir: str, params: dict, fp: dict, entry: dict) -> tuple[str, dict]:
    """(scene id, manifest entry with status 'ok' or 'failed'); never raises for bad input."""
    sid = Path(scan_dir).name
    path = cache_path(out_dir, sid)
    from datamodules.sampling import fps_order  # torch: only where a scan is built, not where a cache is checked

    try:
        scan = read_scan(scan_dir)
        order = fps_order(scan.xyz, params["fps_k"], start=params["fps_start"])
        arrays = {"xyz": scan.xyz.astype(np.float32, copy=False), "rgb": scan.rgb.astype(np.uint8, copy=False),
                  "sem": scan.sem.astype(np.int16), "scene_type": np.int64(scan.scene_type),
                  "fps": order.astype(np.int64, copy=False)}
        _write_npz_atomic(path, {**arrays, "fingerprint": np.str_(json.dumps(fp))})
    except ScanError as e:
        error = _one_line(e)
    except OSError as e:
        # Disk full and the like: the scan is fine, so its previous file stays (the manifest marks
        # it failed, so nothing reads it, and the next run rebuilds it).
        return sid, {**entry, "status": "failed", "error": f"{scan_dir}: {type(e).__name__}: {_one_line(e)}"}
    except Exception as e:  # noqa: BLE001 - a bug in one scan must not stop the others
        error = f"{scan_dir}: {type(e).__name__}: {_one_line(e)}"
    else:
        return sid, {**entry, "status": "ok", "points": len(scan.xyz), "fps": len(order),
                     "scene_type": scan.scene_type, "digest": content_digest(arrays)}
    path.unlink(missing_ok=True)  # a stale cache of a now-broken scan must not be used
    return sid, {**entry, "status": "failed", "error": error}


def _init_worker() -> None:
    import torch

    torch.set_num_threads(1)  # one process per core


# --- the whole directory ------------------------------------------------------------------
def _lock(out_dir: Path, wait: bool):
    """Exclusive lock on the cache folder, released by the kernel even when its holder is killed.

    Two prepares on one cache (say, the local rank 0 of two nodes on a shared file system) run
    one after the other; the second then finds everything up to date.
    """
    f = open(out_dir / _LOCK, "a")  # noqa: SIM115 - held open for as long as the lock
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: no protection against concurrent runs
        return f
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        if not wait:
            f.close()
            raise PrepareError(f"{out_dir}: another prepare is writing this cache") from None
        print(f"prepare: waiting for another prepare to finish with {out_dir}", file=sys.stderr)
        fcntl.flock(f, fcntl.LOCK_EX)
    return f


def _read_manifest(out_dir: Path) -> dict:
    try:
        m = json.loads((out_dir / MANIFEST).read_text())
    except (OSError, ValueError):
        return {}
    return m if isinstance(m, dict) and isinstance(m.get("scans"), dict) else {}


def _mp_context():
    """'forkserver' with this module preloaded where there is one, else 'spawn'.

    Never plain 'fork': forking a process whose torch thread pools run can deadlock. The fork
    server imports numpy, torch and plyfile once (~1.5 s of CPU) and forks each worker from that
    clean state, where 'spawn' pays the imports again in every worker.
    """
    if "forkserver" in multiprocessing.get_all_start_methods():
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload([__name__])
        return ctx
    return multiprocessing.get_context("spawn")  # pragma: no cover - Windows


def _built(jobs: list[tuple[Path, dict, dict]], out_dir: Path, params: dict, workers: int):
    """Build each (scan dir, fingerprint, entry); yield (scene id, entry) as scans finish."""
    if workers <= 1 or len(jobs) <= 1:
        for d, fp, entry in jobs:
            yield _build(str(d), str(out_dir), params, fp, entry)
        return
    with ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=_mp_context(),
                             initializer=_init_worker) as pool:
        futures = {pool.submit(_build, str(d), str(out_dir), params, fp, entry): (d, entry)
                   for d, fp, entry in jobs}
        try:
            for fut in as_completed(futures):
                d, entry = futures[fut]
                try:
                    yield fut.result()
                except BrokenProcessPool:
                    yield d.name, {**entry, "status": "failed",
                                   "error": f"{d}: a worker process died; run prepare again"}
        except BaseException:
            for fut in futures:
                fut.cancel()
            raise


def prepare(scans_dir: str | Path, out_dir: str | Path, workers: int | None = None,
            fps_k: int = FPS_K, progress: bool = True, wait: bool = True) -> PrepareReport:
    """Cache every scan folder of ``scans_dir`` into ``out_dir``; see the module docstring.

    Bad scans do not stop the others: each is reported with a one-line error in the returned
    :class:`PrepareReport` and in the manifest. Raises :class:`PrepareError` only for bad
    arguments: no scans, or (with ``wait=False``) another prepare holding ``out_dir``; with
    ``wait=True`` it waits for that one to finish.
    """
    from tqdm import tqdm

    scans_dir, out_dir = Path(scans_dir), Path(out_dir)
    if not scans_dir.is_dir():
        raise PrepareError(f"{scans_dir}: not a directory")
    todo = sorted(p for p in scans_dir.iterdir() if p.is_dir() and not p.name.startswith("."))
    if not todo:
        raise PrepareError(f"{scans_dir}: no scan folders")
    if fps_k < 1:
        raise PrepareError(f"fps_k must be positive, got {fps_k}")
    workers = max(1, int(workers or os.cpu_count() or 1))
    out_dir.mkdir(parents=True, exist_ok=True)
    lock = _lock(out_dir, wait)
    try:
        for tmp in out_dir.glob(".*.tmp"):  # left by a killed run; the lock says none is live
            tmp.unlink(missing_ok=True)
        params = {"fps_k": int(fps_k), "fps_start": 0}
        old = _read_manifest(out_dir)
        same = old.get("format_version") == FORMAT_VERSION and old.get("params") == params
        # Scans of other source folders (scans/ and scans_test/ share one cache) stay listed,
        # unless the format or the parameters changed: then their files are invalid too.
        scans = dict(old["scans"]) if same else {}
        names = {d.name for d in todo}
        if old and not same:
            for sid in set(old["scans"]) - names:
                cache_path(out_dir, sid).unlink(missing_ok=True)
        report = PrepareReport(out_dir)
        here = os.path.abspath(scans_dir)
        for sid in sorted(scans):
            if sid not in names and os.path.dirname(scans[sid].get("dir") or "") == here:
                del scans[sid]
                cache_path(out_dir, sid).unlink(missing_ok=True)
                report.removed.append(sid)
        manifest = {"format_version": FORMAT_VERSION, "params": params, "scans": scans}
        last_write = time.monotonic()

        def record(sid: str, entry: dict, status: str) -> None:
            nonlocal last_write
            scans[sid] = entry
            if status == "failed":
                report.failed[sid] = entry["error"]
            else:
                (report.built if status == "built" else report.skipped).append(sid)
            if "replaced_corrupt" in entry:
                report.corrupt[sid] = entry["replaced_corrupt"]
            if bar is not None:
                bar.update()
            if time.monotonic() - last_write > _MANIFEST_EVERY_S:
                _write_json_atomic(out_dir / MANIFEST, manifest)
                last_write = time.monotonic()

        bar = None
        try:
            # Checks run here (a few ms each): a run with everything cached starts no processes,
            # and shows no progress bar (every runner and run checks the cache before it starts).
            jobs = []
            for d in todo:
                sid, entry, fp = _check(d, out_dir, params)
                if "status" in entry:
                    record(sid, entry, "skipped" if entry["status"] == "ok" else "failed")
                else:
                    jobs.append((d, fp, entry))
            if jobs:
                bar = tqdm(total=len(jobs), desc="prepare", unit="scan", file=sys.stderr, disable=not progress)
            for sid, entry in _built(jobs, out_dir, params, workers):
                record(sid, entry, "built" if entry["status"] == "ok" else "failed")
        finally:
            if bar is not None:
                bar.close()
            _write_json_atomic(out_dir / MANIFEST, manifest)
        report.built.sort()
        report.skipped.sort()
        report.failed = dict(sorted(report.failed.items()))
        return report
    finally:
        lock.close()

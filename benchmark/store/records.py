"""Run records: every finished run as one file under ``results/<profile>/records/``, from which any
store is rebuilt (``scenebench import``), so that a run outlives the machine and the store it was
trained in.

Layout: ``records/<experiment>/<row>/seed<k>-<run_key>.json.gz``, one a run key (the newest FINISHED
run of the key: a superseded retry of the same key never becomes a second record). A record is
written once, by the report of its experiment (and by a runner that stops at its deadline), and
never rewritten: the bytes of a committed record do not change.

A record is gzip'd JSON (a quick run logs some 400 metric keys an epoch: 1.5 MB of JSON in
mlflow-export-import's layout, a few hundred KB of columnar text here, and a tenth of that
compressed)::

    {"format": "scenebench-run-record", "version": 1, "experiment", "run_name", "run_key", "profile",
     "source_run_id", "start_time", "end_time" (ms), "params": {k: v}, "tags": {k: v},
     "metrics": {key: {"step": [...], "value": [...], "timestamp": [...]}},
     "artifacts": {path: {"sha256", "size", and one of: "text" | "base64" | "same_as" | "figure"}}}

Artifacts are the run's small files (predictions, configs, figures; checkpoints never enter MLflow).
The same bytes are not stored twice: a file that ``results/<profile>/predictions/`` holds already is
``same_as`` that path; a larger one (a predictions file of a run recorded before its report wrote
predictions/: a runner stopped at its deadline) goes to ``records/blobs/<sha256>.gz`` and is
``same_as`` that, and a report drops a blob once predictions/ holds its bytes (``prune_blobs``), as
it keeps one before it replaces such a file (``keep_bytes``); the import finds bytes by their
sha256 wherever they are. A confusion-matrix PNG that re-renders byte for byte from the run's own
predictions file is a ``figure`` (``{"of": "predictions.csv", "title": ...}``) drawn again at
import; anything else is embedded. Every artifact carries its sha256, which the import checks.

The import (:func:`import_records`) checks a whole record, artifacts included, before it writes
anything; a run whose key the store holds FINISHED already is skipped; a run that fails half-way
into the store is deleted there. MLflow gives the imported run a new run id, so the reports name
runs by their run key.
"""
from __future__ import annotations

import base64
import gzip
import hashlib
import json
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path

from benchmark.store import tracking

FORMAT, VERSION = "scenebench-run-record", 1
FOLDER, BLOBS = "records", "blobs"
IMPORTED_FROM = "imported.source_run_id"  # tag of an imported run: the id it had in the store it was trained in
FIGURE_TITLE = "figure_title."  # tag prefix: a figure's title (benchmark.train.baselines), to draw it again
_CONFUSION = re.compile(r"^confusion(?P<suffix>.*?)(?P<test>_test)?\.png$")
_SAFE = re.compile(r"[^A-Za-z0-9_.@+=-]")


class RecordError(ValueError):
    """A record that cannot be imported: malformed, truncated, foreign, or its bytes do not check."""


def folder(out_dir: Path) -> Path:
    return Path(out_dir) / FOLDER


def record_path(out_dir: Path, experiment: str, row: str, seed, run_key: str) -> Path:
    return folder(out_dir) / _SAFE.sub("_", experiment) / _SAFE.sub("_", row) / f"seed{seed}-{run_key}.json.gz"


def file_bytes(path: Path) -> bytes:
    """The CSV's bytes of a predictions file (gzip'd or not): what MLflow's artifact holds."""
    data = Path(path).read_bytes()
    return gzip.decompress(data) if str(path).endswith(".gz") else data


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def confusion_source(name: str) -> str | None:
    """The predictions file a confusion PNG was drawn from (``confusion_last.png`` ->
    ``predictions_last.csv``, ``confusion_test.png`` -> ``test_predictions.csv``), or None."""
    m = _CONFUSION.match(name)
    if m is None:
        return None
    return f"{'test_' if m['test'] else ''}predictions{m['suffix']}.csv"


def draw_confusion(csv: bytes, title: str | None) -> bytes:
    """The confusion PNG of a predictions file (its scans with a known type), as a run draws it."""
    import io

    import numpy as np
    import pandas as pd

    from datamodules.scannet import NUM_SCENE_TYPES
    from models.metrics import plot_confusion

    p = pd.read_csv(io.BytesIO(csv))
    p = p[p["target"] > 0]
    cm = np.zeros((NUM_SCENE_TYPES, NUM_SCENE_TYPES), dtype=np.int64)
    np.add.at(cm, (p["target"].to_numpy() - 1, p["prediction"].to_numpy() - 1), 1)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "confusion.png"
        plot_confusion(cm, out, title=title)
        return out.read_bytes()


# --- writing ---------------------------------------------------------------------------------------
BLOB_MIN = 16 * 1024  # bytes: a larger artifact that predictions/ does not hold goes to records/blobs/


def _predictions_index(out_dir: Path) -> dict[str, str]:
    """sha256 of the CSV -> path (relative to ``out_dir``) of every file under ``predictions/``."""
    root = Path(out_dir) / "predictions"
    if not root.is_dir():
        return {}
    return {_sha(file_bytes(p)): p.relative_to(out_dir).as_posix() for p in sorted(root.rglob("seed*.csv*"))}


def _blob_path(out_dir: Path, sha: str) -> Path:
    return folder(out_dir) / BLOBS / f"{sha}.gz"


def _write_blob(out_dir: Path, data: bytes) -> str:
    """``data`` under records/blobs/ (once: named by its sha256); its path relative to ``out_dir``."""
    from benchmark.store.files import atomic_write

    path = _blob_path(out_dir, _sha(data))
    if not path.exists():
        atomic_write(path, lambda t: t.write_bytes(gzip.compress(data, compresslevel=9, mtime=0)))
    return path.relative_to(out_dir).as_posix()


def prune_blobs(out_dir: Path) -> int:
    """Drop the blobs whose bytes predictions/ now holds (a report has written them there)."""
    root = folder(out_dir) / BLOBS
    if not root.is_dir():
        return 0
    index = _predictions_index(out_dir)
    gone = 0
    for blob in root.glob("*.gz"):
        if blob.name[:-3] in index:
            blob.unlink()
            gone += 1
    return gone


def export_run(run, out_dir: Path, index: dict[str, str]) -> dict:
    """A FINISHED MLflow run as a record (module docstring)."""
    c = tracking.client()
    run_id, tags = run.info.run_id, dict(run.data.tags)
    tags.pop(tracking.SUPERSEDED, None)  # of this store's runs: the import marks them again
    run_name = (run.info.run_name or "").removesuffix(tracking.SUPERSEDED_NAME)
    if "mlflow.runName" in tags:
        tags["mlflow.runName"] = run_name
    metrics = {}
    for key in sorted(run.data.metrics):
        hist = c.get_metric_history(run_id, key)
        metrics[key] = {"step": [m.step for m in hist], "value": [m.value for m in hist],
                        "timestamp": [m.timestamp for m in hist]}
    artifacts: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(c.download_artifacts(run_id, "", tmp)) if c.list_artifacts(run_id) else Path(tmp)
        files = {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}
    for name, data in sorted(files.items()):
        entry = {"sha256": _sha(data), "size": len(data)}
        source = confusion_source(Path(name).name)
        title = tags.get(FIGURE_TITLE + Path(name).name)
        if entry["sha256"] in index:
            entry["same_as"] = index[entry["sha256"]]
        elif source is not None and source in files and draw_confusion(files[source], title) == data:
            entry["figure"] = {"of": source, "title": title}
        elif len(data) >= BLOB_MIN:
            entry["same_as"] = _write_blob(out_dir, data)
        else:
            try:
                entry["text"] = data.decode("utf-8")
            except UnicodeDecodeError:
                entry["base64"] = base64.b64encode(data).decode("ascii")
        artifacts[name] = entry
    return {"format": FORMAT, "version": VERSION, "experiment": tags.get(tracking.EXPERIMENT, ""),
            "run_name": run_name, "run_key": tags.get(tracking.RUN_KEY, ""),
            "profile": tags.get(tracking.PROFILE, ""), "source_run_id": run_id,
            "start_time": run.info.start_time, "end_time": run.info.end_time,
            "params": dict(sorted(run.data.params.items())), "tags": dict(sorted(tags.items())),
            "metrics": metrics, "artifacts": artifacts}


def encode(record: dict) -> bytes:
    """The record's bytes: compact JSON, gzip'd without a time stamp (the same record, the same bytes)."""
    text = json.dumps(record, sort_keys=True, separators=(",", ":"), allow_nan=True)
    return gzip.compress(text.encode("utf-8"), compresslevel=9, mtime=0)


def write_records(specs: list, out_dir: Path) -> list[Path]:
    """A record for every FINISHED run of ``specs`` that has none yet (finished or not, an
    experiment's finished runs are all recorded); returns the files written."""
    from benchmark.store.files import atomic_write

    index: dict[str, str] | None = None
    written = []
    with tracking.snapshot():
        for spec in specs:
            run = tracking.finished(spec.experiment, **{tracking.RUN_KEY: spec.run_key})
            if run is None:
                continue
            path = record_path(out_dir, spec.experiment, spec.row, spec.seed, spec.run_key)
            if path.exists():  # written once
                continue
            index = _predictions_index(out_dir) if index is None else index
            data = encode(export_run(run, out_dir, index))
            atomic_write(path, lambda t, d=data: t.write_bytes(d))
            written.append(path)
    return written


def keep_bytes(out_dir: Path, path: Path) -> None:
    """Before ``path`` (a file under predictions/) is replaced or removed: if a record refers to
    its bytes, keep them under records/blobs/ (so that the record still imports)."""
    from benchmark.store.files import atomic_write

    data = file_bytes(path)
    sha = _sha(data)
    blob = _blob_path(out_dir, sha)
    if blob.exists() or sha not in _referenced(out_dir):
        return
    atomic_write(blob, lambda t: t.write_bytes(gzip.compress(data, compresslevel=9, mtime=0)))


_REFERENCED: dict[str, set[str]] = {}


def _referenced(out_dir: Path) -> set[str]:
    """Every sha256 a record of ``out_dir`` refers to by ``same_as`` (read once a process)."""
    key = str(Path(out_dir).resolve())
    if key not in _REFERENCED:
        shas = set()
        for f in sorted(folder(out_dir).rglob("*.json.gz")):
            try:
                rec = json.loads(gzip.decompress(f.read_bytes()))
                shas |= {a["sha256"] for a in rec.get("artifacts", {}).values() if "same_as" in a}
            except (OSError, ValueError, KeyError, TypeError, AttributeError):
                continue  # a broken record is the import's to report
        _REFERENCED[key] = shas
    return _REFERENCED[key]


# --- reading and importing -------------------------------------------------------------------------
@dataclass
class Loaded:
    path: Path
    record: dict
    files: dict[str, bytes]  # artifact path -> its bytes, checked


def _need(rec: dict, key: str, kind, where: str):
    if key not in rec:
        raise RecordError(f"{where}: no {key!r}")
    if not isinstance(rec[key], kind):
        raise RecordError(f"{where}: {key!r} is a {type(rec[key]).__name__}, not a {getattr(kind, '__name__', kind)}")
    return rec[key]


def _blob(out_dir: Path, sha: str, same_as: str, index: dict) -> bytes | None:
    """The bytes with this sha256: the file named (a predictions file or a blob), else any
    predictions file with them (``index``: filled on first need), else the blob of that name."""
    def read(path: Path) -> bytes | None:
        try:
            data = gzip.decompress(path.read_bytes()) if path.parent.name == BLOBS else file_bytes(path)
        except (OSError, EOFError, gzip.BadGzipFile):
            return None
        return data if _sha(data) == sha else None

    path = Path(out_dir) / same_as
    if ".." not in Path(same_as).parts and path.is_file() and (data := read(path)) is not None:
        return data
    if not index:
        index.update(_predictions_index(out_dir) or {"": ""})
    if sha in index and (data := read(Path(out_dir) / index[sha])) is not None:
        return data
    blob = _blob_path(out_dir, sha)
    return read(blob) if blob.is_file() else None


def load_record(path: Path, out_dir: Path, profile: str | None = None, index: dict | None = None) -> Loaded:
    """Read and check a whole record, its artifacts resolved to checked bytes; RecordError says why not.
    ``index``: the predictions/ files by sha256, shared between records (filled on first need)."""
    index = {} if index is None else index
    try:
        raw = gzip.decompress(path.read_bytes())
    except (EOFError, gzip.BadGzipFile, OSError) as e:
        raise RecordError(f"not a complete gzip file ({type(e).__name__}: {e})") from None
    try:
        rec = json.loads(raw)
    except (UnicodeDecodeError, ValueError) as e:
        raise RecordError(f"not JSON ({e})") from None
    if not isinstance(rec, dict) or rec.get("format") != FORMAT:
        raise RecordError(f"not a scenebench run record (format {rec.get('format') if isinstance(rec, dict) else None!r})")
    if rec.get("version") != VERSION:
        raise RecordError(f"record version {rec.get('version')!r}; this scenebench reads version {VERSION}")
    for key, kind in (("experiment", str), ("run_key", str), ("run_name", str), ("start_time", int),
                      ("end_time", int), ("params", dict), ("tags", dict), ("metrics", dict), ("artifacts", dict)):
        _need(rec, key, kind, "record")
    if not rec["experiment"] or not rec["run_key"] or rec["tags"].get(tracking.RUN_KEY) != rec["run_key"]:
        raise RecordError("its run key is missing or differs from its run_key tag")
    if profile is not None and rec["tags"].get(tracking.PROFILE) != profile:
        raise RecordError(f"a run of profile {rec['tags'].get(tracking.PROFILE)!r}, not {profile!r}")
    for k, v in (*rec["params"].items(), *rec["tags"].items()):
        if not isinstance(v, str):
            raise RecordError(f"param or tag {k!r} is not text")
    for key, h in rec["metrics"].items():
        cols = [_need(h, c, list, f"metric {key!r}") if isinstance(h, dict) else None
                for c in ("step", "value", "timestamp")]
        if not isinstance(h, dict) or len({len(c) for c in cols}) != 1 or not cols[0]:
            raise RecordError(f"metric {key!r}: its step, value and timestamp columns differ in length or are empty")
        if not all(isinstance(s, int) for s in cols[0] + cols[2]) or \
                not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in cols[1]):
            raise RecordError(f"metric {key!r}: a step, value or timestamp is not a number")
    files: dict[str, bytes] = {}
    figures = {}
    for name, a in rec["artifacts"].items():
        if not isinstance(a, dict) or not isinstance(a.get("sha256"), str) or Path(name).is_absolute() \
                or ".." in Path(name).parts:
            raise RecordError(f"artifact {name!r} is malformed")
        if "text" in a:
            data = str(a["text"]).encode("utf-8")
        elif "base64" in a:
            try:
                data = base64.b64decode(a["base64"], validate=True)
            except (ValueError, TypeError):
                raise RecordError(f"artifact {name!r}: not base64") from None
        elif "same_as" in a:
            data = _blob(out_dir, a["sha256"], str(a["same_as"]), index)
            if data is None:
                raise RecordError(f"artifact {name!r}: {a['same_as']} does not hold its bytes (sha256 "
                                  f"{a['sha256'][:12]}), nor does any other file under predictions/ or records/blobs/")
        elif "figure" in a and isinstance(a["figure"], dict):
            figures[name] = a
            continue
        else:
            raise RecordError(f"artifact {name!r} has no content")
        if _sha(data) != a["sha256"]:
            raise RecordError(f"artifact {name!r}: its bytes do not match its sha256 (edited or truncated)")
        files[name] = data
    for name, a in figures.items():
        source = a["figure"].get("of")
        if source not in files:
            raise RecordError(f"artifact {name!r}: drawn from {source!r}, which the record does not hold")
        files[name] = draw_confusion(files[source], a["figure"].get("title"))  # derived: drawn again
    return Loaded(path, rec, files)


def _batches(items: list, n: int):
    for i in range(0, len(items), n):
        yield items[i:i + n]


def import_one(loaded: Loaded) -> str:
    """Write one checked record into the store as a FINISHED run; returns its new run id. A failure
    half-way deletes the run it created and raises."""
    from mlflow.entities import Metric, Param, RunTag

    rec, c = loaded.record, tracking.client()
    exp_id = tracking.experiment_id(c, rec["experiment"])
    tags = {**rec["tags"], IMPORTED_FROM: rec.get("source_run_id", "")}
    run_id = c.create_run(exp_id, start_time=rec["start_time"], run_name=rec["run_name"],
                          tags={k: v for k, v in tags.items() if k.startswith("mlflow.")}).info.run_id
    try:
        for batch in _batches([Param(k, v) for k, v in rec["params"].items()], 100):
            c.log_batch(run_id, params=batch)
        for batch in _batches([RunTag(k, str(v)) for k, v in tags.items() if not k.startswith("mlflow.")], 100):
            c.log_batch(run_id, tags=batch)
        points = [Metric(key, float(v), int(t), int(s)) for key, h in rec["metrics"].items()
                  for s, v, t in zip(h["step"], h["value"], h["timestamp"], strict=True)]
        for batch in _batches(points, 1000):
            c.log_batch(run_id, metrics=batch)
        if loaded.files:
            with tempfile.TemporaryDirectory() as tmp:
                for name, data in loaded.files.items():
                    (Path(tmp) / name).parent.mkdir(parents=True, exist_ok=True)
                    (Path(tmp) / name).write_bytes(data)
                c.log_artifacts(run_id, tmp)
        c.set_terminated(run_id, "FINISHED", end_time=rec["end_time"])
    except BaseException:
        try:
            c.set_terminated(run_id, "FAILED")
            c.delete_run(run_id)
        except Exception:  # noqa: BLE001, S110 - the store is gone: the run stays FAILED or RUNNING, never FINISHED
            pass
        raise
    return run_id


@dataclass
class ImportReport:
    imported: int = 0
    skipped: int = 0
    failed: int = 0


def record_files(out_dir: Path) -> list[Path]:
    root = folder(out_dir)
    return sorted(p for p in root.rglob("*.json.gz") if BLOBS not in p.relative_to(root).parts) \
        if root.is_dir() else []


def import_records(out_dir: Path, profile: str | None = None, say=print, warn=None) -> ImportReport:
    """Every record under ``out_dir``/records/ into the current store (module docstring)."""
    import sys

    warn = warn or (lambda line: print(line, file=sys.stderr))
    report, seen = ImportReport(), set()
    experiments: set[str] = set()
    index: dict[str, str] = {}
    for path in record_files(out_dir):
        try:
            loaded = load_record(path, out_dir, profile, index)
        except RecordError as e:
            warn(f"scenebench import: {path}: {e}")
            report.failed += 1
            continue
        rec = loaded.record
        key = (rec["experiment"], rec["run_key"])
        if key in seen or tracking.finished(rec["experiment"], **{tracking.RUN_KEY: rec["run_key"]}) is not None:
            report.skipped += 1
            continue
        try:
            import_one(loaded)
        except Exception as e:  # noqa: BLE001 - one record's fault must not lose the others
            warn(f"scenebench import: {path}: the store refused it ({type(e).__name__}: {str(e)[:200]})")
            report.failed += 1
            continue
        seen.add(key)
        experiments.add(rec["experiment"])
        report.imported += 1
    for name in sorted(experiments):
        tracking.mark_superseded(name)
    say(f"scenebench import: {report.imported} run{'s' * (report.imported != 1)} imported, {report.skipped} "
        f"already in the store, {report.failed} not imported (from {folder(out_dir)}, into "
        f"{tracking.tracking_uri()})")
    return report

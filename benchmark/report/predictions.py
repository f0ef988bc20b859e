"""Every finished run's predictions under results/<profile>/predictions/, so that the tables and
the findings can be recomputed from results/ alone, without the tracking store.

Layout (one file a run, gzip'd without a time stamp, its content byte for byte as MLflow holds
it: ``test_predictions.csv``, the held-out test scans at the best-validation checkpoint, or
``predictions.csv``, the best validation epoch; gzip'd because a quick store's 170-odd files of
1500 test scans are some 50 MB as text, 15 as gzip)::

    predictions/test/<row>/seed<k>.csv.gz                 Table 1 on the held-out test rooms
    predictions/val/<row>/seed<k>.csv.gz                  Table 1, the room-disjoint validation split
    predictions/by_scan/<row>/seed<k>.csv.gz              Table 1 on the by-scan split's own validation
                                                          (the paper's protocol)
    predictions/test/<experiment>/<row>/seed<k>.csv.gz    a study's runs (row: ``model@value``, as in
                                                          MLflow), under val/ where the data has no test

``pandas.read_csv`` reads them as they are; ``file_bytes`` gives the CSV's bytes.

Each report rewrites its experiment's files (``write_predictions``): a row folder is replaced
whole, so a seed that is no longer run leaves no file behind. ``FilesSource`` reads them back in
the shape the findings read from the store (benchmark.report.findings.StoreSource), and
``table1_from_files`` recomputes Table 1's accuracy and mIoU columns from them.
"""
from __future__ import annotations

import gzip
import re
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from benchmark.store import tracking
from benchmark.store.records import file_bytes

BY_SCAN = "table1-by-scan"
# split -> a run's file of it. The test one is benchmark.train.provenance.TEST_PREDICTIONS, not imported:
# provenance brings Lightning and its MLflow logger, and results/ are read without MLflow.
ARTIFACTS = {"test": "test_predictions.csv", "val": "predictions.csv"}
_SEED = re.compile(r"^seed(\d+)\.csv(?:\.gz)?$")  # .csv: the layout before gzip, still read
SUFFIX = ".csv.gz"


def seed_file(row_dir: Path, seed: int) -> Path:
    """A row's file of one seed (the gzip'd name; an older plain ``.csv`` where only that exists)."""
    plain = Path(row_dir) / f"seed{seed}.csv"
    gz = Path(row_dir) / f"seed{seed}{SUFFIX}"
    return plain if plain.is_file() and not gz.is_file() else gz


@dataclass
class Scored:
    """One run as the claims see it: its seed and its predictions on the scans with a known type."""
    seed: int
    predictions: pd.DataFrame  # scene_id, target, prediction (ScanNet ids), target > 0

    @property
    def acc(self) -> float:
        return 100 * float((self.predictions["prediction"] == self.predictions["target"]).mean())


def folder(out_dir: Path, experiment: str, split: str = "val") -> Path:
    """Where an experiment's files of ``split`` (test or val) go (module docstring)."""
    if experiment == BY_SCAN:
        return out_dir / "predictions" / "by_scan"
    if experiment == "table1":
        return out_dir / "predictions" / split
    return out_dir / "predictions" / split / experiment


def has_test(run) -> bool:
    """Whether a run was scored on held-out test scans (its ``test_predictions.csv``)."""
    return "test/acc" in run.data.metrics


def write_predictions(root: Path, runs: dict[str, list], keep: tuple[str, ...] = (), split: str = "val") -> Path:
    """Each row's runs (row -> its finished MLflow runs, one per seed) -> ``root/<row>/seed<k>.csv.gz``
    (``root``: the experiment's ``folder``), their file of ``split``; folders of rows that have no
    file now are removed, except the names in ``keep`` (the studies' folders inside Table 1's).
    A run without that file is named on stdout and left out."""
    from benchmark.store.files import atomic_write

    root.mkdir(parents=True, exist_ok=True)
    for f in root.parent.glob("*.csv"):  # the first layout: a row's first seed, flat in predictions/
        f.unlink()
    client = tracking.client()
    written = set()
    for row, rs in runs.items():
        staged = Path(tempfile.mkdtemp(dir=root, prefix=f".{row}."))
        try:
            for run in rs:
                with tempfile.TemporaryDirectory() as tmp:
                    try:
                        src = client.download_artifacts(run.info.run_id, ARTIFACTS[split], tmp)
                    except Exception as e:  # noqa: BLE001 - a run without predictions is reported, not fatal
                        print(f"scenebench: {row}: no {ARTIFACTS[split]} ({type(e).__name__})")
                        continue
                    dest = staged / f"seed{int(run.data.tags.get('seed', 0))}{SUFFIX}"
                    data = gzip.compress(Path(src).read_bytes(), compresslevel=9, mtime=0)
                    atomic_write(dest, lambda t, d=data: t.write_bytes(d))
            old = root / row
            if old.exists():
                _keep_recorded(root, old, staged)
                shutil.rmtree(old)
            if any(staged.iterdir()):
                staged.chmod(0o755)
                staged.rename(old)
                written.add(row)
        finally:
            shutil.rmtree(staged, ignore_errors=True)
    for d in root.iterdir():
        if d.is_dir() and not d.name.startswith(".") and d.name not in written and d.name not in keep:
            _keep_recorded(root, d, None)
            shutil.rmtree(d)
    return root


def _keep_recorded(root: Path, old: Path, new: Path | None) -> None:
    """Before a row's files are replaced (by ``new``'s) or removed: the bytes a run record refers to
    are kept under records/blobs/ (benchmark/store/records.py), so that every record still imports."""
    from benchmark.store.records import keep_bytes

    profile_dir = next((p.parent for p in root.parents if p.name == "predictions"), None)         if root.name != "predictions" else root.parent
    if profile_dir is None:
        return
    for f in old.iterdir():
        m = _SEED.match(f.name)
        if m is None:
            continue
        replacement = None if new is None else seed_file(new, int(m.group(1)))
        if replacement is None or not replacement.is_file() or file_bytes(replacement) != file_bytes(f):
            keep_bytes(profile_dir, f)


def read_rows(root: Path) -> dict[str, dict[int, pd.DataFrame]]:
    """row -> seed -> its predictions, from one experiment's folder (rows with no file left out)."""
    out: dict[str, dict[int, pd.DataFrame]] = {}
    if not root.is_dir():
        return out
    for d in sorted(root.iterdir()):
        files = sorted((int(m.group(1)), f) for f in d.glob("seed*.csv*") if (m := _SEED.match(f.name))) \
            if d.is_dir() else []
        if files:
            out[d.name] = {seed: pd.read_csv(f) for seed, f in files}
    return out


def _value(label: str):
    """A study row's value as ``run_specs`` gave it (``full`` is no value)."""
    if label == "full":
        return None
    for cast in (int, float):
        try:
            return cast(label)
        except ValueError:
            continue
    return label


class FilesSource:
    """What the findings read, from results/<profile>/predictions/ alone."""

    def __init__(self, out_dir: Path):
        self.out_dir = Path(out_dir)

    @staticmethod
    def _scored(by_seed: dict[int, pd.DataFrame]) -> list:
        return [Scored(seed, p[p["target"] > 0].reset_index(drop=True)) for seed, p in sorted(by_seed.items())]

    def _folder(self, name: str) -> Path:
        """Test where the report wrote it; by-scan rows are scored on their own validation."""
        test = folder(self.out_dir, name, "test")
        return test if name != BY_SCAN and test.is_dir() else folder(self.out_dir, name, "val")

    def rows(self, name: str) -> dict[str, list]:
        return {row: self._scored(s) for row, s in read_rows(self._folder(name)).items()}

    def table1(self, experiment: str = "table1") -> dict[str, list]:
        return self.rows(experiment)

    def study(self, name: str) -> dict[tuple[str, object], list]:
        out = {}
        for row, s in read_rows(self._folder(name)).items():
            model, _, label = row.partition("@")
            out[(model, _value(label))] = self._scored(s)
        return out


def scores(p: pd.DataFrame) -> tuple[float, float]:
    """(accuracy, official mIoU) in % of one run's predictions, as its MLflow metrics were computed
    (models.metrics: the 21 x 21 confusion matrix of the scans with a known type)."""
    import torch

    from models.metrics import confusion_matrix, scene_type_scores

    p = p[p["target"] > 0]
    cm = confusion_matrix(torch.as_tensor(p["target"].to_numpy() - 1), torch.as_tensor(p["prediction"].to_numpy() - 1))
    s = scene_type_scores(cm)
    return 100 * float(s["acc"]), 100 * float(s["miou"])


def table1_from_files(out_dir: Path, experiment: str = "table1", split: str = "test") -> pd.DataFrame:
    """Table 1's recomputable columns from the prediction files of ``split`` alone: per row the
    mean and standard deviation over seeds of accuracy and mIoU, and the number of seeds."""
    lines = []
    for row, by_seed in read_rows(folder(out_dir, experiment, split)).items():
        acc, miou = np.array([scores(p) for _, p in sorted(by_seed.items())]).T
        lines.append({"row": row, "acc": acc.mean(), "miou": miou.mean(),
                      "acc_std": acc.std(ddof=1) if len(acc) > 1 else np.nan,
                      "miou_std": miou.std(ddof=1) if len(miou) > 1 else np.nan, "seeds": len(acc)})
    return pd.DataFrame(lines)

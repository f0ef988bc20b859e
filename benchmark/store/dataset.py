"""Which data a run reads, and the data's identity.

A run's numbers depend on its data as much as on its config: the identity of the data goes into
every run key (``benchmark.experiments.specs.RunSpec.run_key``) and so into every report query, so that
a store filled from the embedded set and from real ScanNet never mixes the two in a table. The
identity is the data source and the fingerprint of the prepared cache (format, parameters and
every scan's size and label; no path, so the same data in another folder is the same data),
and the labelled test list (``<root>/test_scans.txt``, datamodules.splits) when there is one.
The split and the evaluation edits are part of the run's resolved config.

The embedded set of a profile with ``synth.test_scans`` also holds that many held-out test
scans of new rooms (the generator's second draw, datamodules.synthetic) and lists them in
``test_scans.txt``: every run is scored once on them (docs/architecture.md, section 6).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from benchmark.errors import UsageError
from benchmark.store.config import dry_run, dry_run_settings, profile_settings

SOURCES = ("synthetic", "scannet")


@dataclass(frozen=True)
class DataRef:
    source: str  # "synthetic" (the embedded set) or "scannet"
    root: Path  # holds scans/ and cache/

    @property
    def cache_dir(self) -> Path:
        return self.root / "cache"

    @property
    def test_list(self) -> Path | None:
        """The labelled test list the runs of this data are scored on, if any."""
        from datamodules.splits import root_test_list

        return root_test_list(self.root)

    def identity(self) -> dict:
        import hashlib

        from benchmark.store.identity import data_fingerprint

        out = {"source": self.source, "fingerprint": data_fingerprint(self.cache_dir)}
        if self.test_list is not None:
            ids = " ".join(sorted(self.test_list.read_text().split()))
            out["test"] = hashlib.sha256(ids.encode()).hexdigest()[:16]
        return out


def data_root(profile: str, data: str = "synthetic", scannet_root: str | None = None) -> Path:
    if data not in SOURCES:
        raise UsageError(f"unknown data source {data!r}; choose one of {', '.join(SOURCES)}")
    if data == "scannet":
        if not scannet_root:
            raise UsageError("DATA=scannet needs SCANNET_ROOT=<folder holding scans/>")
        return Path(scannet_root)
    root = Path(profile_settings(profile)["data"]["data_root"])
    return root.with_name(f"{root.name}-dryrun") if dry_run() else root


def synth_settings(profile: str) -> dict:
    """The embedded set a profile reads: its ``synth`` (the dry run: fewer scans, same density)."""
    synth = dict(profile_settings(profile).get("synth") or {})
    if dry_run():
        synth.update(dry_run_settings().get("synth") or {})
    return synth


def data_ref(profile: str, data: str = "synthetic", scannet_root: str | None = None) -> DataRef:
    """The data of a profile as it is now (nothing generated or prepared)."""
    return DataRef(data, data_root(profile, data, scannet_root))


def readable_data(profile: str, data: str = "synthetic", scannet_root: str | None = None) -> DataRef:
    """The data of a profile, made first if it has no prepared cache yet. What the readers of a
    store (report, status) need: run keys hash the cache's fingerprint, so a store rebuilt by
    ``scenebench import`` on a fresh clone finds its runs only once the data is there."""
    ref = data_ref(profile, data, scannet_root)
    if not (ref.cache_dir / "manifest.json").is_file():
        ref = ensure_data(profile, data, scannet_root)
    return ref


def ensure_data(profile: str, data: str = "synthetic", scannet_root: str | None = None, workers: int = 2) -> DataRef:
    """The profile's data, generated (synthetic) and prepared when missing or stale."""
    from datamodules.prepare import prepare as run_prepare

    root = data_root(profile, data, scannet_root)
    if data == "synthetic":
        _ensure_synthetic(root, synth_settings(profile), workers)
    run_prepare(root / "scans", root / "cache", workers=workers)
    return DataRef(data, root)


def complete_marker(synth: dict, version: int) -> str:
    """What ``scans/.complete`` holds once a synthetic set of these settings is fully written."""
    test = int(synth.get("test_scans") or 0)
    return f"{synth.get('scans')} {synth.get('seed', 0)} {synth.get('scale', 1.0)} v{version}" + (
        f" test {test}" if test else "")


def _ensure_synthetic(root: Path, s: dict, workers: int) -> None:
    from datamodules.synthetic import GENERATOR_VERSION

    done = root / "scans" / ".complete"
    want = complete_marker(s, GENERATOR_VERSION)

    def stale() -> bool:
        return not done.exists() or done.read_text() != want

    if not stale():
        return
    import fcntl
    import shutil

    from datamodules.splits import TEST_LIST
    from datamodules.synthetic import generate, generate_test

    root.mkdir(parents=True, exist_ok=True)
    with open(root / ".synth.lock", "a") as lock:
        # Two runs started together must not write (and clean up) the same scans at once:
        # the second waits, then finds the dataset complete.
        fcntl.flock(lock, fcntl.LOCK_EX)
        if stale():
            if done.exists():  # our own synthetic root with other settings: no stale scans may remain
                shutil.rmtree(root / "scans")
            (root / TEST_LIST).unlink(missing_ok=True)
            seed, scale = int(s.get("seed", 0)), float(s.get("scale", 1.0))
            generate(root, int(s["scans"]), seed=seed, scale=scale, workers=workers)
            if s.get("test_scans"):
                generate_test(root, int(s["test_scans"]), seed=seed, scale=scale, workers=workers)
            done.write_text(want)

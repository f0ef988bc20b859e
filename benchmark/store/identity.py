"""What identifies a run and its data, with nothing heavy imported: the config hash, the git state
and the data fingerprint. Runners and reports need them without Lightning and torch, which
benchmark.train.provenance (the run's MLflow logger) imports: about 5 s of CPU a process here.
"""
from __future__ import annotations

import functools
import hashlib
import json
import subprocess
from pathlib import Path


def config_hash(config: dict) -> str:
    """Hash of what determines a run's numbers (the seed is tagged separately)."""
    blob = json.dumps(config, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def flatten(d: dict, prefix: str = "") -> dict[str, str]:
    out: dict[str, str] = {}
    for k, v in d.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, dict):
            out.update(flatten(v, key))
        else:
            out[key] = json.dumps(v, default=str) if not isinstance(v, str) else v
    return out


OUTPUTS = "results"  # tracked, but written by the suite itself (costs.csv as runners finish)


def git_state(repo: Path | None = None) -> tuple[str, bool]:
    """HEAD and whether tracked files differ from it, outside ``results/``: a runner rewrites
    results/<profile>/costs.{csv,md} while it trains, and that must not mark the next runs dirty."""
    repo = repo or Path(__file__).resolve().parents[1]
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True, text=True,
                                timeout=10, check=False).stdout.strip()
        dirty = bool(subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", ".",
                                     f":(exclude){OUTPUTS}"], cwd=repo,
                                    capture_output=True, text=True, timeout=10, check=False).stdout.strip())
    except (OSError, subprocess.SubprocessError):
        return "unknown", False
    return commit or "unknown", dirty


CODE_DIRS = ("models", "datamodules")  # what a trained model's numbers depend on in the suite's source


def code_changed_since(commit: str, repo: Path | None = None) -> bool | None:
    """Whether ``models/`` or ``datamodules/`` differ between ``commit`` and HEAD (None: no git, or
    a commit this clone does not have)."""
    repo = repo or Path(__file__).resolve().parents[1]
    if not commit or commit == "unknown":
        return None
    head, _ = git_state(repo)
    return _differs(commit, head, repo) if head != "unknown" else None


@functools.lru_cache(maxsize=256)
def _differs(commit: str, head: str, repo: Path) -> bool | None:
    try:
        rc = subprocess.run(["git", "diff", "--quiet", commit, head, "--", *CODE_DIRS], cwd=repo,
                            capture_output=True, timeout=10, check=False).returncode
    except (OSError, subprocess.SubprocessError):
        return None
    return {0: False, 1: True}.get(rc)


def data_fingerprint(cache_dir: Path) -> str:
    """Hash of the cache manifest: format version, parameters and every scan's content digest
    (its size and label where a manifest predates digests)."""
    manifest = Path(cache_dir) / "manifest.json"
    if not manifest.is_file():
        return "none"
    m = json.loads(manifest.read_text())
    # Machine-independent: no absolute paths or mtimes, so the same data hashes the same anywhere.
    scans = {sid: {"status": s.get("status"), "scene_type": s.get("scene_type"), "points": s.get("points"),
                   **({"digest": s["digest"]} if s.get("digest") else
                      {"sizes": sorted(v.get("size") for v in (s.get("sources") or {}).values()
                                       if isinstance(v, dict))})}
             for sid, s in sorted(m.get("scans", {}).items())}
    core = {"format_version": m.get("format_version"), "params": m.get("params"), "scans": scans}
    return hashlib.sha256(json.dumps(core, sort_keys=True, default=str).encode()).hexdigest()[:16]


# The instruction sets that change what a CPU computes, not just how fast: bfloat16 autocast runs
# natively only with avx512_bf16 or AMX (else in float32), and oneDNN's and MKL's kernels (their
# summation order, so the last bits) differ between AVX2, AVX-512 and AMX machines.
NUMERIC_FLAGS = ("avx2", "fma", "avx512f", "avx512_vnni", "avx512_bf16", "amx_tile", "amx_bf16", "amx_int8")


@functools.cache
def cpu_kind() -> str:
    """This machine's CPU kind: its model name and the :data:`NUMERIC_FLAGS` it has, e.g.
    ``AMD EPYC 9R14 96-Core Processor [avx2 fma avx512f avx512_vnni avx512_bf16]``. Two boxes that
    /proc/cpuinfo names alike can differ in these flags, and so in their numbers."""
    import platform

    model, flags = "", set()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                key = key.strip()
                if key in ("model name", "Model", "cpu model") and not model:
                    model = value.strip()
                elif key in ("flags", "Features") and not flags:
                    flags = set(value.split())
                if model and flags:
                    break
    except OSError:
        pass
    shown = " ".join(f for f in NUMERIC_FLAGS if f in flags)
    return f"{model or platform.processor() or platform.machine()} [{shown}]"


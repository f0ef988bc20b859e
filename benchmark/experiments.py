"""Experiments as data: each is a YAML under configs/experiment/ listing its runs.

``scenebench run EXPERIMENT --profile P`` trains every run (row x seed) that MLflow does not
hold as FINISHED yet. A run is identified by its ``run_key`` tag: a hash of the experiment,
row, profile, seed and the text of every config file and override that defines it. An
interrupted run resumes from its ``last.ckpt`` into the same MLflow run (the CLI's run
folder); a failed one is retried. Two ``run`` processes on one store never train the same run
twice: each run is claimed with an exclusive, non-blocking file lock (released by the kernel
when its holder dies, so a killed runner never leaves a stale claim).
"""
from __future__ import annotations

import fcntl
import hashlib
import json
import os
import subprocess
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from benchmark.cli import configs_dir
from benchmark.errors import UsageError


@dataclass
class RunSpec:
    experiment: str
    row: str
    method: str
    input: str
    seed: int
    profile: str
    configs: list[str] = field(default_factory=list)
    overrides: list[str] = field(default_factory=list)
    baseline: str | None = None
    after: list[str] = field(default_factory=list)
    params: dict = field(default_factory=dict)

    @property
    def config_paths(self) -> list[Path]:
        base = configs_dir()
        paths = [base / "profile" / f"{self.profile}.yaml"]
        for c in self.configs:
            paths.append(base / c)
            family = Path(c).stem.split("_")[0]
            extra = base / "profile" / self.profile / f"{family}.yaml"
            if extra.is_file():
                paths.append(extra)
        return paths

    @property
    def run_key(self) -> str:
        h = hashlib.sha256()
        h.update(json.dumps([self.experiment, self.row, self.profile, self.seed, self.overrides,
                             self.baseline, self.params], sort_keys=True).encode())
        for p in self.config_paths:
            h.update(p.read_bytes())
        return h.hexdigest()[:16]


def load_experiment(name: str) -> dict:
    path = configs_dir() / "experiment" / f"{name}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in (configs_dir() / "experiment").glob("*.yaml"))
        raise UsageError(f"unknown experiment {name!r}; choose one of {', '.join(known)}")
    return yaml.safe_load(path.read_text())


def run_specs(name: str, profile: str, seeds: str | None = None) -> list[RunSpec]:
    exp = load_experiment(name)
    seed_list = [int(s) for s in seeds.split(",")] if seeds else exp.get("seeds", {}).get(profile, [0])
    specs = []
    for r in exp["rows"]:
        for s in seed_list:
            specs.append(RunSpec(experiment=exp.get("mlflow_experiment", name), row=r["row"], method=r["method"],
                                 input=r.get("input", ""), seed=s, profile=profile, configs=r.get("configs", []),
                                 overrides=[str(o) for o in r.get("overrides", [])], baseline=r.get("baseline"),
                                 after=r.get("after", []), params=r.get("params", {})))
    return specs


# --- MLflow look-ups -------------------------------------------------------------------------
def find_runs(experiment: str, **tags) -> list:
    """Runs of an MLflow experiment with the given tags (all statuses), newest first."""
    from mlflow.tracking import MlflowClient

    from benchmark.provenance import tracking_uri

    client = MlflowClient(tracking_uri())
    exp = client.get_experiment_by_name(experiment)
    if exp is None:
        return []
    flt = " and ".join(f"tags.{k} = '{v}'" for k, v in tags.items())
    return client.search_runs([exp.experiment_id], filter_string=flt, order_by=["attributes.start_time DESC"],
                              max_results=1000)


def finished_run(spec: RunSpec):
    for r in find_runs(spec.experiment, run_key=spec.run_key):
        if r.info.status == "FINISHED":
            return r
    return None


# --- claiming a run ----------------------------------------------------------------------------
@contextmanager
def claim(spec: RunSpec, root: Path = Path("runs")):
    """Yield True when this process holds the run's lock, False when another process does."""
    lock_dir = root / spec.experiment / "locks"
    lock_dir.mkdir(parents=True, exist_ok=True)
    fd = os.open(lock_dir / f"{spec.run_key}.lock", os.O_CREAT | os.O_RDWR, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            yield False
            return
        try:
            yield True
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def fit_command(spec: RunSpec, data_root: Path, devices: str | None) -> list[str]:
    cmd = [sys.executable, "-m", "benchmark.cli", "fit"]
    for p in spec.config_paths:
        cmd += ["--config", str(p)]
    cmd += ["--experiment", spec.experiment, "--row", spec.row, "--profile", spec.profile,
            "--seed_everything", str(spec.seed), "--data.data_root", str(data_root), "--run_key", spec.run_key]
    if devices:
        cmd += ["--trainer.devices", str(devices)]
    return cmd + spec.overrides


def _train(spec: RunSpec, data_root: Path, devices: str | None) -> bool:
    cmd = fit_command(spec, data_root, devices)
    print(f"[{spec.experiment}] training {spec.row} seed {spec.seed}", flush=True)
    t0 = time.time()
    proc = subprocess.run(cmd)
    ok = proc.returncode == 0
    print(f"[{spec.experiment}] {spec.row} seed {spec.seed}: {'done' if ok else 'FAILED'} "
          f"in {time.time() - t0:.0f} s", flush=True)
    return ok


def _baseline(spec: RunSpec, data_root: Path) -> bool:
    from benchmark.baselines import run_baseline

    print(f"[{spec.experiment}] baseline {spec.row} seed {spec.seed}", flush=True)
    try:
        run_baseline(spec, data_root)  # marks its MLflow run FAILED itself before re-raising
    except Exception as e:  # noqa: BLE001 - one failed row must not stop the others
        print(f"[{spec.experiment}] {spec.row} seed {spec.seed}: FAILED: {type(e).__name__}: {e}", file=sys.stderr)
        return False
    return True


def run_experiment(name: str, profile: str, data: str = "synthetic", scannet_root: str | None = None,
                   seeds: str | None = None, devices: str | None = None, retries: int = 1) -> int:
    from benchmark.tools import ensure_data

    specs = run_specs(name, profile, seeds)
    data_root = ensure_data(profile, data, scannet_root)
    pending = list(specs)
    failures: dict[str, int] = {}
    while pending:
        progressed = False
        for spec in list(pending):
            if finished_run(spec) is not None:
                pending.remove(spec)
                progressed = True
                continue
            waiting = [s for s in specs if s.row in spec.after and s.seed == spec.seed]
            if any(finished_run(s) is None for s in waiting):
                continue
            with claim(spec) as mine:
                if not mine or finished_run(spec) is not None:
                    continue  # another runner trains it: look again on the next pass
                ok = _baseline(spec, data_root) if spec.baseline else _train(spec, data_root, devices)
            if ok:
                pending.remove(spec)
                progressed = True
            else:
                failures[spec.row] = failures.get(spec.row, 0) + 1
                if failures[spec.row] > retries:
                    pending.remove(spec)
                    print(f"[{name}] giving up on {spec.row} seed {spec.seed}", file=sys.stderr)
                progressed = True
        if pending and not progressed:
            time.sleep(5)  # runs held by another runner, or waiting on rows they train
    missing = [f"{s.row}/s{s.seed}" for s in specs if finished_run(s) is None]
    if missing:
        print(f"scenebench: {name}: not finished: {', '.join(missing)}", file=sys.stderr)
        return 1
    return 0

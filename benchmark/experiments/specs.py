"""What runs exist: each experiment is a YAML under configs/experiment/ listing its runs.

A run is a row x seed of an experiment for a profile (:class:`RunSpec`), identified by its
``run_key``: a hash of the experiment, row, profile, seed, the resolved config and the data's
identity. ``run_specs`` expands an experiment's rows (``vary``, ``evaluate``, ``rows_of`` with
``epochs_factor``) into its runs; the runner (benchmark/run/runner.py), the report, ``status``
and the costs all read the runs from here.
"""
from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from benchmark.errors import UsageError
from benchmark.store import tracking
from benchmark.store.config import (
    config_layers,
    configs_dir,
    dry_run,
    dry_run_layers,
    packaged,
    parse_yaml_file,
    resolve,
)


@dataclass
class RunSpec:
    experiment: str  # the MLflow experiment
    row: str
    method: str
    input: str
    seed: int
    profile: str
    configs: list[str] = field(default_factory=list)  # model configs, relative to benchmark/configs/
    overrides: list[str] = field(default_factory=list)
    baseline: str | None = None
    after: list[str] = field(default_factory=list)
    after_keys: dict[str, str] = field(default_factory=dict)  # row in ``after`` -> its run key (run_specs)
    params: dict = field(default_factory=dict)
    data: dict = field(default_factory=dict)  # the data's identity (benchmark.store.dataset.DataRef.identity)
    name: str = ""  # the experiment's YAML (as run_specs was given it)
    python_path: list[str] = field(default_factory=list)  # a user row's module folders (not its identity)
    source_digest: str = ""  # a user row's: its source under python_path (benchmark.experiments.user_rows), in its identity
    cost_of: str = ""  # the MLflow experiment whose measured cost of this row stands in until its own is measured

    @property
    def is_evaluation(self) -> bool:
        return "source" in self.params

    @property
    def config_paths(self) -> list[Path]:
        return config_layers(self.profile, self.configs)

    @property
    def config(self) -> dict:
        """The resolved config of the run (benchmark.store.config.resolve)."""
        return resolve(self.profile, self.configs, self.overrides)

    @property
    def epochs(self) -> int | None:
        """The epochs the run trains (benchmark.experiments.specs.total_epochs), None for a baseline."""
        return None if self.baseline or self.is_evaluation else total_epochs(self.config)

    @property
    def run_key(self) -> str:
        """What the run's numbers depend on, hashed: the resolved config (not the files' text, so a
        comment or the order of keys changes nothing), the data's identity, row, seed and params."""
        config = {k: v for k, v in self.config.items() if k != "slurm"}  # where it runs, not what it computes
        ident = {"experiment": self.experiment, "row": self.row, "profile": self.profile, "seed": self.seed,
                 "baseline": self.baseline, "params": self.params, "config": config, "data": self.data}
        if self.is_evaluation:  # a retrained source model makes its evaluations new runs too
            ident["source"] = source_spec(self).run_key
        if self.after_keys:  # so does a retrained row that this one reads (class_hist_pred: multitask_color)
            ident["after"] = self.after_keys
        if self.source_digest:  # a user row whose module changed trains again
            ident["python_source"] = self.source_digest
        blob = json.dumps(ident, sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


EXTRA_ROWS_ENV = "SCENEBENCH_EXTRA_ROWS"  # set by `scenebench run|report --extra-rows FILE`


def load_experiment(name: str) -> dict:
    """A packaged experiment by name, or any experiment YAML by path (``my/exp.yaml``); an
    experiment with ``extra_rows: true`` (Table 1) also gets the user's rows of ``--extra-rows``."""
    path = Path(name) if name.endswith((".yaml", ".yml")) else configs_dir() / "experiment" / f"{name}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in (configs_dir() / "experiment").glob("*.yaml"))
        raise UsageError(f"unknown experiment {name!r}; choose one of {', '.join(known)}")
    exp = parse_yaml_file(path)
    extra = os.environ.get(EXTRA_ROWS_ENV)
    if extra and exp.get("extra_rows"):
        from benchmark.experiments.user_rows import load_user_rows

        exp = {**exp, "rows": list(exp["rows"]) + load_user_rows(Path(extra), exp.get("row_overrides", []))}
    if "rows_of" in exp:  # another experiment's trained rows (the doubling test: Table 1's, user rows included)
        source = load_experiment(exp["rows_of"])
        exp = {**exp, "rows": [r for r in source["rows"] if r.get("configs") and not r.get("baseline")]}
        exp.setdefault("seeds", source.get("seeds", {}))
    return exp


def _label(value) -> str:
    return "full" if value is None else str(value)


def run_specs(name: str, profile: str, seeds: str | None = None, data: dict | None = None) -> list[RunSpec]:
    """Every run of an experiment for a profile, in order.

    An experiment lists ``rows``; ``vary`` (training runs: one per value of a row's
    ``vary_key``) and ``evaluate`` (evaluation-only runs of the ``source`` experiment's trained
    rows, one per value of ``evaluate.key``) expand them; values are given per profile. A row
    with ``profiles: [...]`` runs in those profiles only (the smoke profile skips some). ``data``
    is the identity of the data the runs read (benchmark.store.dataset.DataRef.identity).
    """
    exp = load_experiment(name)
    name_given, name = name, exp.get("name", name)
    seed_list = [int(s) for s in seeds.split(",")] if seeds else exp.get("seeds", {}).get(profile, [0])
    if "source" in exp and not seeds:
        seed_list = load_experiment(exp["source"]).get("seeds", {}).get(profile, [0])
    mlflow_name = exp.get("mlflow_experiment", name)
    cost_of = ""  # the doubling test's runs: the same rows at other epochs (benchmark.experiments.costs)
    if "rows_of" in exp:
        source = load_experiment(exp["rows_of"])
        cost_of = source.get("mlflow_experiment", source.get("name", exp["rows_of"]))
    if dry_run():  # its own MLflow experiment, one seed (config.py: the dry run)
        mlflow_name, seed_list = f"{mlflow_name}-dryrun", seed_list[:1]
    specs = []
    for r in exp["rows"]:
        if profile not in r.get("profiles", [profile]):  # a row limited to some profiles
            continue
        overrides = [str(o) for o in r.get("overrides", [])]
        if exp.get("epochs_factor") and r.get("configs"):
            overrides += scaled_epochs(resolve(profile, _row_configs(r), overrides), exp["epochs_factor"])
        base = {"row": r["row"], "method": r["method"], "input": r.get("input", ""), "profile": profile,
                "configs": _row_configs(r),
                "overrides": overrides,
                "baseline": r.get("baseline"), "after": r.get("after", []), "params": dict(r.get("params", {})),
                "data": dict(data or {}), "name": name_given, "python_path": list(r.get("python_path", [])),
                "source_digest": str(r.get("source_digest", "")), "cost_of": cost_of}
        for s in seed_list:
            if "vary" in exp:
                for v in exp["vary"].get(profile, []):  # a profile the study gives no values: no runs
                    specs.append(RunSpec(experiment=mlflow_name, seed=s, **{
                        **base, "row": f"{r['row']}@{_label(v)}",
                        "overrides": base["overrides"] + [f"--{r['vary_key']}", "null" if v is None else str(v)],
                        "params": {**base["params"], "vary_key": r["vary_key"], "value": v, "base_row": r["row"]}}))
            elif "evaluate" in exp:
                key = exp["evaluate"]["key"]
                for v in exp["evaluate"]["values"].get(profile, []):
                    specs.append(RunSpec(experiment=mlflow_name, seed=s, **{
                        **base, "row": f"{r['row']}@{_label(v)}", "configs": [],
                        "params": {**base["params"], "source": exp["source"], "source_row": r["row"], "key": key,
                                   "value": v, "base_row": r["row"]}}))
            else:
                specs.append(RunSpec(experiment=mlflow_name, seed=s, **base))
    for spec in specs:
        spec.after_keys = {s.row: s.run_key for s in specs if s.row in spec.after and s.seed == spec.seed}
    if "spread_seeds_above" in exp and not seeds and specs:
        specs = _where_seeds_spread(specs, exp, profile, data, seed_list[0])
    return specs


def _where_seeds_spread(specs: list[RunSpec], exp: dict, profile: str, data: dict | None, first: int) -> list[RunSpec]:
    """The doubling test's seeds: the first everywhere, the others only for a row whose own runs
    (``rows_of``'s finished runs, every seed) spread by more than ``spread_seeds_above`` pp of best
    validation accuracy (max - min). A row with fewer than two finished runs there gets the first
    seed only, until they finish."""
    limit = float(exp["spread_seeds_above"])
    accs: dict[str, list[float]] = {}
    for s in run_specs(exp["rows_of"], profile, None, data):
        run = finished_run(s)
        if run is not None and "val_best/acc" in run.data.metrics:
            accs.setdefault(s.row, []).append(100 * run.data.metrics["val_best/acc"])
    spread = {row: max(a) - min(a) for row, a in accs.items() if len(a) >= 2}
    return [s for s in specs if s.seed == first or spread.get(s.row, float("nan")) > limit]


STAGED_SCHEDULE = "models.multitask.StagedMultiTaskSchedule"


def staged_schedules(config: dict) -> list[dict]:
    """The staged multi-task schedule callbacks of a config (or of a profile layer)."""
    return [c for c in config.get("trainer", {}).get("callbacks") or [] if _is_staged(c)]


def _is_staged(callback) -> bool:
    return isinstance(callback, dict) and callback.get("class_path") == STAGED_SCHEDULE


def total_epochs(config: dict) -> int | None:
    """The epochs a resolved config trains: ``trainer.max_epochs``, or the sum of the staged
    multi-task schedule's stages (which sets ``max_epochs`` itself); None where neither is set."""
    staged = staged_schedules(config)
    if staged:
        return sum(int(s["epochs"]) for c in staged for s in c["init_args"]["stages"])
    epochs = config.get("trainer", {}).get("max_epochs")
    return None if epochs is None else int(epochs)


def scaled_epochs(config: dict, factor: int) -> list[str]:
    """The overrides that train a resolved config ``factor`` times as long, as the row's own
    overrides (so the run's command and its key show them): ``trainer.max_epochs`` times
    ``factor``, or, for the staged multi-task schedule (which sets ``max_epochs`` itself), every
    stage's epochs times ``factor``. A learning-rate schedule is defined over its run or stage, so
    its warm-up and annealing stretch with it (models/lit.py, models/multitask.py)."""
    trainer = config.get("trainer", {})
    callbacks = trainer.get("callbacks") or []
    if staged_schedules(config):
        scaled = []
        for c in callbacks:
            if _is_staged(c):
                stages = [{**s, "epochs": int(s["epochs"]) * factor} for s in c["init_args"]["stages"]]
                c = {**c, "init_args": {**c["init_args"], "stages": stages}}
            scaled.append(c)
        # YAML, not JSON: the override is read back as YAML (parse_overrides, LightningCLI), where
        # JSON's 1e-05 is a string and YAML's own 1.0e-05 a float
        return ["--trainer.callbacks", yaml.safe_dump(scaled, default_flow_style=True, sort_keys=True,
                                                      width=1 << 20).strip()]
    return ["--trainer.max_epochs", str(int(trainer.get("max_epochs", 1)) * factor)]


def _row_configs(r: dict) -> list[str]:
    configs = [_packaged(c, r["row"]) for c in r.get("configs", [])]
    return configs + dry_run_layers(configs) if configs and dry_run() else configs


def _packaged(config: str, row: str) -> str:
    """A row's config names a file under benchmark/configs/; none may lead out of it."""
    packaged(config, f"row {row!r}: config")
    return config


def source_spec(spec: RunSpec) -> RunSpec:
    """The training run whose model an evaluation-only run evaluates."""
    for s in run_specs(spec.params["source"], spec.profile, str(spec.seed), spec.data):
        if s.row == spec.params["source_row"]:
            return s
    raise UsageError(f"experiment {spec.params['source']} has no row {spec.params['source_row']!r}")


# --- MLflow look-ups -------------------------------------------------------------------------
def finished_run(spec: RunSpec):
    """The run's FINISHED MLflow run (found by its run key), or None."""
    return tracking.finished(spec.experiment, **{tracking.RUN_KEY: spec.run_key})



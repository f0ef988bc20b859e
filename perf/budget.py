"""What `make table1` and `make all-results` will cost on this machine, at this checkout's configs.

    python -m perf.budget --profile quick [--jobs 2] [--times resnet14=4 multitask=2] [--json out.json]

Each run's cost is its row's measured cost in results/<profile>/costs.csv, laid out on ``--jobs``
runners in the runners' order (benchmark.run.runner.run_order, benchmark.experiments.costs.estimate), with its training steps and
validation scaled to the epochs the configs give it now. The epochs a cost was measured at are the
file's ``epochs`` column, or, in a file written before it had one, the ``workload/max_epochs`` of
the row's committed records whose median cost is the line's (costs.load_costs). A row of the
doubling test (convergence) not measured yet costs its Table 1 row's measurement at its own
epochs, as the runner estimates it (benchmark.experiments.costs, ``RunSpec.cost_of``). Which runs
exist is what ``scenebench run`` would train, read from the store: the doubling test's second
seeds depend on Table 1's runs there (run ``make import`` first), and a row whose Table 1 runs are
not all there is counted at both seeds, an upper bound.

``--times NETWORK=K`` projects a choice not made yet: the network's epochs in the profile
(profile/<profile>/NETWORK.yaml: ``trainer.max_epochs``, or every stage of the multi-task
schedule) times K, in a private copy of the configs.

It prints, per experiment of `make all-results`, the runs, their run-hours and the projected wall
time, then the two budgets of issue 57: the paper's 12 rows of Table 1 (PointNeXt-S apart) and
all of `make all-results`.
"""
from __future__ import annotations

import argparse
import json
import shutil
import tempfile
from pathlib import Path

import pandas as pd
import yaml

from benchmark.experiments import costs
from benchmark.experiments import specs as specs_module
from benchmark.experiments.specs import finished_run, load_experiment, run_specs
from benchmark.run.runner import run_order
from benchmark.store import config
from benchmark.store.dataset import data_ref

ALL_RESULTS = ("table1", "table1-by-scan", "convergence", "table2", "sparsity-curve", "crop-curve",
               "class-removal", "class-histograms-128", "figures")  # the Makefile's all-results
NOT_IN_THE_PAPER = ("pointnext_",)  # Table 1's rows that the 4.5 h budget states apart


def cost_table(profile: str) -> pd.DataFrame:
    table = costs.load_costs(costs.costs_path(profile))
    if table is None:
        raise SystemExit(f"no costs in {costs.costs_path(profile)}")
    return table


def with_unknown_spreads(name: str, profile: str, data: dict, specs: list) -> list:
    """The doubling test trains a second seed of a row only where the row's own runs spread
    (benchmark.experiments.specs: spread_seeds_above); a row whose runs are not all in the store
    yet (epochs changed, say) is counted at every seed: the budget's upper bound."""
    exp = load_experiment(name)
    if "spread_seeds_above" not in exp:
        return specs
    every = run_specs(name, profile, ",".join(str(s) for s in exp["seeds"][profile]), data)
    finished = {}
    for s in run_specs(exp["rows_of"], profile, None, data):
        finished.setdefault(s.row, []).append(finished_run(s) is not None)
    unknown = {row for row, done in finished.items() if not all(done)}
    chosen = {(s.row, s.seed) for s in specs}
    return [s for s in every if (s.row, s.seed) in chosen or s.row in unknown]


def project(profile: str, jobs: int, here: bool = False) -> dict:
    """``here``: scale by this machine's matmul rate against the measuring one's (as ``scenebench
    run`` does); by default the costs stand as measured, since a probe beside running jobs reads low."""
    table = cost_table(profile)
    if not here:
        table["matmul_gflops"] = float("nan")
    data = data_ref(profile).identity()
    out = {"profile": profile, "jobs": jobs, "experiments": {}}
    for name in ALL_RESULTS:
        specs = with_unknown_spreads(name, profile, data, run_specs(name, profile, None, data))
        seconds = costs.run_seconds_by_key(specs, table)
        specs = run_order(specs, seconds)  # as the runners take them
        wall, missing = costs.estimate(specs, table, jobs)
        out["experiments"][name] = {"runs": len(specs), "run_h": sum(s or 0.0 for s in seconds.values()) / 3600,
                                    "wall_h": (wall or 0.0) / 3600, "no_estimate": sorted(set(missing))}
        if name == "table1":
            paper = [s for s in specs if not s.row.startswith(NOT_IN_THE_PAPER)]
            out["table1_paper_rows_wall_h"] = (costs.estimate(paper, table, jobs)[0] or 0.0) / 3600
            out["epochs"] = {s.row: s.epochs for s in specs if s.seed == 0 and s.epochs}
    out["all_results_wall_h"] = sum(e["wall_h"] for e in out["experiments"].values())
    return out


def with_epochs_times(profile: str, times: dict[str, int], where: Path) -> None:
    """Read the configs from a copy under ``where`` whose networks in ``times`` train K times as long."""
    copy = where / "configs"
    shutil.copytree(config.configs_dir(), copy)
    for network, k in times.items():
        path = copy / "profile" / profile / f"{network}.yaml"
        layer = yaml.safe_load(path.read_text()) if path.is_file() else None
        trainer = (layer or {}).get("trainer") or {}
        staged = specs_module.staged_schedules(layer or {})
        if not staged and "max_epochs" not in trainer:
            raise SystemExit(f"{path.relative_to(copy)} sets no epochs")
        for c in staged:
            for stage in c["init_args"]["stages"]:
                stage["epochs"] = int(stage["epochs"]) * k
        if "max_epochs" in trainer:
            trainer["max_epochs"] = int(trainer["max_epochs"]) * k
        path.write_text(yaml.safe_dump(layer, sort_keys=False))
    config.configs_dir = specs_module.configs_dir = lambda: copy


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="quick")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--here", action="store_true", help="scale by this machine's matmul rate (an idle machine)")
    ap.add_argument("--times", nargs="*", default=[], metavar="NETWORK=K")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        if args.times:
            with_epochs_times(args.profile, {n: int(k) for n, k in (t.split("=", 1) for t in args.times)}, Path(tmp))
        out = project(args.profile, args.jobs, args.here)
    print("Table 1's epochs:", ", ".join(f"{r} {e}" for r, e in out["epochs"].items()))
    print(f"{'experiment':22} {'runs':>5} {'run-h':>7} {'wall-h':>7}  no estimate")
    for name, e in out["experiments"].items():
        print(f"{name:22} {e['runs']:5d} {e['run_h']:7.2f} {e['wall_h']:7.2f}  {', '.join(e['no_estimate'])}")
    print(f"Table 1, the paper's 12 rows: {out['table1_paper_rows_wall_h']:.2f} h wall with JOBS={args.jobs} (budget 4.5 h)")
    print(f"make all-results: {out['all_results_wall_h']:.2f} h wall with JOBS={args.jobs} (budget 10 h)")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()

"""``scenebench run EXPERIMENT --launcher slurm``: one SLURM job per missing run, through submitit.

Each job runs the same runner as ``--launcher local`` restricted to its one run
(:func:`benchmark.run.runner.run_experiment` with ``only_rows`` and one seed), so it claims the
run in the tracking store, trains it with ``scenebench fit`` and resumes from the run folder's
``last.ckpt`` into the same MLflow run when it starts again. That is what a requeue does: on a
time limit or a preemption SLURM signals the job (``--signal USR2``), submitit calls
:meth:`OneRun.checkpoint` and requeues it; ``scontrol requeue`` restarts it the same way. A job of
a row that waits for others (``after:``) depends on their jobs (``afterok``); the report is one
more job that depends on all of them (``afterany``) when ``--no-wait`` returns at once; by default
``scenebench run`` waits for every job and the caller builds the report (``make table1`` does).

Resources come from the profile's ``slurm:`` section, then the command line (``--partition``,
``--gpus``, ``--cpus``, ``--mem``, ``--time``, ``--account``).
"""
from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from benchmark.errors import UsageError
from benchmark.store.config import profile_settings

RESOURCE_KEYS = {"partition": "slurm_partition", "gpus": "gpus_per_node", "cpus": "cpus_per_task",
                 "mem": "mem_gb", "time": "timeout_min", "account": "slurm_account"}


@dataclass
class Launch:
    """What every job of one ``scenebench run`` shares."""
    experiment: str
    profile: str
    data: str = "synthetic"
    scannet_root: str | None = None
    devices: str | None = None
    env: dict = field(default_factory=dict)  # tracking URI, extra rows, dry run: the job sees what we see
    cwd: str = field(default_factory=os.getcwd)
    name: str = ""  # the MLflow experiment (``experiment`` may be a YAML's path)


def _job_env(launch: Launch) -> None:
    os.chdir(launch.cwd)
    os.environ.update(launch.env)


class OneRun:
    """The submitit callable of one run; requeued by submitit on a time limit or preemption."""

    def __init__(self, launch: Launch, row: str, seed: int):
        self.launch, self.row, self.seed = launch, row, seed

    def __call__(self) -> int:
        from benchmark.run.runner import run_experiment

        _job_env(self.launch)
        status = run_experiment(self.launch.experiment, self.launch.profile, self.launch.data,
                                self.launch.scannet_root, str(self.seed), self.launch.devices,
                                only_rows={self.row})
        if status:
            raise RuntimeError(f"{self.row} seed {self.seed} did not finish")
        return status

    def checkpoint(self, *args, **kwargs):
        import submitit

        # The run folder's last.ckpt is the state: the same callable starts again and resumes it.
        return submitit.helpers.DelayedSubmission(OneRun(self.launch, self.row, self.seed))


class Report:
    def __init__(self, launch: Launch):
        self.launch = launch

    def __call__(self) -> int:
        from benchmark.report import build_report

        _job_env(self.launch)
        return build_report(self.launch.experiment, self.launch.profile, data=self.launch.data,
                            scannet_root=self.launch.scannet_root)


def resources(profile: str, overrides: dict) -> dict:
    """submitit parameters: the profile's ``slurm:`` section, then the command line's."""
    given = dict(profile_settings(profile).get("slurm") or {})
    given.update({k: v for k, v in overrides.items() if v is not None})
    unknown = sorted(set(given) - set(RESOURCE_KEYS))
    if unknown:
        raise UsageError(f"unknown SLURM resource {unknown[0]!r}; known: {', '.join(RESOURCE_KEYS)}")
    params = {RESOURCE_KEYS[k]: v for k, v in given.items()}
    for key in ("gpus_per_node", "cpus_per_task", "mem_gb", "timeout_min"):
        if key in params and (not isinstance(params[key], int) or params[key] < (0 if key == "gpus_per_node" else 1)):
            raise UsageError(f"SLURM {key} must be a positive integer (got {params[key]!r})")
    return params


def submit(launch: Launch, specs: list, params: dict, wait: bool = True, folder: Path | None = None) -> int:
    """One job per run of ``specs`` that is neither finished nor held by a live claim, then the report."""
    import submitit

    from benchmark.experiments.specs import finished_run
    from benchmark.run.claims import queued

    name = launch.name or launch.experiment
    folder = folder or Path("runs") / "slurm" / name
    executor = submitit.AutoExecutor(folder=str(folder), cluster="slurm")
    executor.update_parameters(**params, slurm_signal_delay_s=int(params.get("slurm_signal_delay_s", 120)),
                               slurm_additional_parameters={"requeue": True})
    jobs: dict[tuple[str, int], object] = {}
    todo = [s for s in specs if finished_run(s) is None]
    gating = {r for s in todo for r in s.after}
    for spec in sorted(todo, key=lambda s: s.row not in gating):  # prerequisites first
        deps = [jobs[(r, spec.seed)].job_id for r in spec.after if (r, spec.seed) in jobs]
        executor.update_parameters(name=f"{name}-{spec.row}-s{spec.seed}",
                                   slurm_additional_parameters={"requeue": True, **(
                                       {"dependency": "afterok:" + ":".join(deps)} if deps else {})})
        job = executor.submit(OneRun(launch, spec.row, spec.seed))
        jobs[(spec.row, spec.seed)] = job
        queued(spec.run_key, job.job_id, {"claim.experiment": spec.experiment, "claim.row": spec.row,
                                          "claim.seed": spec.seed})
        print(f"[{name}] submitted {spec.row} seed {spec.seed}: SLURM job {job.job_id}", flush=True)
    if not jobs:
        print(f"[{name}] {len(specs)}/{len(specs)} runs already finished: nothing to submit", flush=True)
        return 0
    if wait:  # the caller builds the report (make table1 runs `scenebench report` next)
        return wait_for(name, list(jobs.values()), specs)
    executor.update_parameters(name=f"{name}-report", slurm_additional_parameters={
        "dependency": "afterany:" + ":".join(j.job_id for j in jobs.values())})
    report = executor.submit(Report(launch))
    print(f"[{name}] report: SLURM job {report.job_id} (after all {len(jobs)} jobs); "
          f"`scenebench status {launch.experiment}` shows where they are", flush=True)
    return 0


def wait_for(experiment: str, jobs: list, specs: list, poll_s: float = 5.0) -> int:
    """Until none of the jobs is in the queue (``squeue``: SLURM without accounting has no sacct)."""
    import subprocess

    from benchmark.experiments.specs import finished_run

    ids = [j.job_id for j in jobs]
    while True:
        out = subprocess.run(["squeue", "-h", "-o", "%i %T", "-t", "PD,R,CF,CG,RQ,S,RS,RH", "-j", ",".join(ids)],
                             capture_output=True, text=True, check=False).stdout
        left = [ln.split() for ln in out.splitlines() if ln.strip()]
        if not left:
            break
        time.sleep(poll_s)
    missing = [f"{s.row}/s{s.seed}" for s in specs if finished_run(s) is None]
    if missing:
        print(f"scenebench: {experiment}: not finished: {', '.join(missing)} (logs: runs/slurm/{experiment}/)",
              file=sys.stderr)
        return 1
    print(f"[{experiment}] every SLURM job has ended; {len(specs)}/{len(specs)} runs finished", flush=True)
    return 0

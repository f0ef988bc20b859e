"""The doubling test of convergence: Table 1's columns ``doubling_gain`` and ``converged``.

The ``convergence`` experiment (configs/experiment/convergence.yaml) trains every trained Table 1
row with the same recipe at twice its epochs (the multi-task net: every stage doubled). A row's
doubling gain is the doubled runs' best validation accuracy minus its own runs' of the same seed,
in pp, the mean over the seeds doubled; it is ``converged`` where that gain is below 1 pp
(benchmark.report.curves.CONVERGED_PP). Validation only: the test rooms neither choose the epochs
nor judge convergence. Under a schedule annealed to zero the last epochs always flatten, so
``late_gain`` cannot tell whether more epochs would help; twice the epochs can.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from benchmark.experiments.specs import run_specs
from benchmark.report.curves import CONVERGED_PP
from benchmark.report.frames import finished_runs_by_spec, identity
from benchmark.store import tracking
from benchmark.store.dataset import DataRef

CONVERGENCE = "convergence"
BEST = "val_best/acc"

# The rows each claim's verdict reads (findings.py): a claim that rests on a row not converged
# says so. C7's and C9's rows train nothing of Table 1's recipes; C6's predicted histogram reads the
# multi-task net's labels; C10 and C11 evaluate Table 1's checkpoints of their rows.
CLAIM_ROWS = {
    "C1": ("multitask_color", "pointnet_xyz", "pointnet_color", "dgcnn_xyz", "dgcnn_color", "pointnet2_xyz",
           "pointnet2_color", "resnet14_xyz", "resnet14_color"),
    "C2": ("multitask_color", "resnet14_color"),
    "C3": ("pointnet2_xyz", "pointnet2_color", "resnet14_xyz", "resnet14_color", "pointnet_xyz", "pointnet_color",
           "dgcnn_xyz", "dgcnn_color"),
    "C4": ("pointnet_color", "pointnet_xyz"),
    "C5": ("pointnet2_xyz", "pointnet2_color", "resnet14_xyz", "resnet14_color"),
    "C6": ("multitask_color",),
    "C8": ("pointnet2_xyz", "resnet14_xyz"),
    "C10": ("pointnet2_xyz", "resnet14_color"),
    "C11": ("pointnet2_xyz", "resnet14_color"),
}


def _best(run) -> float:
    value = run.data.metrics.get(BEST)
    return np.nan if value is None else 100 * float(value)


def doubling_gains(profile: str, seeds: str | None, data: DataRef | None, experiment: str = "table1") -> pd.DataFrame:
    """row -> doubling_gain (pp), doubling_seeds and converged, for the rows with doubled runs
    (empty where the test has not run)."""
    doubled = finished_runs_by_spec(run_specs(CONVERGENCE, profile, None, identity(profile, data)))
    if not doubled:
        return pd.DataFrame(columns=["row", "doubling_gain", "doubling_seeds", "converged"])
    own = finished_runs_by_spec(run_specs(experiment, profile, seeds, identity(profile, data)))
    lines = []
    for row, runs in doubled.items():
        mine = {r.data.tags.get(tracking.SEED): _best(r) for r in own.get(row, [])}
        gains = [_best(r) - mine[r.data.tags.get(tracking.SEED)] for r in runs if r.data.tags.get(tracking.SEED) in mine]
        gains = [g for g in gains if np.isfinite(g)]
        if gains:
            gain = float(np.mean(gains))
            lines.append({"row": row, "doubling_gain": gain, "doubling_seeds": len(gains),
                          "converged": bool(gain < CONVERGED_PP)})
    return pd.DataFrame(lines, columns=["row", "doubling_gain", "doubling_seeds", "converged"])


def with_doubling(df: pd.DataFrame, gains: pd.DataFrame) -> pd.DataFrame:
    """Table 1's frame with the doubling test's columns after ``undertrained``, where it has run."""
    if gains.empty:
        return df
    out = df.merge(gains, on="row", how="left")
    out["doubling_seeds"] = out["doubling_seeds"].astype("Int64")
    out["converged"] = out["converged"].astype("boolean")
    at = list(df.columns).index("undertrained") + 1 if "undertrained" in df.columns else len(df.columns)
    cols = list(df.columns[:at]) + ["doubling_gain", "doubling_seeds", "converged"] + list(df.columns[at:])
    return out[cols]


def caption(gains: pd.DataFrame) -> str:
    """What the doubling test's columns mean, and what they cannot show."""
    if gains.empty:
        return ("The doubling test of convergence has not run (`make convergence`): no doubling_gain or "
                "converged columns.")
    return (f"doubling_gain = best validation accuracy of the same recipe at twice the epochs (the multi-task net: "
            f"every stage doubled) minus the row's own, mean over the doubling_seeds seeds doubled, in pp; "
            f"converged = a doubling gain below {CONVERGED_PP:.0f} pp. Validation only, and one or two seeds: a gain "
            f"within the seeds' spread is not a measured difference, and a converged row may still gain from four "
            f"times the epochs.")


def not_converged(gains: pd.DataFrame) -> set[str]:
    return set(gains.loc[~gains["converged"].astype(bool), "row"]) if not gains.empty else set()

"""The paper's qualitative claims, checked on our runs: one line per claim with its evidence in the
paper, our numbers with their uncertainty and a verdict.

Uncertainty has two sources, and every interval holds both: the seeds (which training runs were
made) and the evaluation scans (which scans were drawn). ``ours`` gives each row's accuracy as
mean ± standard deviation over its seeds; ``[ci_low, ci_high]`` is the seed-aware 95 % interval of
:mod:`benchmark.report.uncertainty` (a t interval on the delta method's variance: the seeds' part,
pooled over the claim's rows, plus the shared scans' part, with a room's re-scans as one draw;
``se_seed`` and ``se_scan`` are the two parts' standard errors). Columns that evaluate the same checkpoints (the crop ratios and
removed classes of one model, a predicted histogram and the net whose labels it reads) share
their seeds' effects. A claim is a statement about a number ``d`` (a difference of accuracies, in
points) against a threshold; its verdict:

- **holds**: the 95 % interval of ``d`` lies on the claim's side of the threshold;
- **does not hold**: the interval lies on the other side;
- **inconclusive**: the interval straddles the threshold;
- **not run**: a study the claim needs has no finished runs.

Every claim is judged twice, a line each in findings.csv (``protocol``): trained on the
room-disjoint split and scored on the held-out test rooms at each run's best-validation
checkpoint (``rooms``: the suite's Table 1; its validation where the data has no labelled test
list), and the paper's own protocol (``by_scan``: trained on the by-scan split, with re-scans of
training rooms in validation, and scored on that validation at its best epoch); findings.md says
for which claims the protocol changes the verdict. The studies (C8-C11) run on the room-disjoint
split only, scored on test. A by-scan
row with one seed borrows the seed variance of the same claim on the room-disjoint split.

C9 reads the ``class-histograms-128`` study (a segmentation network trained on 128-point clouds
and the oracle and predicted class histograms of the same 128 points).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from benchmark.report.frames import finished_runs_by_spec, identity, is_missing, run_predictions
from benchmark.report.predictions import ARTIFACTS, BY_SCAN, Scored, has_test
from benchmark.report.uncertainty import LEVEL, Interval, interval
from benchmark.store.dataset import DataRef

BASELINES = ("colour_hist", "class_hist_pred", "class_hist_oracle")  # Table 1's geometry-free rows


@dataclass
class Claim:
    id: str
    statement: str
    evidence: str  # where the paper shows it
    threshold: str  # the test, in words
    needs: tuple[str, ...]  # experiments
    verdict: str = "not run"
    estimate: float = np.nan
    low: float = np.nan
    high: float = np.nan
    ours: str = ""
    se_seed: float = np.nan
    se_scan: float = np.nan
    note: str = ""  # why there is no interval

    def set_interval(self, iv: Interval, threshold: float, above: bool) -> None:
        self.estimate, self.low, self.high, self.se_seed, self.se_scan = iv.estimate, iv.low, iv.high, iv.se_seed, \
            iv.se_scan
        if np.isfinite(iv.low):
            self.verdict = verdict(iv.low, iv.high, threshold, above)
        else:  # one seed a row, and no other protocol's to borrow: the seeds' part is unknown
            self.verdict, self.note = "inconclusive", "one seed a row: no seed variance, no interval"


CLAIMS = [
    Claim("C1", "The multi-task net is the best of the paper's networks.",
          "Results: 90.3 %, 'the best performance among these models' (PointNet, DGCNN, PointNet++, "
          "ResNet14); next best PointNet++ xyz 87.8 %.",
          "d = acc(multi-task) - max acc(every other network) > 0", ("table1",)),
    Claim("C2", "Multi-task beats ResNet14 with colour (same encoder and input).",
          "Table 1: 90.3 vs 87.4 %.", "d = acc(multi-task) - acc(ResNet14 colour) > 0", ("table1",)),
    Claim("C3", "PointNet++ and ResNet14 beat PointNet and DGCNN (locality matters).",
          "Table 1: 83.6-87.8 vs 57.4-77.2 %.",
          "d = mean acc(PointNet++, ResNet14 rows) - mean acc(PointNet, DGCNN rows) > 0", ("table1",)),
    Claim("C4", "Colour helps PointNet.", "Table 1: 70.8 vs 57.4 %.",
          "d = acc(PointNet colour) - acc(PointNet xyz) > 0", ("table1",)),
    Claim("C5", "Colour changes PointNet++ and ResNet14 by only a few points.",
          "Table 1: -3.0 (PointNet++), +3.8 (ResNet14).",
          "d = max |acc(colour) - acc(xyz)| over the two < 5", ("table1",)),
    Claim("C6", "The predicted class histogram comes close to the oracle one.",
          "Table 1: 82.8 vs 85.0 %.", "d = acc(oracle histogram) - acc(predicted histogram) < 5", ("table1",)),
    Claim("C7", "The oracle class histogram beats the colour histogram by far.",
          "Table 1: 85.0 vs 57.1 %.", "d = acc(oracle histogram) - acc(colour histogram) > 15", ("table1",)),
    Claim("C8", "Accuracy saturates between 512 and 1024 points and stays high at 128.",
          "Sparsity figure: PointNet++ 84.4 / 87.0 / 87.8 % at 512 / 1024 / 4096, 79.6 % at 128.",
          "d = max over models of max(acc(>= 1024) - acc(512), acc(largest) - acc(128) - 10) < 3",
          ("sparsity-curve",)),
    Claim("C9", "At 128 points the predicted class histogram collapses while the oracle holds.",
          "Section 'Geometry or semantics?': 42 % (predicted) vs 81 % (oracle) at 128 points.",
          "d = acc(oracle, 128) - acc(predicted, 128) > 20", ("class-histograms-128",)),
    Claim("C10", "Cropping to ratio 0.5 costs much more than cropping to 0.8.",
          "Completeness figure: < 58 % at 0.5, < 5 pp loss at 0.8.",
          "d = mean over models of loss(0.5) - loss(0.8) > 10 (loss = acc(1.0) - acc(r))", ("crop-curve",)),
    Claim("C11", "Removing any one object class changes recall by a few points on average.",
          "Class-removal figure: about 2 pp on average.",
          "d = mean |recall change| over removed classes, scene types and models < 5", ("class-removal",)),
]


# --- what the claims read: each run's predictions, from the store or from results/ ---------------
def scored(run, split: str = "test") -> Scored:
    """An MLflow run's predictions on the held-out test (``split`` test, where it has them), else
    of its best validation epoch."""
    p = run_predictions(run, ARTIFACTS["test" if split == "test" and has_test(run) else "val"])
    return Scored(int(run.data.tags.get("seed", 0)), p[p["target"] > 0].reset_index(drop=True))


def by_seed(runs: list[Scored]) -> pd.DataFrame:
    """scene id x seed: 1 where the run of that seed predicted the scan's type."""
    return pd.DataFrame({r.seed: pd.Series((r.predictions["prediction"] == r.predictions["target"]).astype(float).values,
                                           index=r.predictions["scene_id"]) for r in runs})


def scan_types(runs: list[Scored]) -> pd.Series:
    """scene id -> its ground-truth scene type id (1..21), from the first run's predictions."""
    p = runs[0].predictions
    return pd.Series(p["target"].values, index=p["scene_id"])


class StoreSource:
    """The claims' runs from the tracking store: Table 1's rows and the studies' (model, value)."""

    def __init__(self, profile: str, seeds: str | None = None, data: DataRef | None = None,
                 table1: dict[str, list] | None = None):
        self.profile, self.seeds, self.data, self._table1 = profile, seeds, data, table1

    def table1(self, experiment: str = "table1") -> dict[str, list[Scored]]:
        if experiment == "table1" and self._table1 is not None:
            return self._table1
        return table1_runs(self.profile, self.seeds, self.data, experiment)

    def rows(self, name: str) -> dict[str, list[Scored]]:
        return table1_runs(self.profile, self.seeds, self.data, name)

    def study(self, name: str) -> dict[tuple[str, object], list[Scored]]:
        """(model row, value) -> its runs, for a study experiment."""
        from benchmark.experiments.specs import run_specs

        specs = run_specs(name, self.profile, self.seeds, identity(self.profile, self.data))
        found = finished_runs_by_spec(specs)
        out: dict = {}
        for s in specs:
            for r in found.get(s.row, []):
                if r.data.tags.get("seed") == str(s.seed):
                    v = s.params.get("value")
                    out.setdefault((s.params.get("base_row", s.row), None if is_missing(v) else v), []).append(scored(r))
        return out


def verdict(low: float, high: float, threshold: float, above: bool) -> str:
    if above:
        return "holds" if low > threshold else "does not hold" if high < threshold else "inconclusive"
    return "holds" if high < threshold else "does not hold" if low > threshold else "inconclusive"


def _seed_text(name: str, runs: list[Scored]) -> str:
    acc = np.array([r.acc for r in runs])
    if len(acc) > 1:
        return f"{name} {np.nanmean(acc):.1f} ± {np.nanstd(acc, ddof=1):.1f} ({len(acc)} seeds)"
    return f"{name} {acc[0]:.1f} (1 seed)" if len(acc) else f"{name} -"


# --- the claims ------------------------------------------------------------------------------------
def _table1(claims: dict[str, Claim], runs: dict[str, list], fallback: dict | None = None) -> dict:
    """C1-C7 from Table 1's runs; returns each claim's pooled seed variance (a ``fallback`` for the
    same claim on the by-scan split, whose rows may have one seed)."""
    from benchmark.report.paper import TABLE1

    pools = {}
    # the paper's rows only: PointNeXt-S and the user's own rows are not part of its claims
    have = {r: by_seed(runs[r]) for r in TABLE1 if runs.get(r)}  # the paper's order, whatever the source's
    groups = {r: "multitask_color" if r == "class_hist_pred" else r for r in have}  # its labels: the net's
    # C1's rivals are the networks: the paper calls the three histogram rows sanity-check baselines,
    # and the oracle one an upper bound that reads the ground-truth labels of the scan it classifies
    others = [r for r in have if r != "multitask_color" and r not in BASELINES]

    def check(cid, rows, stat, threshold, above):
        c = claims[cid]
        if not all(r in have for r in rows):
            c.verdict = "not run"
            c.ours = "missing rows: " + ", ".join(r for r in rows if r not in have)
            return
        iv = interval({r: have[r] for r in rows}, stat, groups, fallback=(fallback or {}).get(cid))
        c.set_interval(iv, threshold, above)
        c.ours = "; ".join(_seed_text(r, runs[r]) for r in rows)
        if np.isfinite(iv.seed_unit):
            pools[cid] = (iv.seed_unit, iv.seed_dof)

    check("C1", ["multitask_color", *others], lambda a: a["multitask_color"] - max(a[r] for r in others), 0, True)
    check("C2", ["multitask_color", "resnet14_color"], lambda a: a["multitask_color"] - a["resnet14_color"], 0, True)
    local, other = ["pointnet2_xyz", "pointnet2_color", "resnet14_xyz", "resnet14_color"], \
        ["pointnet_xyz", "pointnet_color", "dgcnn_xyz", "dgcnn_color"]
    check("C3", local + other, lambda a: np.mean([a[r] for r in local]) - np.mean([a[r] for r in other]), 0, True)
    check("C4", ["pointnet_color", "pointnet_xyz"], lambda a: a["pointnet_color"] - a["pointnet_xyz"], 0, True)
    check("C5", ["pointnet2_xyz", "pointnet2_color", "resnet14_xyz", "resnet14_color"],
          lambda a: max(abs(a["pointnet2_color"] - a["pointnet2_xyz"]), abs(a["resnet14_color"] - a["resnet14_xyz"])),
          5, False)
    check("C6", ["class_hist_oracle", "class_hist_pred"], lambda a: a["class_hist_oracle"] - a["class_hist_pred"],
          5, False)
    check("C7", ["class_hist_oracle", "colour_hist"], lambda a: a["class_hist_oracle"] - a["colour_hist"], 15, True)
    return pools


def _study_text(table: pd.DataFrame, models: list[str], values) -> str:
    """``model: value: acc, ...`` from the per-scan correctness columns ``model@value``."""
    return "; ".join(f"{m}: " + ", ".join(f"{v}: {100 * np.nanmean(table[f'{m}@{v}'].to_numpy()):.1f}" for v in values
                                          if f"{m}@{v}" in table) for m in models)


def _sparsity(c: Claim, runs: dict) -> None:
    if not runs:
        return
    counts = sorted({v for _, v in runs if v is not None})
    if 128 not in counts or 512 not in counts or not any(v >= 1024 for v in counts):
        c.verdict, c.ours = "not run", f"point counts {counts}: need 128, 512 and at least 1024"
        return
    models = sorted({m for m, _ in runs})
    table = {f"{m}@{v}": by_seed(rs) for (m, v), rs in runs.items() if v is not None}  # each its own training
    big = [v for v in counts if v >= 1024]

    def stat(a):
        worst = []
        for m in models:
            if f"{m}@512" not in a or f"{m}@128" not in a:
                continue
            top = max(a[f"{m}@{v}"] for v in big if f"{m}@{v}" in a)
            worst.append(max(top - a[f"{m}@512"], a[f"{m}@{max(big)}"] - a[f"{m}@128"] - 10))
        return max(worst)

    c.set_interval(interval(table, stat), 3, False)
    c.ours = _study_text(table, models, counts)


def _crop(c: Claim, runs: dict) -> None:
    models = sorted({m for m, v in runs if v == 1.0 and (m, 0.5) in runs and (m, 0.8) in runs})
    if not models:
        return
    table = {f"{m}@{v}": by_seed(runs[(m, v)]) for m in models for v in (1.0, 0.8, 0.5)}
    groups = {f"{m}@{v}": m for m in models for v in (1.0, 0.8, 0.5)}  # one model's checkpoints, cropped
    c.set_interval(interval(table, lambda a: np.mean(
        [(a[f"{m}@1.0"] - a[f"{m}@0.5"]) - (a[f"{m}@1.0"] - a[f"{m}@0.8"]) for m in models]), groups), 10, True)
    c.ours = _study_text(table, models, (1.0, 0.8, 0.5))


def _class_removal(c: Claim, runs: dict) -> None:
    from datamodules.scannet import BENCHMARK_SCENE_TYPES

    pairs = [(m, v) for m, v in runs if v is not None and (m, None) in runs]
    if not pairs:
        return
    models = sorted({m for m, _ in pairs})
    cols = [(m, None) for m in models] + pairs
    seeded = {k: by_seed(runs[k]) for k in cols}
    common = sorted(set.intersection(*(set(t.dropna().index) for t in seeded.values())))
    types = scan_types(runs[cols[0]]).reindex(common).to_numpy()
    present = [t for t in BENCHMARK_SCENE_TYPES if (types == t).any()]
    # A recall is a mean over the scans of its type: as a column, each scan's correctness times
    # N / n_type on its type's scans and 0 elsewhere, so that its mean over all scans is the recall.
    # The models and removed classes are the study's fixed design; the scans and seeds are drawn.
    table, groups = {}, {}
    for m, v in cols:
        x = seeded[(m, v)].loc[common]
        for t in present:
            on = (types == t).astype(float)
            table[(m, v, t)] = x.mul(on * len(common) / on.sum(), axis=0)
            groups[(m, v, t)] = m

    def mean_abs_change(a) -> float:
        return float(np.mean([abs(a[(m, v, t)] - a[(m, None, t)]) for m, v in pairs for t in present]))

    c.set_interval(interval(table, mean_abs_change, groups), 5, False)
    x = np.column_stack([seeded[k].loc[common].mean(axis=1).to_numpy() for k in cols])
    base = [cols.index((m, None)) for m, _ in pairs]
    removed = [cols.index(p) for p in pairs]
    acc = 100 * x.mean(0)
    c.ours = (f"{len(pairs)} evaluations ({len(models)} models x {len({v for _, v in pairs})} classes); "
              f"mean |acc change| {np.mean(np.abs(acc[removed] - acc[base])):.2f} pp")


def _histograms_128(c: Claim, runs: dict) -> None:
    rows = ["class_hist_oracle_128", "class_hist_pred_128"]
    if not all(runs.get(r) for r in rows):
        return
    table = {r: by_seed(runs[r]) for r in rows}
    c.set_interval(interval(table, lambda a: a[rows[0]] - a[rows[1]]), 20, True)
    c.ours = "; ".join(_seed_text(r, runs[r]) for r in rows)


def table1_runs(profile: str, seeds: str | None = None, data: DataRef | None = None,
                experiment: str = "table1", rows: set[str] | None = None) -> dict[str, list[Scored]]:
    """row -> finished runs of Table 1 (the room-disjoint split, or ``table1-by-scan``; or of any
    experiment whose rows are plain, as class-histograms-128), what the claims and the comparisons
    read; ``rows``: those rows only (their predictions alone are fetched)."""
    from benchmark.experiments.specs import run_specs

    specs = run_specs(experiment, profile, seeds, identity(profile, data))
    found = finished_runs_by_spec([s for s in specs if rows is None or s.row in rows])
    split = "val" if experiment == BY_SCAN else "test"  # the paper's protocol: its own validation
    return {row: [scored(r, split) for r in rs] for row, rs in found.items()}


def findings(profile: str, seeds: str | None = None, data: DataRef | None = None,
             runs: dict[str, list[Scored]] | None = None, source=None) -> pd.DataFrame:
    """One line per claim (module docstring), from every study that has finished runs: read from
    the store (``runs``: Table 1's, from :func:`table1_runs`, when the caller has them), or from
    ``source`` (benchmark.report.predictions.FilesSource: the files under results/ alone)."""
    source = source or StoreSource(profile, seeds, data, runs)
    rooms = {c.id: dataclasses.replace(c) for c in CLAIMS}  # fresh copies: the results are set on them
    table1 = source.table1()
    pools = _table1(rooms, table1) if table1 else {}
    _sparsity(rooms["C8"], source.study("sparsity-curve"))
    _histograms_128(rooms["C9"], source.rows("class-histograms-128"))
    _crop(rooms["C10"], source.study("crop-curve"))
    _class_removal(rooms["C11"], source.study("class-removal"))
    # the paper's protocol: Table 1 again on the by-scan split; the studies run room-disjoint only
    scans = {c.id: dataclasses.replace(c) for c in CLAIMS}
    by_scan = source.table1(BY_SCAN)
    if by_scan:
        _table1(scans, by_scan, pools)
    for cid in ("C8", "C9", "C10", "C11"):
        scans[cid].ours = "the studies run on the room-disjoint split only"
    return pd.DataFrame([{"claim": c.id, "protocol": protocol, "statement": c.statement, "paper": c.evidence,
                          "test": c.threshold, "ours": c.ours + (f" ({c.note})" if c.note else ""), "d": c.estimate, "ci_low": c.low, "ci_high": c.high,
                          "se_seed": c.se_seed, "se_scan": c.se_scan, "verdict": c.verdict}
                         for cid in rooms for protocol, c in (("rooms", rooms[cid]), ("by_scan", scans[cid]))])


def changed_by_protocol(df: pd.DataFrame) -> list[str]:
    """The claims whose verdict differs between the two protocols (both run)."""
    v = df.pivot(index="claim", columns="protocol", values="verdict").reindex([c.id for c in CLAIMS])
    ran = (v["rooms"] != "not run") & (v["by_scan"] != "not run")
    return [cid for cid in v.index[ran & (v["rooms"] != v["by_scan"])]]


BEYOND = [("pointnext_xyz", "pointnet2_xyz", "PointNeXt-S - PointNet++, XYZ only"),
          ("pointnext_color", "pointnet2_color", "PointNeXt-S - PointNet++, XYZ+colour")]


def beyond_the_paper(runs: dict[str, list], undertrained: set[str] = frozenset()) -> pd.DataFrame:
    """Rows that are not the paper's against their paper counterpart (PointNeXt-S vs PointNet++),
    from Table 1's finished runs: the same seed-aware interval, no verdict (the paper claims nothing
    about them). A row that is ``undertrained`` (it still gained at the end: Table 1's column) is
    not compared: its number says more about the budget than about the network."""
    lines = []
    for ours, base, what in BEYOND:
        if not runs.get(ours) or not runs.get(base):
            continue
        if ours in undertrained or base in undertrained:
            lines.append({"comparison": what, "d": np.nan, "ci_low": np.nan, "ci_high": np.nan,
                          "ours": "not compared: " + ", ".join(r for r in (ours, base) if r in undertrained)
                          + " undertrained (late gain above 1 pp)"})
            continue
        iv = interval({r: by_seed(runs[r]) for r in (ours, base)}, lambda a, o=ours, b=base: a[o] - a[b])
        lines.append({"comparison": what, "d": iv.estimate, "ci_low": iv.low, "ci_high": iv.high,
                      "ours": "; ".join(_seed_text(r, runs[r]) for r in (ours, base))})
    return pd.DataFrame(lines)


def protocol_inflation(rooms: pd.DataFrame, scans: pd.DataFrame) -> pd.DataFrame:
    """Per Table 1 row: best-epoch validation accuracy on the room-disjoint split, on the by-scan
    split, and the difference: the same protocol on both, so the difference is the leak alone
    (frames of :func:`benchmark.report.frames.table1_frame`; the room-disjoint frame's ``val_*``
    where its main numbers are test)."""
    if "val_acc" in rooms:
        rooms = rooms.assign(acc=rooms["val_acc"], acc_std=rooms["val_acc_std"])
    both = rooms[["row", "method", "input", "acc", "acc_std"]].merge(
        scans[["row", "acc", "acc_std"]], on="row", suffixes=("_rooms", "_scans"))
    both["inflation"] = both["acc_scans"] - both["acc_rooms"]
    return both


def write_findings(df: pd.DataFrame, out_dir: Path, profile: str, inflation: pd.DataFrame | None = None,
                   beyond: pd.DataFrame | None = None, not_converged: set[str] = frozenset()) -> list[Path]:
    """findings.{csv,md}; ``not_converged``: rows the doubling test found still gaining, named under
    each claim that rests on one (benchmark/report/doubling.py)."""
    from benchmark.report.doubling import CLAIM_ROWS
    from benchmark.store.files import atomic_write_text

    atomic_write_text(out_dir / "findings.csv", df.to_csv(index=False, float_format="%.2f"))
    rooms = df[df["protocol"] == "rooms"] if "protocol" in df else df
    scans = df[df["protocol"] == "by_scan"] if "protocol" in df else df.iloc[:0]
    held = int((rooms["verdict"] == "holds").sum())
    head = f"# Findings ({profile} profile): {held} of {len(rooms)} claims of the paper hold"
    if (scans["verdict"] != "not run").any():
        changed = changed_by_protocol(df)
        head += (f" (room-disjoint split); {int((scans['verdict'] == 'holds').sum())} of {len(scans)} under the "
                 f"paper's by-scan protocol")
    lines = [head, "",
             ("d: the claim's number in percentage points (module docstring of benchmark/report/findings.py); "
              f"[low, high]: its {int(LEVEL * 100)} % interval, seed-aware (the seeds' and the scans' parts, "
              "benchmark/report/uncertainty.py); ours: accuracy per row, mean ± std over seeds."), ""]
    if (scans["verdict"] != "not run").any():
        lines += [("The protocol changes the verdict of " + ", ".join(changed) + "." if changed else
                   "The protocol changes no verdict."), ""]

    def ci(r) -> str:
        return "-" if not np.isfinite(r["d"]) else f"{r['d']:.1f} [{r['ci_low']:.1f}, {r['ci_high']:.1f}]"

    for _, r in rooms.iterrows():
        lines += [f"## {r['claim']}: {r['verdict']}", "", f"- claim: {r['statement']}", f"- paper: {r['paper']}",
                  f"- test: {r['test']}", f"- d: {ci(r)}", f"- ours: {r['ours'] or '-'}"]
        other = scans[scans["claim"] == r["claim"]]
        if len(other) and other.iloc[0]["verdict"] != "not run":
            o = other.iloc[0]
            lines += [f"- by-scan protocol: {o['verdict']}, d {ci(o)}; {o['ours'] or '-'}"]
        rests = [row for row in CLAIM_ROWS.get(r["claim"], ()) if row in not_converged]
        if rests:
            lines += ["- rests on rows not converged (the doubling test gained 1 pp or more): " + ", ".join(rests)]
        lines.append("")
    if inflation is not None and not inflation.empty:
        from benchmark.report.tables import _shown

        lines += ["## Protocol: how much the by-scan split inflates each row", "",
                  ("best-epoch validation acc on the by-scan split (re-scans of training rooms in validation, "
                   "the paper's protocol) minus the same on the room-disjoint split: same scans, same settings."), "",
                  _shown(inflation).to_markdown(index=False, floatfmt=".1f", missingval="-"), ""]
    if beyond is not None and not beyond.empty:
        lines += ["## Beyond the paper", "", "Accuracy differences (pp) with the same seed-aware interval; not claims of the paper.", ""]
        lines += [f"- {r['comparison']}: " + (f"{r['d']:.1f} [{r['ci_low']:.1f}, {r['ci_high']:.1f}] ({r['ours']})"
                                              if np.isfinite(r["d"]) else r["ours"]) for _, r in beyond.iterrows()]
        lines.append("")
    atomic_write_text(out_dir / "findings.md", "\n".join(lines) + "\n")
    return [out_dir / "findings.csv", out_dir / "findings.md"]

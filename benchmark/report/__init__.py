"""MLflow runs -> the paper's tables and figures under results/<profile>/, from MLflow alone.

Every number comes from a FINISHED run of the experiment, found by its run key
(:mod:`benchmark.report.frames`); nothing is recomputed from checkpoints here, so a report can be
rebuilt anywhere the store is reachable. Frames become tables (:mod:`.tables`) and figures
(:mod:`.figures`); every file of a report also lands in one MLflow report run. The report imports
``benchmark.store`` and ``benchmark.experiments`` (which runs exist), never the runner or a fit.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from benchmark.errors import UsageError
from benchmark.experiments.specs import load_experiment, run_specs
from benchmark.report import curves, doubling, figures
from benchmark.report.compare import report_frame as compare_frame
from benchmark.report.compare import write_compare
from benchmark.report.findings import (
    BEYOND,
    BY_SCAN,
    beyond_the_paper,
    findings,
    protocol_inflation,
    table1_runs,
    write_findings,
)
from benchmark.report.frames import (
    best_model,
    class_removal_frame,
    convergence,
    finished_runs_by_spec,
    identity,
    is_missing,
    left_out_seeds,
    left_out_text,
    run_predictions,
    scored_split,
    study_frame,
    table1_frame,
    table2_frame,
)
from benchmark.report.paper import TABLE1 as PAPER_TABLE1
from benchmark.report.paper import TABLE2_RECALL as PAPER_TABLE2_RECALL
from benchmark.report.predictions import folder as predictions_folder
from benchmark.report.predictions import has_test, write_predictions
from benchmark.report.tables import atomic_write_text, copy_text_artifact, write_table
from benchmark.store import tracking
from benchmark.store.config import dry_run
from benchmark.store.dataset import DataRef, data_ref, readable_data

__all__ = ["PAPER_TABLE1", "PAPER_TABLE2_RECALL", "REPORTS", "atomic_write_text", "best_model", "build_report",
           "study_frame", "table1_frame", "write_table"]


def log_report_run(name: str, profile: str, files: list[Path], data: DataRef | None) -> None:
    """Every figure and table of a report also lands in MLflow, in one report run per experiment,
    profile and data, rewritten by each report (a report that changes nothing adds no run)."""
    from benchmark.store.identity import git_state

    commit, dirty = git_state()
    key = {tracking.EXPERIMENT: name, tracking.PROFILE: profile, tracking.STAGE: "report",
           tracking.DATA_FINGERPRINT: data.identity()["fingerprint"] if data is not None else "none"}
    tags = {**key, tracking.GIT_COMMIT: commit, tracking.GIT_DIRTY: dirty}
    with tracking.recorded_run(f"{name}-report", f"{name} ({profile})", tags, reuse=key) as (client, run_id):
        for f in files:
            if f.is_file():
                client.log_artifact(run_id, str(f))


STUDIES = ("sparsity-curve", "crop-curve", "class-removal", "class-histograms-128")  # the findings read their runs


def say_left_out(name: str, profile: str, specs: list, data: DataRef | None) -> None:
    """One line when finished runs of other seeds than the report reads exist (their files go)."""
    shown = specs[0].experiment if specs else name
    text = left_out_text(shown, left_out_seeds(name, profile, specs, data), sorted({s.seed for s in specs}))
    if text:
        print(f"note: {text}", flush=True)


def study_predictions(name: str, profile: str, seeds: str | None, data: DataRef | None, out_dir: Path) -> Path:
    """A study's runs' predictions under results/ (benchmark/report/predictions.py): on the held-out
    test where its runs have it, else on validation."""
    specs = run_specs(name, profile, seeds, identity(profile, data))
    say_left_out(name, profile, specs, data)
    runs = finished_runs_by_spec(specs)
    split = scored_split([r for rs in runs.values() for r in rs])
    return write_predictions(predictions_folder(out_dir, load_experiment(name).get("name", name), split), runs,
                             split=split)


def write_both_splits(out_dir: Path, experiment: str, runs: dict, test: bool = True, keep: tuple[str, ...] = ()) -> None:
    """An experiment's runs' predictions on validation and (``test``) on the held-out test, where
    a run has them (benchmark/report/predictions.py); ``keep``: folders inside that stay."""
    if test:
        tested = {row: [r for r in rs if has_test(r)] for row, rs in runs.items()}
        write_predictions(predictions_folder(out_dir, experiment, "test"), {k: v for k, v in tested.items() if v},
                          keep=keep, split="test")
    write_predictions(predictions_folder(out_dir, experiment, "val"), runs, keep=keep)


def scored_text(df) -> str:
    """Which split a study's numbers come from (its frame's ``scored_on``)."""
    split = set("/".join(df["scored_on"]).split("/")) if "scored_on" in df else {"val"}
    if split == {"test"}:
        return "on the held-out test rooms"
    return "on validation (best epoch; this data has no labelled test list)" if split == {"val"} else \
        "on test where a run has it, else validation"


def profile_note(profile: str) -> str:
    """What a reader must know before reading a table of this profile."""
    if profile == "smoke":
        return ("SMOKE PROFILE: a pipeline check (tiny data, a few epochs), not results; "
                "use the quick or paper profile for numbers.")
    return ""


def update_findings(profile: str, out_dir: Path, seeds: str | None, data: DataRef | None,
                    frames: dict | None = None, runs: dict | None = None,
                    not_converged: set[str] | None = None) -> list[Path]:
    """findings.{md,csv} from every study with finished runs (each report rewrites them), with the
    by-scan protocol's inflation of each Table 1 row where both protocols ran. ``frames``: the two
    Table 1 frames (experiment -> table1_frame) and ``runs`` (Table 1's, from ``table1_runs``) when
    the caller has read them already; ``not_converged``: the rows the doubling test found still
    gaining (read here when not given)."""
    frames = frames or {}
    rooms = table = frames.get("table1")
    if rooms is None:  # a study's report: the learning curves of the compared rows only
        table = table1_frame("table1", profile, seeds, data)
        rooms = convergence(table[table["row"].isin({r for pair in BEYOND for r in pair[:2]})])
    scans = frames.get(BY_SCAN)  # on its validation, as Table 1's report reads it: the same findings.md
    scans = table1_frame(BY_SCAN, profile, seeds, data, scored_on="val") if scans is None else scans
    inflation = protocol_inflation(table, scans) if (scans["seeds"] > 0).any() else None
    runs = runs if runs is not None else table1_runs(profile, seeds, data)  # read once: claims and comparisons
    undertrained = set(rooms.loc[rooms["undertrained"], "row"]) if "undertrained" in rooms else set()
    if not_converged is None:
        not_converged = doubling.not_converged(doubling.doubling_gains(profile, seeds, data))
    return write_findings(findings(profile, seeds, data, runs), out_dir, profile, inflation,
                          beyond_the_paper(runs, undertrained), not_converged)


def table1_caption(profile: str, df, by_scan: bool, gains=None) -> str:
    """What Table 1 (``by_scan``: on the by-scan split) reports, from its frame's ``scored_on``."""
    test = (df["scored_on"] == "test").any()
    if by_scan:
        what = ("the by-scan split (re-scans of training rooms in validation: the paper's protocol), scored "
                "on that validation at the best epoch" + ("; test_* = the same runs on the held-out test rooms"
                                                           if "test_acc" in df else ""))
    elif test:
        what = ("the held-out test rooms (new rooms of the same generator, scored once at each run's "
                "best-validation checkpoint); val_* = the best validation epoch on the room-disjoint split "
                "(the paper's protocol: chosen and scored on the same scans)")
    else:
        what = ("the room-disjoint validation split at the best epoch (the paper's protocol): this data has no "
                "labelled test list, so these numbers are validation, not test")
    return (f"Table 1 ({profile} profile): scene-type accuracy and mIoU (%), mean and std over seeds, on {what}; "
            f"scored_on = the split of acc and miou; acc_last = last epoch's validation; late_gain = validation "
            f"accuracy gained over the last quarter of the epochs (where a schedule anneals the learning rate to "
            f"zero, as the quick profile's cosine and poly schedules do, a small late gain shows that the schedule "
            f"ended, not that more epochs would not help: a row given too few epochs can still read converged); "
            f"undertrained = a late gain above 1 pp; "
            + (doubling.caption(gains) + " " if gains is not None and not gains.empty else "")
            + "seg_miou = best validation segmentation mIoU; paper_* = the paper's numbers.")


def report_table1(name: str, profile: str, out: Path, seeds: str | None = None, data: DataRef | None = None) -> int:
    out_dir = out / profile
    files, missing, frames, not_converged = [], [], {}, set()
    for exp, stem in ((name, "table1"), (BY_SCAN, "table1_by_scan")):
        df = frames[exp] = table1_frame(exp, profile, seeds, data, scored_on="val" if exp == BY_SCAN else "test")
        if exp == BY_SCAN and not (df["seeds"] > 0).any():
            continue
        df = frames[exp] = convergence(df)
        gains = doubling.doubling_gains(profile, seeds, data, exp) if exp == name else None
        if gains is not None:
            df = frames[exp] = doubling.with_doubling(df, gains)
            not_converged = doubling.not_converged(gains)
        write_table(df, out_dir, stem, table1_caption(profile, df, exp == BY_SCAN, gains), note=profile_note(profile))
        files += [out_dir / f"{stem}.{ext}" for ext in ("csv", "md", "tex")]
        specs = run_specs(exp, profile, seeds, identity(profile, data))
        say_left_out(exp, profile, specs, data)
        runs = finished_runs_by_spec(specs)
        where = "table1" if exp == name else BY_SCAN  # `name` may be an experiment file's path
        write_both_splits(out_dir, where, runs, test=exp == name, keep=(*STUDIES, doubling.CONVERGENCE))
        if exp == name:
            missing = df[df["seeds"] == 0]["row"].tolist()
        data_curves = curves.curves(runs, specs)
        if data_curves:
            files.append(curves.learning_curves_figure(data_curves, out_dir / f"learning_curves{stem[6:]}.png",
                                                       f"Learning curves, {stem.replace('_', ' ')} ({profile})"))
    runs = table1_runs(profile, seeds, data)
    files += update_findings(profile, out_dir, seeds, data, frames, runs, not_converged)
    if runs:  # every pair of rows, per protocol (benchmark/report/compare.py)
        by_scan = table1_runs(profile, seeds, data, BY_SCAN) if (frames[BY_SCAN]["seeds"] > 0).any() else None
        files += write_compare(compare_frame(runs, by_scan), out_dir, profile)
    log_report_run(name, profile, files, data)
    print((out_dir / "table1.md").read_text())
    print((out_dir / "findings.md").read_text().splitlines()[0].lstrip("# "))
    print(f"wrote {out_dir}/table1.csv, .md, .tex, findings.md, compare.csv, .md, .png, learning curves"
          + (f" (rows without runs: {', '.join(missing)})" if missing else ""))
    return 0


def report_sparsity(name: str, profile: str, out: Path, seeds: str | None = None, data: DataRef | None = None) -> int:
    out_dir = out / profile
    df = study_frame(name, profile, seeds, require=True, data=data)
    df["num_points"] = [("full" if is_missing(v) else int(v)) for v in df["value"]]
    table = df[["method", "input", "num_points", "acc", "miou", "seeds", "run_keys"]]
    write_table(table, out_dir, "sparsity", f"Accuracy vs number of input points ({profile} profile), {scored_text(df)}.",
                note=profile_note(profile))
    study_predictions(name, profile, seeds, data, out_dir)
    files = [out_dir / "sparsity.csv", *figures.sparsity_figures(df, out_dir, profile, data),
             *update_findings(profile, out_dir, seeds, data)]
    log_report_run(name, profile, files, data)
    print(f"wrote {out_dir}/sparsity.csv and figures")
    return 0


def report_crop(name: str, profile: str, out: Path, seeds: str | None = None, data: DataRef | None = None) -> int:
    out_dir = out / profile
    df = study_frame(name, profile, seeds, require=True, data=data).rename(columns={"value": "crop_ratio"})
    study_predictions(name, profile, seeds, data, out_dir)
    write_table(df[["method", "input", "crop_ratio", "acc", "miou", "seeds", "run_keys"]], out_dir, "crop",
                f"Accuracy vs crop ratio of the evaluation scenes ({profile} profile), {scored_text(df)}; models trained "
                f"on complete scenes.",
                note=profile_note(profile))
    log_report_run(name, profile, [out_dir / "crop.csv", figures.crop_figure(df, out_dir, profile),
                                   *update_findings(profile, out_dir, seeds, data)], data)
    print(f"wrote {out_dir}/crop.csv and crop_curve.png")
    return 0


def report_class_removal(name: str, profile: str, out: Path, seeds: str | None = None,
                         data: DataRef | None = None) -> int:
    out_dir = out / profile
    res = class_removal_frame(study_frame(name, profile, seeds, require=True, data=data))
    study_predictions(name, profile, seeds, data, out_dir)
    atomic_write_text(out_dir / "class_removal.csv", res.to_csv(index=False, float_format="%.3f"))
    files = [out_dir / "class_removal.csv"]
    if not res.empty:
        files.append(figures.class_removal_figure(res, out_dir, profile))
        types = [c for c in res.columns if c not in ("model", "removed_class", "acc_change")]
        mean = res.groupby("removed_class", sort=False)[types].mean().to_numpy(dtype=float)
        print(f"mean absolute recall change: {np.nanmean(np.abs(mean)):.2f} pp")
    files += update_findings(profile, out_dir, seeds, data)
    log_report_run(name, profile, files, data)
    print(f"wrote {out_dir}/class_removal.csv and class_removal.png")
    return 0


def report_histograms_128(name: str, profile: str, out: Path, seeds: str | None = None,
                          data: DataRef | None = None) -> int:
    """The "Geometry or semantics?" study: class histograms of 128 points, oracle vs predicted."""
    out_dir = out / profile
    df = study_frame(name, profile, seeds, require=True, data=data)
    study_predictions(name, profile, seeds, data, out_dir)
    write_table(df[["method", "input", "acc", "miou", "seeds", "run_keys"]], out_dir, "class_histograms_128",
                f"Scene type from 128 points ({profile} profile): the multi-task net trained on 128-point clouds, "
                f"and Random Forests on the oracle and on its predicted class histograms of the same points; "
                f"{scored_text(df)}.",
                note=profile_note(profile))
    files = [out_dir / f"class_histograms_128.{ext}" for ext in ("csv", "md", "tex")]
    files += update_findings(profile, out_dir, seeds, data)
    log_report_run(name, profile, files, data)
    print(f"wrote {out_dir}/class_histograms_128.csv, .md, .tex")
    return 0


def report_table2(name: str, profile: str, out: Path, seeds: str | None = None, data: DataRef | None = None) -> int:
    out_dir = out / profile
    r = best_model(study_frame(name, profile, seeds, require=True, data=data))
    where = "the held-out test rooms" if r["scored_on"] == "test" else "the validation split (no labelled test list)"
    write_table(table2_frame(r), out_dir, "table2",
                f"Table 2 ({profile} profile): per-class recall and IoU of the best Table 1 model, {r['method']} "
                f"({r['input']}, accuracy {r['acc']:.1f} %), on {where}, "
                f"beside the paper's test-set recall (its multi-task network).", floatfmt=".3f",
                note=profile_note(profile))
    files = [out_dir / "table2.csv"]
    text = copy_text_artifact(r["run_ids"].split()[0], "submission.txt", out_dir / "table2_submission.txt")
    if text is not None:
        files.append(out_dir / "table2_submission.txt")
        note = f"; {out_dir}/table2_submission.txt: {text.count(chr(10))} test scans in ScanNet's submission format"
    else:
        note = " (the split has no test scans with withheld labels: no submission file)"
    print(f"wrote {out_dir}/table2.csv, .md, .tex" + note)
    log_report_run(name, profile, files, data)
    return 0


def report_figures(name: str, profile: str, out: Path, seeds: str | None = None, data: DataRef | None = None) -> int:
    """Confusion matrix, hard samples, scene-type distribution of the split, an example scene per type."""
    out_dir = out / profile
    best = best_model(study_frame(name, profile, seeds, require=True, data=data))
    files = figures.model_figures(best, run_predictions(best["run_ids"].split()[0]), out_dir, profile, data)
    log_report_run(name, profile, files, data)
    print(f"wrote {len(files)} figures to {out_dir}")
    return 0


def report_dryrun(profile: str, out: Path, data: DataRef | None) -> int:
    from benchmark.report.dryrun import write_dryrun

    out_dir = out / profile
    df, files = write_dryrun(profile, data, out_dir)
    log_report_run("table1-dryrun", profile, files, data)
    print((out_dir / "table1_dryrun.md").read_text())
    bad = df[df["status"] != "finished"]["row"].tolist()
    print(f"wrote {out_dir}/table1_dryrun.csv, .md, .tex" + (f" (not finished: {', '.join(bad)})" if bad else ""))
    return 1 if bad else 0


def report_convergence(name: str, profile: str, out: Path, seeds: str | None = None,
                       data: DataRef | None = None) -> int:
    """The doubling test: its runs' predictions under results/, then Table 1's report, whose
    table gains the doubling_gain and converged columns (benchmark/report/doubling.py)."""
    study_frame(name, profile, None, require=True, data=data)  # one line, exit 2, where it has no runs
    specs = run_specs(name, profile, None, identity(profile, data))
    runs = finished_runs_by_spec(specs)
    write_both_splits(out / profile, doubling.CONVERGENCE, runs)
    return report_table1("table1", profile, out, seeds, data)


REPORTS = {"table1": report_table1, "convergence": report_convergence, "table2": report_table2, "sparsity-curve": report_sparsity,
           "crop-curve": report_crop, "class-removal": report_class_removal, "figures": report_figures,
           "class-histograms-128": report_histograms_128}


def build_report(name: str, profile: str, out: Path = Path("results"), data: str = "synthetic",
                 seeds: str | None = None, scannet_root: str | None = None) -> int:
    """An experiment's tables and figures from the finished runs of this profile on this data."""
    load_experiment(name)
    if dry_run():
        if name != "table1":
            raise UsageError("the dry run covers table1 (its rows are every model of the suite)")
        return report_dryrun(profile, out, data_ref(profile, data, scannet_root))
    if name not in REPORTS:
        raise UsageError(f"no report for experiment {name!r} yet; available: {', '.join(REPORTS)}")
    ref = readable_data(profile, data, scannet_root)
    experiments = [name, BY_SCAN] if name == "table1" else [name]
    with tracking.snapshot():  # one state of the store for every table, figure and finding
        status = REPORTS[name](name, profile, out, seeds, ref)
        update_costs(experiments, profile, out / profile, seeds, ref)
        source = load_experiment(name).get("source")
        write_run_records([*experiments, *([source] if source else [])], profile, out / profile, seeds, ref)
    return status


def write_run_records(experiments: list[str], profile: str, out_dir: Path, seeds: str | None,
                      data: DataRef | None) -> list[Path]:
    """A record of every finished run of these experiments that has none yet (benchmark/store/records.py):
    what a fresh store is rebuilt from (`scenebench import`)."""
    from benchmark.store.records import prune_blobs, write_records

    ident = identity(profile, data)
    written = write_records([s for exp in experiments for s in run_specs(exp, profile, seeds, ident)], out_dir)
    if written:
        print(f"wrote {len(written)} run record{'s' * (len(written) != 1)} to {out_dir}/records/")
    prune_blobs(out_dir)  # bytes that predictions/ now holds are not kept twice
    return written


def update_costs(experiments: list[str], profile: str, out_dir: Path, seeds: str | None,
                 data: DataRef | None, keep_unmeasured: bool = False) -> Path | None:
    """costs.csv: what the rows of these experiments cost (benchmark/experiments/costs.py), which the next
    ``run`` reads for its time estimate; each report rewrites its experiments' lines from the store
    and keeps the others'."""
    from benchmark.experiments.costs import cost_frame, cpu_kinds, write_costs

    ident = identity(profile, data)
    specs = [s for exp in experiments for s in run_specs(exp, profile, seeds, ident)]
    kinds = cpu_kinds(cost_frame(specs))
    if len(kinds) > 1:  # the same config, seed and threads give the same bytes on one kind only
        print(f"note: these runs were trained on {len(kinds)} kinds of CPU ({'; '.join(kinds)}): numbers from "
              f"different kinds differ in their last bits, and `make reproduce` compares bytes within one kind only")
    return write_costs(specs, out_dir / "costs.csv", keep_unmeasured)

"""``scenebench``: LightningCLI verbs (fit, validate, test, predict) plus the suite's own tools.

    scenebench synth --out DIR [--scans N] [--seed S] [--scale F]
    scenebench prepare --scans DIR --out DIR [--workers N]
    scenebench data --profile P                  synthetic set + cache for a profile
    scenebench fit --config A.yaml [--config B.yaml] [--profile P] [--key value]
    scenebench run EXPERIMENT --profile P        every missing run of an experiment
    scenebench report EXPERIMENT --profile P     tables and figures from MLflow alone
    scenebench reproduce ROW --seed K            retrain a committed row afresh, compare its predictions
    scenebench import --profile P                load results/P/records/ into the store
    scenebench classify SCAN.ply --checkpoint CKPT

Expected faults (bad input, missing data) end with one line on stderr and exit status 2.
"""
from __future__ import annotations

import argparse
import errno
import sys
from pathlib import Path

from benchmark.errors import UsageError
from benchmark.store.config import overlays, packaged, profile_config, relative_name

TOOL_VERBS = ("synth", "prepare", "data", "run", "report", "reproduce", "compare", "import", "classify", "links",
              "status", "server")
TOOL_FUNCTIONS = {"import": "import_records"}  # a verb that is a Python keyword


def _config_args(argv: list[str]) -> list[tuple[int, str]]:
    """(index of the value, value) of every ``--config X`` / ``--config=X`` / ``-c X``."""
    out = []
    for i, a in enumerate(argv):
        if a in ("--config", "-c") and i + 1 < len(argv):
            out.append((i + 1, argv[i + 1]))
        elif a.startswith("--config="):
            out.append((i, a.split("=", 1)[1]))
    return out


def expand_profile(argv: list[str]) -> list[str]:
    """``--profile P`` loads the run's config layers (benchmark.store.config): the profile's YAML first,
    and after each packaged model config the profile's overlay of it, so that ``fit`` resolves a
    model exactly as ``scenebench run`` trains it and flags given later win."""
    out, profile = list(argv), None
    for i, a in enumerate(out):
        if a == "--profile" and i + 1 < len(out):
            profile = out[i + 1]
        elif a.startswith("--profile="):
            profile = a.split("=", 1)[1]
    if profile is None or not out:
        return out
    first = str(profile_config(profile))
    if first in out:  # already expanded (a DDP child re-running our argv)
        return out
    extra = overlays(profile)
    expanded = [out[0], "--config", first]
    given = dict(_config_args(out))
    for i, a in enumerate(out[1:], 1):
        expanded.append(a)
        if i in given:
            name = _packaged_name(given[i])
            for o in extra.get(name or "", []):
                expanded += ["--config", str(packaged(o, f"overlay of {name}"))]
    return expanded


def _packaged_name(config: str) -> str | None:
    try:
        return relative_name(config)
    except UsageError:  # the user's own file: no overlay applies
        return None


def resolve_config_paths(argv: list[str]) -> list[str]:
    """``--config model/pointnet_xyz.yaml`` may name a file relative to the packaged configs; a name
    that is neither a file nor a packaged config is one error that lists the packaged ones."""
    out = list(argv)
    for i, value in _config_args(out):
        p = Path(value)
        if p.exists():
            continue
        full = str(packaged(p))
        out[i] = full if out[i] == value else f"--config={full}"
    return out


def quiet() -> None:
    """Lightning's and MLflow's per-run chatter off (``SCENEBENCH_VERBOSE=1`` keeps it): device
    lines, seed notices, the srun and cloud-logging hints, the step-count estimate. Warnings
    about what a run computes stay."""
    import logging
    import os
    import warnings

    os.environ.setdefault("MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR", "false")
    # On a server store MLflow prints two links whenever a run ends, run claims and report runs
    # included; the runner prints a training run's link once, in its "done" line.
    os.environ.setdefault("MLFLOW_SUPPRESS_PRINTING_URL_TO_STDOUT", "true")
    if os.environ.get("SCENEBENCH_VERBOSE"):
        return
    os.environ.setdefault("MLFLOW_LOGGING_LEVEL", "WARNING")
    for name in ("lightning.pytorch.utilities.rank_zero", "lightning.fabric.utilities.rank_zero",
                 "lightning.fabric.utilities.seed", "lightning.pytorch.accelerators.cuda", "mlflow"):
        logging.getLogger(name).setLevel(logging.WARNING)
    logging.getLogger("lightning.pytorch.loggers.mlflow").setLevel(logging.ERROR)  # "Creating it."
    for message in (".*srun.*", ".*litlogger.*", ".*LitLogger.*", ".*GPU available.*", ".*TPU available.*",
                    ".*does not have many workers.*", ".*log_every_n_steps.*", ".*is deprecated.*treespec.*",
                    # torch's advice at every loader of every run; the runner says it once (experiments.announce)
                    ".*worker processes in total.*"):
        warnings.filterwarnings("ignore", message=message)


def _run(argv: list[str]) -> None:
    if argv and argv[0] in TOOL_VERBS:
        from benchmark import verbs

        sys.exit(getattr(verbs, TOOL_FUNCTIONS.get(argv[0], argv[0]))(argv[1:]) or 0)
    from benchmark.train.lightning_cli import run_lightning_cli

    run_lightning_cli(expand_profile(resolve_config_paths(argv)))


def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    from datamodules.errors import CacheError, DataError, PrepareError
    from datamodules.scannet import ScanError
    from datamodules.splits import SplitError

    expected = (UsageError, DataError, ScanError, SplitError, CacheError, PrepareError, FileNotFoundError)
    quiet()
    try:
        _run(argv)
    except argparse.ArgumentError as e:  # the CLI's parser (jsonargparse, exit_on_error off): one line
        lines = [ln.strip().lstrip("- ") for ln in str(e).splitlines() if ln.strip()]
        detail = [ln for ln in lines[1:] if not ln.startswith(("Subtypes:", "Errors:", "Given value",
                                                                "Does not validate", "Expected a <class 'NoneType'>"))]
        verb = argv[0] if argv else "fit"
        print(f"scenebench: error: {' '.join(lines[:1] + detail[:2])} (see `scenebench {verb} --help`)",
              file=sys.stderr)
        sys.exit(2)
    except expected as e:
        print(f"scenebench: error: {e}", file=sys.stderr)
        sys.exit(2)
    except OSError as e:
        if e.errno not in (errno.ENOSPC, errno.EDQUOT):
            raise
        # Every writer replaces files atomically, so what was there before is still whole.
        print(f"scenebench: error: {e.strerror}: {e.filename2 or e.filename or 'while writing'} "
              "(free some space and run the same command again; finished work is kept)", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        print("scenebench: interrupted", file=sys.stderr)
        sys.exit(130)
    except Exception as e:
        from benchmark.store.tracking import refused

        line = refused(e)  # a server store's 401 or 403: what to set, not a traceback
        if line is None:
            raise
        print(f"scenebench: error: {line}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()

"""``scenebench``: LightningCLI verbs (fit, validate, test, predict) plus the suite's own tools.

    scenebench synth --out DIR [--scans N] [--seed S] [--scale F]
    scenebench prepare --scans DIR --out DIR [--workers N]
    scenebench data --profile P                  synthetic set + cache for a profile
    scenebench fit --config A.yaml [--config B.yaml] [--profile P] [--key value]
    scenebench run EXPERIMENT --profile P        every missing run of an experiment
    scenebench report EXPERIMENT --profile P     tables and figures from MLflow alone
    scenebench classify SCAN.ply --checkpoint CKPT

Expected faults (bad input, missing data) end with one line on stderr and exit status 2.
"""
from __future__ import annotations

import errno
import shutil
import sys
from importlib.resources import files
from pathlib import Path

from benchmark.errors import UsageError

TOOL_VERBS = ("synth", "prepare", "data", "run", "report", "classify")


def configs_dir() -> Path:
    return Path(str(files("benchmark") / "configs"))


def profile_config(name: str) -> Path:
    path = configs_dir() / "profile" / f"{name}.yaml"
    if Path(name).name != name or not path.is_file():  # a name, not a path out of profile/
        choices = sorted(p.stem for p in (configs_dir() / "profile").glob("*.yaml"))
        raise UsageError(f"unknown profile {name!r}; choose one of {', '.join(choices)}")
    return path


def expand_profile(argv: list[str]) -> list[str]:
    """``--profile P`` also loads ``configs/profile/P.yaml`` first, so that the model configs and
    flags given after it win."""
    out, profile = list(argv), None
    for i, a in enumerate(out):
        if a == "--profile" and i + 1 < len(out):
            profile = out[i + 1]
        elif a.startswith("--profile="):
            profile = a.split("=", 1)[1]
    if profile is None or not out:
        return out
    if str(profile_config(profile)) in out:  # already expanded (a DDP child re-running our argv)
        return out
    return [out[0], "--config", str(profile_config(profile))] + out[1:]


def resolve_config_paths(argv: list[str]) -> list[str]:
    """``--config model/pointnet_xyz.yaml`` may name a file relative to the packaged configs."""
    out = list(argv)
    for i, a in enumerate(out[:-1]):
        if a in ("--config", "-c"):
            p = Path(out[i + 1])
            if not p.exists() and (configs_dir() / p).exists():
                out[i + 1] = str(configs_dir() / p)
    return out


def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    from datamodules.datamodule import DataError
    from datamodules.prepare import CacheError, PrepareError
    from datamodules.scannet import ScanError
    from datamodules.splits import SplitError

    expected = (UsageError, DataError, ScanError, SplitError, CacheError, PrepareError, FileNotFoundError)
    try:
        if argv and argv[0] in TOOL_VERBS:
            from benchmark import tools

            sys.exit(getattr(tools, argv[0])(argv[1:]) or 0)
        from benchmark.lightning_cli import run_lightning_cli

        run_lightning_cli(resolve_config_paths(expand_profile(argv)))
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


def copy_into(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, dst)


if __name__ == "__main__":
    main()

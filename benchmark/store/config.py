"""Where the packaged configs are, and the one resolver of a run's config layers.

A run's config is, in order (later layers win, dicts merge key by key, lists are replaced):

1. the profile, ``configs/profile/<profile>.yaml``;
2. each model config (``configs/model/*.yaml``), followed by the profile's overlay of it when
   ``configs/overlays.yaml`` names one (``profile/quick/pointnet2.yaml`` for PointNet++ in the
   quick profile, say: cheaper sampling without touching layer widths);
3. a row's and the command line's ``--key value`` overrides.

``scenebench fit --profile P --config C`` (:func:`expand_profile`), ``scenebench run`` (which
starts exactly that command), the baselines, ``classify`` and the benches all take their layers
from :func:`config_layers`, so a model resolves the same way whichever verb builds it.
"""
from __future__ import annotations

import copy
import functools
from importlib.resources import files
from pathlib import Path

import yaml

from benchmark.errors import UsageError


def configs_dir() -> Path:
    return Path(str(files("benchmark") / "configs"))


def _names(folder: str) -> list[str]:
    return sorted(p.stem for p in (configs_dir() / folder).glob("*.yaml"))


def profile_config(name: str) -> Path:
    path = configs_dir() / "profile" / f"{name}.yaml"
    if Path(name).name != name or not path.is_file():  # a name, not a path out of profile/
        raise UsageError(f"unknown profile {name!r}; choose one of {', '.join(_names('profile'))}")
    return path


@functools.lru_cache(maxsize=512)
def _parsed(text: str):
    return yaml.safe_load(text)


def parse_yaml_file(path: Path):
    """A YAML file's content, parsed once per distinct text: every run key resolves its run's
    config layers, and a report computes hundreds of keys from the same few files (reading them
    is cheap, parsing is not). The caller gets its own copy."""
    return copy.deepcopy(_parsed(Path(path).read_text()))


def load_yaml(path: Path) -> dict:
    try:
        data = parse_yaml_file(path)
    except yaml.YAMLError as e:
        raise UsageError(f"{path}: not valid YAML ({str(e).splitlines()[0]})") from None
    return data or {}


def profile_settings(profile: str) -> dict:
    """The profile's own YAML, parsed (no model config, no overlay)."""
    return load_yaml(profile_config(profile))


def packaged(config: str | Path, what: str = "config") -> Path:
    """A config named relative to the packaged configs (or a path to one of them); never a path out of
    them. The error lists the packaged model configs."""
    base = configs_dir().resolve()
    path = Path(config)
    full = (path if path.is_absolute() else base / path).resolve()
    if base not in full.parents or not full.is_file():
        models = ", ".join(f"model/{n}.yaml" for n in _names("model"))
        raise UsageError(f"{what} {str(config)!r} is not a packaged config; the model configs are: {models}")
    return full


def relative_name(path: str | Path) -> str:
    """``model/pointnet2_xyz.yaml`` for any spelling of a packaged config's path."""
    return packaged(path).relative_to(configs_dir().resolve()).as_posix()


def overlays(profile: str) -> dict[str, list[str]]:
    """model config -> the profile's overlays applied right after it (``configs/overlays.yaml``)."""
    table = load_yaml(configs_dir() / "overlays.yaml")
    mine = table.get(profile) or {}
    return {k: ([v] if isinstance(v, str) else list(v)) for k, v in mine.items()}


def config_layers(profile: str, model_configs: list[str]) -> list[Path]:
    """The config files of a run, in the order they are applied (module docstring)."""
    extra = overlays(profile)
    layers = [profile_config(profile)]
    for c in model_configs:
        layers.append(packaged(c))
        layers += [packaged(o, f"overlay of {c}") for o in extra.get(relative_name(c), [])]
    return layers


def merge(base: dict, top: dict) -> dict:
    """``top`` over ``base``: nested dicts merge key by key, anything else (lists too) is replaced."""
    out = copy.deepcopy(base)
    for k, v in top.items():
        out[k] = merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else copy.deepcopy(v)
    return out


def parse_overrides(args: list[str]) -> dict:
    """``['--data.num_points', '512', '--trainer.max_epochs=3']`` -> nested dict of YAML values."""
    out: dict = {}
    i = 0
    while i < len(args):
        arg = args[i]
        if not arg.startswith("--") or len(arg) < 3:
            raise UsageError(f"override {arg!r} is not --key value")
        if "=" in arg:
            key, raw = arg[2:].split("=", 1)
            i += 1
        else:
            if i + 1 >= len(args):
                raise UsageError(f"override {arg!r} has no value")
            key, raw = arg[2:], args[i + 1]
            i += 2
        node = out
        *parents, leaf = key.split(".")
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = yaml.safe_load(raw)
    return out


def resolve(profile: str, model_configs: list[str], overrides: list[str] | None = None) -> dict:
    """The merged config of a run: its layers, then its overrides."""
    cfg: dict = {}
    for layer in config_layers(profile, model_configs):
        cfg = merge(cfg, load_yaml(layer))
    return merge(cfg, parse_overrides(list(overrides or [])))


# --- the dry run -----------------------------------------------------------------------------------
# `scenebench run|report --dry-run` (`make table1 PROFILE=paper DRYRUN=1`): every deep row of the
# profile at its own settings, with the dry run's layers last (a few batches, one validation, on a
# small synthetic set at the profile's density), in MLflow experiments of their own. The switch
# travels as an environment variable so that runners side by side and their fits see it too.
DRY_RUN_ENV = "SCENEBENCH_DRY_RUN"
DRY_RUN_LAYER = "dryrun/base.yaml"


def dry_run() -> bool:
    import os

    return os.environ.get(DRY_RUN_ENV, "") not in ("", "0")


def dry_run_layers(model_configs: list[str]) -> list[str]:
    """The dry run's layers for a row's model configs: the base layer, then each model's own
    (``dryrun:`` in configs/overlays.yaml: the multi-task stages shortened to one epoch each)."""
    extra = overlays("dryrun")
    return [DRY_RUN_LAYER] + [o for c in model_configs for o in extra.get(relative_name(c), [])]


def dry_run_settings() -> dict:
    """The dry run's base layer, parsed (its ``synth`` replaces the profile's number of scans)."""
    return load_yaml(configs_dir() / DRY_RUN_LAYER)

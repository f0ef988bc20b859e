"""Every packaged config resolves and builds: the resolver (benchmark.store.config) agrees with what
LightningCLI parses, `fit --profile` resolves a row as `scenebench run` trains it, and each model
builds in each profile without training (after lightning-hydra-template's tests/test_configs.py)."""
from __future__ import annotations

import contextlib
import io
import sys

import pytest
import yaml

from benchmark.experiments.specs import run_specs
from benchmark.run.runner import fit_command
from benchmark.store.config import configs_dir, resolve

PROFILES = sorted(p.stem for p in (configs_dir() / "profile").glob("*.yaml"))
EXPERIMENTS = sorted(p.stem for p in (configs_dir() / "experiment").glob("*.yaml"))
MODELS = sorted(f"model/{p.name}" for p in (configs_dir() / "model").glob("*.yaml"))
# keys that say where or how a run executes, not what it trains
IDENTITY = ("experiment", "row", "run_key", "seed_everything", "config", "profile")


def _printed(argv: list[str]) -> dict:
    """The config LightningCLI resolves for ``scenebench ARGV --print_config`` (in this process)."""
    from benchmark.cli import expand_profile, resolve_config_paths
    from benchmark.train.lightning_cli import run_lightning_cli

    out, saved = io.StringIO(), list(sys.argv)
    try:
        with contextlib.redirect_stdout(out), pytest.raises(SystemExit) as done:
            run_lightning_cli(expand_profile(resolve_config_paths(argv)) + ["--print_config"])
    finally:
        sys.argv = saved
    assert done.value.code in (0, None), out.getvalue()[-2000:]
    cfg = yaml.safe_load(out.getvalue())
    return {k: v for k, v in cfg.items() if k not in IDENTITY}


def _training_specs():
    """Every distinct training command of every profile; of a sweep (``row@value``: one override
    varied) its first and last value, which the other values resolve the same way as."""
    seen, out = set(), []
    for profile in PROFILES:
        for name in EXPERIMENTS:
            for spec in run_specs(name, profile):
                key = (profile, tuple(spec.configs), tuple(spec.overrides))
                if spec.configs and not spec.baseline and key not in seen:
                    seen.add(key)
                    out.append(spec)
    sweeps: dict[tuple, list] = {}
    for spec in out:
        if "@" in spec.row:
            sweeps.setdefault((spec.profile, spec.experiment, spec.row.split("@")[0]), []).append(spec)
    inner = {id(s) for values in sweeps.values() for s in values[1:-1]}
    return [s for s in out if id(s) not in inner]


def _contains(big, small, path="") -> list[str]:
    """Paths where ``small``'s leaves differ from ``big``'s (``big`` may hold more keys: defaults)."""
    if isinstance(small, dict):
        if not isinstance(big, dict):
            return [path or "."]
        return [d for k, v in small.items() for d in _contains(big.get(k), v, f"{path}.{k}")]
    return [] if big == small else [f"{path}: {big!r} != {small!r}"]


SPECS = _training_specs()


@pytest.mark.parametrize("spec", SPECS, ids=[f"{s.profile}-{s.row}" for s in SPECS])
def test_fit_resolves_a_row_as_run_trains_it(spec, tmp_path):
    by_hand = ["fit", "--profile", spec.profile]
    for c in spec.configs:
        by_hand += ["--config", c]
    by_hand += ["--data.data_root", str(tmp_path), *spec.overrides]
    trained = _printed(fit_command(spec, tmp_path, None))  # the runner's `fit ...`
    assert trained == _printed(by_hand)
    # and the resolver's merge (run keys, baselines, benches) is what LightningCLI parses
    expected = {k: v for k, v in spec.config.items() if k not in (*IDENTITY, "synth")}
    expected["data"]["data_root"] = str(tmp_path)
    assert _contains(trained, expected) == []


def test_overlays_apply_to_the_models_they_name():
    quick = resolve("quick", ["model/pointnet2_xyz.yaml"])
    paper = resolve("paper", ["model/pointnet2_xyz.yaml"])
    assert quick["model"]["init_args"]["backbone"]["init_args"]["npoint"] == [64, 16]
    assert "npoint" not in paper["model"]["init_args"]["backbone"]["init_args"], "paper: the model's own 512 / 128"
    default = yaml.safe_load((configs_dir() / "profile" / "quick.yaml").read_text())["trainer"]["max_epochs"]
    assert resolve("quick", ["model/resnet14_xyz.yaml"])["trainer"]["max_epochs"] == 64 != default
    assert resolve("quick", ["model/pointnet_xyz.yaml"])["trainer"]["max_epochs"] == 48 != default
    # a model the profile has no overlay for keeps the profile's own epochs (smoke has none for ResNet14)
    smoke = yaml.safe_load((configs_dir() / "profile" / "smoke.yaml").read_text())["trainer"]["max_epochs"]
    assert resolve("smoke", ["model/resnet14_xyz.yaml"])["trainer"]["max_epochs"] == smoke


PAPER_PARAMS_M = {"pointnet": 0.68, "dgcnn": 1.80, "pointnet2": 1.74, "resnet14": 21.4, "multitask": 35.3,
                  "pointnext": 1.37}  # PointNeXt-S: our count (the authors: 1.4 M), tests/models/test_pointnext.py


@pytest.mark.parametrize("profile", PROFILES)
@pytest.mark.parametrize("model", MODELS)
def test_every_model_builds_in_every_profile(model, profile, tmp_path):
    """The resolved model and data module are built (no training); widths never change with the profile."""
    from benchmark.train.checkpoints import instantiate as _instantiate
    from datamodules.datamodule import ScanNetDataModule

    cfg = resolve(profile, [model])
    net = _instantiate(cfg["model"])
    family = model.split("/")[1].split("_")[0]
    assert abs(net.reported_parameters() / 1e6 - PAPER_PARAMS_M[family]) / PAPER_PARAMS_M[family] < 0.01
    data = {k: v for k, v in cfg["data"].items()}
    data["data_root"] = str(tmp_path)
    ScanNetDataModule(**data)  # every data argument of the profile and model is accepted


def test_a_parsed_yaml_file_is_the_callers_own_copy_of_the_files_current_text(tmp_path):
    from benchmark.store.config import load_yaml

    path = tmp_path / "layer.yaml"
    path.write_text("trainer: {max_epochs: 3}\n")
    first = load_yaml(path)
    first["trainer"]["max_epochs"] = 99  # a caller's merge must not reach the next caller
    assert load_yaml(path) == {"trainer": {"max_epochs": 3}}
    path.write_text("trainer: {max_epochs: 4}\n")  # same size, written within the same clock tick
    assert load_yaml(path) == {"trainer": {"max_epochs": 4}}

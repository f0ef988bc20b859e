"""Untrusted data is never unpickled, and no name from a config leads out of its folder.

`make ui` binding 127.0.0.1 only is checked live in test_concurrency.py; a split list's scene id
that tries to leave the data root, in tests/datamodules/test_splits.py; an untrusted checkpoint
with pickled objects, in tests/benchmark/train/test_baselines.py.
"""
from __future__ import annotations

import argparse
import ast
import re

import pytest
import torch

from benchmark.errors import UsageError
from tests.reliability.conftest import REPO, write_experiment

PACKAGES = ("benchmark", "models", "datamodules")
# The one place allowed to unpickle: checkpoints this suite wrote itself (found through its own
# MLflow runs), after loading with weights_only=True has failed (benchmark/train/checkpoints.py).
TRUSTED_FALLBACK = {("benchmark/train/checkpoints.py", "load_module")}


def _calls():
    """(file, enclosing function, call node) of every call in the product code."""
    for pkg in PACKAGES:
        for path in sorted((REPO / pkg).rglob("*.py")):
            tree = ast.parse(path.read_text(), str(path))
            for fn in ast.walk(tree):
                if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    for node in ast.walk(fn):
                        if isinstance(node, ast.Call):
                            yield str(path.relative_to(REPO)), fn.name, node
            for node in tree.body:  # module-level statements
                for sub in ast.walk(node):
                    if isinstance(sub, ast.Call) and not isinstance(node, (ast.FunctionDef, ast.ClassDef)):
                        yield str(path.relative_to(REPO)), "<module>", sub


def _name(call: ast.Call) -> str:
    return ast.unparse(call.func)


def _kw(call: ast.Call, key: str):
    kw = next((k for k in call.keywords if k.arg == key), None)
    return ast.unparse(kw.value) if kw is not None else None


def test_no_unpickling_of_untrusted_files():
    bad = []
    for file, fn, call in _calls():
        name = _name(call)
        where = f"{file}:{call.lineno} ({fn}): {ast.unparse(call)[:100]}"
        unsafe = (
            (name == "torch.load" and _kw(call, "weights_only") != "True")
            or (name in ("np.load", "numpy.load") and _kw(call, "allow_pickle") != "False")
            or re.fullmatch(r"(pickle|cPickle|dill|joblib)\.loads?", name) is not None
            or (name.endswith("load_from_checkpoint") and _kw(call, "weights_only") != "True"
                and (file, fn) not in TRUSTED_FALLBACK))
        if unsafe:
            bad.append(where)
    assert not bad, "unpickling that could run code from a file:\n" + "\n".join(bad)


def test_resuming_a_fit_refuses_pickled_objects(tmp_path):
    """The checkpoint reader `scenebench fit` resumes through holds the file to plain data."""
    from benchmark.train.checkpoints import AtomicCheckpointIO

    io = AtomicCheckpointIO()
    plain, odd = tmp_path / "plain.ckpt", tmp_path / "odd.ckpt"
    io.save_checkpoint({"epoch": 3, "state_dict": {"w": torch.ones(2)}}, plain)
    io.save_checkpoint({"epoch": 3, "hyper_parameters": argparse.Namespace(a=1)}, odd)
    assert io.load_checkpoint(plain)["epoch"] == 3
    with pytest.raises(Exception, match="(?i)weights_only|unpickl"):
        io.load_checkpoint(odd)


def test_make_ui_binds_loopback_only():
    recipe = (REPO / "Makefile").read_text().split("\nui:", 1)[1].split("\n\n", 1)[0]
    assert re.search(r"--host 127\.0\.0\.1\b", recipe) and "0.0.0.0" not in recipe, recipe


@pytest.mark.parametrize("config", ["../../../etc/passwd", "/etc/passwd", "model/../../../pyproject.toml"])
def test_experiment_configs_cannot_leave_the_configs_folder(tmp_path, config):
    from benchmark.experiments.specs import run_specs

    exp = write_experiment(tmp_path / "evil.yaml", "evil", [{"row": "r", "method": "m", "configs": [config]}])
    with pytest.raises(UsageError, match="is not a packaged config"):
        run_specs(str(exp), "smoke")


def test_packaged_configs_are_accepted():
    from benchmark.experiments.specs import run_specs

    specs = run_specs("table1", "smoke")
    assert all(p.is_file() for s in specs for p in s.config_paths)


@pytest.mark.parametrize("profile", ["../experiment/table1", "../../../../etc/hostname", "/etc/hostname"])
def test_profile_is_a_name_not_a_path(profile):
    from benchmark.cli import expand_profile

    with pytest.raises(UsageError, match="unknown profile"):
        expand_profile(["fit", "--profile", profile])


def test_shipped_split_lists_hold_only_scene_ids():
    from datamodules.splits import _LIST_FILES, shipped_list

    for split in _LIST_FILES:
        for part in ("train", "val", "test"):
            ids = shipped_list(split, part)  # raises on anything but sceneXXXX_YY
            assert ids and all("/" not in s and ".." not in s for s in ids)


def test_an_id_in_the_cache_manifest_cannot_name_a_path(tmp_path):
    """The datamodule joins ids from the manifest to the cache folder: only plain names are used."""
    import json

    from datamodules.datamodule import DataError, ScanNetDataModule

    cache = tmp_path / "cache"
    cache.mkdir()
    (cache / "manifest.json").write_text(json.dumps({"scans": {
        "scene0000_00": {"status": "ok", "scene_type": 3}, "../../outside": {"status": "ok", "scene_type": 3}}}))
    dm = ScanNetDataModule(data_root=str(tmp_path), cache_dir=str(cache))
    with pytest.raises(DataError, match="invalid scan id '../../outside'"):
        dm.available()

"""benchmark.experiments.specs: how an experiment's YAML expands into runs."""
import pytest

from benchmark.experiments.specs import run_specs


def test_a_row_limited_to_profiles_runs_only_there(tmp_path):
    exp = tmp_path / "exp.yaml"
    exp.write_text("name: exp\nsource: table1\nrows:\n"
                   "  - {row: pointnet_xyz, method: PointNet}\n"
                   "  - {row: dgcnn_xyz, method: DGCNN, profiles: [quick, paper]}\n"
                   "evaluate: {key: data.crop_ratio, values: {smoke: [1.0], quick: [1.0, 0.5]}}\n")
    assert [s.row for s in run_specs(str(exp), "smoke")] == ["pointnet_xyz@1.0"]
    quick = run_specs(str(exp), "quick")
    assert [s.row for s in quick if s.seed == 0] == ["pointnet_xyz@1.0", "pointnet_xyz@0.5",
                                                     "dgcnn_xyz@1.0", "dgcnn_xyz@0.5"]
    assert {s.seed for s in quick} == {0, 1}, "an evaluation runs on every seed of its source"


def test_a_profile_a_study_gives_no_values_has_no_runs_of_it(tmp_path, monkeypatch):
    from benchmark.errors import UsageError
    from benchmark.run.runner import run_experiment

    copy = _configs_copy(tmp_path, monkeypatch)
    (copy / "profile" / "mine.yaml").write_text((copy / "profile" / "smoke.yaml").read_text())
    assert run_specs("sparsity-curve", "mine") == [] and run_specs("crop-curve", "mine") == []
    assert len(run_specs("table1", "mine")) == len(run_specs("table1", "smoke"))  # rows without values: all run
    monkeypatch.chdir(tmp_path)
    with pytest.raises(UsageError, match="'sparsity-curve' has no runs for profile 'mine'"):
        run_experiment("sparsity-curve", "mine")
    assert not (tmp_path / "data").exists(), "refused before any data is made"


def test_smoke_evaluates_fewer_rows_and_quick_every_deep_row():
    for name in ("table2", "figures"):
        assert len(run_specs(name, "smoke")) == 2
        assert len(run_specs(name, "quick")) == 9 * 2  # every deep row of the paper, two seeds
    assert len(run_specs("sparsity-curve", "smoke")) == 4  # 2 rows x 2 point counts
    assert len(run_specs("sparsity-curve", "quick")) == 16  # 2 rows x 4 point counts x 2 seeds (C8 gets an interval)


# --- run keys ------------------------------------------------------------------------------------
def _configs_copy(tmp_path, monkeypatch):
    """A private copy of the packaged configs that the resolver reads instead."""
    import shutil

    from benchmark.experiments import specs as experiments
    from benchmark.store import config

    copy = tmp_path / "configs"
    shutil.copytree(config.configs_dir(), copy)
    monkeypatch.setattr(config, "configs_dir", lambda: copy)
    monkeypatch.setattr(experiments, "configs_dir", lambda: copy)
    return copy


def _keys(profile="quick"):
    return {s.row: s.run_key for s in run_specs("table1", profile)}


def test_run_key_ignores_comments_and_key_order(tmp_path, monkeypatch):
    import yaml

    copy = _configs_copy(tmp_path, monkeypatch)
    before = _keys()
    profile = copy / "profile" / "quick.yaml"
    profile.write_text("# a corrected comment: 16 epochs\n" + profile.read_text().replace("# quick", "# Quick"))
    model = copy / "model" / "pointnet2_xyz.yaml"
    cfg = yaml.safe_load(model.read_text())
    model.write_text(yaml.safe_dump(dict(reversed(list(cfg.items()))), sort_keys=False))  # no comments, keys reversed
    assert _keys() == before


@pytest.mark.parametrize("overlay, old, new, changed", [
    ("pointnet2.yaml", "npoint: [64, 16]", "npoint: [64, 8]", {"pointnet2_xyz", "pointnet2_color"}),
    # class_hist_pred reads multitask_color's network: a new multi-task run is a new histogram run
    ("multitask.yaml", "{name: classifier, epochs: 4", "{name: classifier, epochs: 5",
     {"multitask_color", "class_hist_pred"}),
])
def test_run_key_changes_with_a_value_of_any_layer(tmp_path, monkeypatch, overlay, old, new, changed):
    copy = _configs_copy(tmp_path, monkeypatch)
    before = _keys()
    path = copy / "profile" / "quick" / overlay
    assert old in path.read_text()
    path.write_text(path.read_text().replace(old, new))
    after = _keys()
    assert {r for r in before if before[r] != after[r]} == changed


def test_a_row_that_reads_another_rows_model_is_new_when_that_model_is():
    """class_hist_pred labels points with multitask_color's network: a new multi-task config is a
    new predicted-histogram run too, and the baseline is told which run (its run key) to read."""
    specs = run_specs("table1", "quick")
    keys = {(s.row, s.seed): s.run_key for s in specs}
    for s in specs:
        want = {"multitask_color": keys[("multitask_color", s.seed)]} if s.row == "class_hist_pred" else {}
        assert s.after_keys == want, s.row


def test_run_key_holds_the_data_identity():
    a = {s.row: s.run_key for s in run_specs("table1", "smoke", data={"source": "synthetic", "fingerprint": "aa"})}
    b = {s.row: s.run_key for s in run_specs("table1", "smoke", data={"source": "scannet", "fingerprint": "aa"})}
    c = {s.row: s.run_key for s in run_specs("table1", "smoke", data={"source": "synthetic", "fingerprint": "bb"})}
    same = {s.row: s.run_key for s in run_specs("table1", "smoke", data={"fingerprint": "aa", "source": "synthetic"})}
    assert a == same
    assert all(a[r] != b[r] and a[r] != c[r] for r in a)
    # evaluation runs inherit it through their source run
    ev = [s.run_key for s in run_specs("crop-curve", "smoke", data={"source": "synthetic", "fingerprint": "aa"})]
    ev2 = [s.run_key for s in run_specs("crop-curve", "smoke", data={"source": "synthetic", "fingerprint": "bb"})]
    assert not set(ev) & set(ev2)


def test_a_store_never_mixes_datasets_and_knows_the_same_data_elsewhere(tmp_path, monkeypatch):
    """One store, three data folders: A, B (other scans) and a copy of A. B retrains, the copy of A
    does not, and each table reads only its own data's runs."""
    import shutil

    import mlflow

    from benchmark.report import table1_frame
    from benchmark.run.runner import run_experiment
    from benchmark.store.dataset import DataRef
    from datamodules.prepare import prepare
    from tests.conftest import write_tiny_dataset

    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path}/mlflow.db")
    monkeypatch.chdir(tmp_path)
    roots = {}
    for name, seed in (("a", 0), ("b", 7)):
        roots[name] = tmp_path / name
        write_tiny_dataset(roots[name], num_spaces=8, n=600, seed=seed)
        prepare(roots[name] / "scans", roots[name] / "cache", workers=1, progress=False)
    roots["a_copy"] = tmp_path / "elsewhere" / "a"
    shutil.copytree(roots["a"], roots["a_copy"])
    exp = tmp_path / "exp.yaml"
    exp.write_text("name: datakeys\nrows:\n"
                   "  - {row: colour_hist, method: Colour histogram, input: colour, baseline: colour_histogram}\n"
                   "  - {row: class_hist_oracle, method: oracle, input: labels, baseline: class_histogram_oracle}\n")

    def runs():
        mlflow.set_tracking_uri(f"sqlite:///{tmp_path}/mlflow.db")
        return mlflow.search_runs(experiment_names=["datakeys"])

    assert run_experiment(str(exp), "smoke", data="scannet", scannet_root=str(roots["a"])) == 0
    assert len(runs()) == 2
    assert run_experiment(str(exp), "smoke", data="scannet", scannet_root=str(roots["b"])) == 0
    assert len(runs()) == 4, "other data: its own runs"
    assert run_experiment(str(exp), "smoke", data="scannet", scannet_root=str(roots["a_copy"])) == 0
    assert len(runs()) == 4, "the same data in another folder is the same data"
    r = runs()
    tables = {k: table1_frame(str(exp), "smoke", data=DataRef("scannet", roots[k])) for k in roots}
    for k, fp_root in (("a", "a"), ("b", "b"), ("a_copy", "a")):
        t = tables[k].set_index("row")
        for row in ("colour_hist", "class_hist_oracle"):
            mine = r[(r["tags.row"] == row) & (r["tags.data_root"] == str(roots[fp_root]))]
            assert len(mine) == 1 and t.loc[row, "seeds"] == 1
            assert t.loc[row, "run_ids"] == mine.iloc[0]["run_id"]


def test_an_evaluation_whose_claim_was_lost_meanwhile_records_nothing(pointnet_checkpoint, train_dataset, tmp_path,
                                                                      monkeypatch):
    """The taker evaluates the run again and records it: the runner that lost its claim (stopped
    past the expiry) must not record a second result beside the taker's."""
    from mlflow.tracking import MlflowClient

    from benchmark.experiments.specs import finished_run, source_spec
    from benchmark.run import claims
    from benchmark.run.runner import _evaluate
    from benchmark.store import tracking

    ckpt, _ = pointnet_checkpoint
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'm.db'}")
    spec = next(s for s in run_specs("crop-curve", "smoke") if s.is_evaluation)
    source = source_spec(spec)
    client = MlflowClient(f"sqlite:///{tmp_path / 'm.db'}")
    run = client.create_run(client.create_experiment(source.experiment), run_name=source.row,
                            tags={"run_key": source.run_key, "row": source.row, "run_dir": str(ckpt.parent)})
    client.set_terminated(run.info.run_id, "FINISHED")  # the finished training run it evaluates

    held = claims.try_claim(spec.run_key)
    held.lost.set()  # as its heartbeat sets it on finding the claim expired and taken over
    assert not _evaluate(spec, train_dataset, held=held)
    held.release(False)
    assert tracking.find_runs(spec.experiment, run_key=spec.run_key) == []
    taker = claims.try_claim(spec.run_key)
    assert _evaluate(spec, train_dataset, held=taker)
    taker.release(True)
    assert finished_run(spec) is not None and len(tracking.find_runs(spec.experiment, run_key=spec.run_key)) == 1


def test_a_runs_epochs_are_its_max_epochs_or_its_stages_and_the_doubling_test_doubles_them(tmp_path, monkeypatch):
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")  # an empty store
    table1 = {s.row: s for s in run_specs("table1", "quick") if s.seed == 0}
    stages = next(c for c in table1["multitask_color"].config["trainer"]["callbacks"]
                  if isinstance(c, dict) and c["class_path"].endswith("StagedMultiTaskSchedule"))["init_args"]["stages"]
    assert table1["multitask_color"].epochs == sum(s["epochs"] for s in stages)
    assert table1["pointnet_xyz"].epochs == table1["pointnet_xyz"].config["trainer"]["max_epochs"]
    assert table1["colour_hist"].epochs is None, "a baseline trains no epochs"
    doubled = {s.row: s for s in run_specs("convergence", "quick") if s.seed == 0}
    trained = {r for r, s in table1.items() if s.epochs}
    assert set(doubled) == trained
    assert all(doubled[r].epochs == 2 * table1[r].epochs for r in trained)
    assert {s.cost_of for s in doubled.values()} == {"table1"}, "Table 1's costs stand in for the doubled runs'"
    assert {s.cost_of for s in table1.values()} == {""}

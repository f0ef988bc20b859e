"""The run folder of a plain ``scenebench fit``: what names it and what does not."""
import copy

from benchmark.lightning_cli import fit_config_hash

SCHEDULE = "models.multitask.StagedMultiTaskSchedule"
STAGES = [{"name": "segmentation", "epochs": 3, "alpha": 0.0, "freeze": [],
           "optimizer": {"name": "adam", "lr": 1e-3}, "scheduler": "poly"},
          {"name": "finetune", "epochs": 1, "alpha": 0.5, "freeze": [],
           "optimizer": {"name": "adam", "lr": 1e-4}, "scheduler": "none", "batch_size": 16}]


def _cfg(stages=STAGES, extra=()):
    callbacks = [{"class_path": SCHEDULE, "init_args": {"stages": copy.deepcopy(stages)}}] if stages else []
    callbacks += [{"class_path": c, "init_args": {}} for c in extra]
    return {"model": {"class_path": "models.lit.MultiTaskModule", "init_args": {"lr": 1e-3}},
            "trainer": {"max_epochs": 4, "devices": 1, "callbacks": callbacks or None},
            "data": {"batch_size": 4, "num_workers": 0, "data_root": "data/quick"},
            "seed_everything": 0, "experiment": "scenebench", "row": ""}


def test_another_stage_schedule_is_another_run_folder():
    longer = copy.deepcopy(STAGES)
    longer[1]["epochs"] = 7
    faster = copy.deepcopy(STAGES)
    faster[1]["optimizer"]["lr"] = 1e-3
    hashes = {fit_config_hash(_cfg(s)) for s in (STAGES, longer, faster, None)}
    assert len(hashes) == 4


def test_a_callback_that_only_disturbs_the_run_keeps_its_folder():
    # the kill + resume tests inject these and resume without them
    plain = fit_config_hash(_cfg())
    assert fit_config_hash(_cfg(extra=["tests.helpers.kill.KillAtEpochStart"])) == plain
    assert fit_config_hash(_cfg(extra=["tests.reliability.faults.KillMidEpoch",
                                       "tests.reliability.faults.SlowSteps"])) == plain
    assert fit_config_hash(_cfg(None, extra=["tests.helpers.kill.KillAtEpochStart"])) == fit_config_hash(_cfg(None))
    # a class that cannot be looked up counts: another run, never a wrong resume
    assert fit_config_hash(_cfg(extra=["no_such_module.Callback"])) != plain


def test_where_and_how_a_run_executes_does_not_name_it():
    a, b = _cfg(), _cfg()
    b["trainer"]["devices"], b["data"]["num_workers"], b["experiment"], b["row"] = 2, 4, "other", "x"
    assert fit_config_hash(a) == fit_config_hash(b)
    b["data"]["batch_size"] = 8
    assert fit_config_hash(a) != fit_config_hash(b)

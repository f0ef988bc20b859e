"""The run folder of a plain ``scenebench fit``: what names it and what does not; its DDP ranks' lifeline."""
import copy
import subprocess
import sys
import time
from pathlib import Path

import pytest

from benchmark.train.lightning_cli import fit_config_hash
from tests.helpers.processes import alive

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


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_a_ddp_rank_dies_with_the_rank_that_launched_it(tmp_path):
    """Lightning's DDP launcher starts rank 1 by re-running rank 0's command line with LOCAL_RANK=1.
    The runner kills rank 0 when it loses the run's claim: rank 1 must go with it, not live on
    (with gloo it died at its next all-reduce, with a traceback; NCCL can block until its timeout)."""
    pid_file = tmp_path / "rank1.pid"
    rank1 = ("import os, sys, time; from benchmark.train.lightning_cli import die_with_launcher; die_with_launcher(); "
             f"open({str(pid_file)!r}, 'w').write(str(os.getpid())); time.sleep(120)")
    launcher = ("import os, subprocess, sys, time; "
                f"subprocess.Popen([sys.executable, '-c', {rank1!r}], env=dict(os.environ, LOCAL_RANK='1')); "
                "time.sleep(120)")
    rank0 = subprocess.Popen([sys.executable, "-c", launcher], cwd=Path(__file__).resolve().parents[3])
    try:
        deadline = time.time() + 60
        while not pid_file.exists() or not pid_file.read_text():
            assert time.time() < deadline and rank0.poll() is None, "rank 1 never started"
            time.sleep(0.2)
        pid = int(pid_file.read_text())
        rank0.kill()
        rank0.wait()
        deadline = time.time() + 10
        while alive(pid):
            assert time.time() < deadline, "rank 1 outlived rank 0"
            time.sleep(0.1)
    finally:
        rank0.kill()


def _resume_warning_shown(epoch_end_checkpoints: bool) -> bool:
    """Lightning's own text of the warning, so that a rewording in a new release shows here."""
    import inspect
    import re
    import warnings

    from lightning.pytorch.loops import training_epoch_loop

    from benchmark.train.lightning_cli import ignore_known_warnings, ignore_mid_epoch_resume_warning

    text = re.search(r'"(You\'re resuming from a checkpoint that ended before the epoch ended[^"]*)"',
                     inspect.getsource(training_epoch_loop))
    assert text, "Lightning no longer gives the mid-epoch resume warning"
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        ignore_known_warnings()
        if epoch_end_checkpoints:
            ignore_mid_epoch_resume_warning()
        warnings.warn(text.group(1) + " This can cause unreliable results.", UserWarning, stacklevel=1)
    return len(seen) == 1


def test_the_mid_epoch_resume_warning_is_ignored_only_where_every_checkpoint_ends_an_epoch():
    from lightning.pytorch import Trainer

    from benchmark.train.lightning_cli import validates_at_epoch_ends_only

    def trainer(**kw):
        return Trainer(logger=False, enable_checkpointing=False, enable_progress_bar=False, **kw)

    assert validates_at_epoch_ends_only(trainer()) and validates_at_epoch_ends_only(trainer(check_val_every_n_epoch=2))
    assert not validates_at_epoch_ends_only(trainer(val_check_interval=0.5))
    assert not validates_at_epoch_ends_only(trainer(val_check_interval=10))
    assert not _resume_warning_shown(epoch_end_checkpoints=True)
    assert _resume_warning_shown(epoch_end_checkpoints=False)

"""The LightningCLI behind ``scenebench fit|validate|test|predict``.

Around Lightning's own CLI it adds what a benchmark run needs: a stable run folder per
(config hash, seed) holding the checkpoints and the MLflow run id, so that an interrupted
``fit`` resumes from ``last.ckpt`` into the same MLflow run; the MLflow logger with the
provenance tags; the resolved config as params and as ``config.yaml``.
"""
from __future__ import annotations

import importlib
import json
import os
import sys
from pathlib import Path

import torch
from lightning.pytorch import Trainer
from lightning.pytorch.callbacks import ModelCheckpoint
from lightning.pytorch.cli import LightningCLI
from lightning.pytorch.plugins.io import CheckpointIO

from benchmark.store import tracking
from benchmark.train.callbacks import BestLastTracker, CostMeter, ProgressLines, StepSeeder, ValidateLastEpoch
from benchmark.train.checkpoints import AtomicCheckpointIO, check_checkpoint
from benchmark.train.provenance import (
    TEST_PREDICTIONS,
    ScenebenchLogger,
    config_hash,
    flatten,
    run_tags,
    write_predictions,
)
from datamodules.datamodule import ScanNetDataModule
from datamodules.prepare import write_text_atomic
from models.lit import SceneModule


def checkout_relative(path: Path) -> str:
    """A run folder as its record keeps it: relative to the checkout the fit ran in (its working
    directory), so a record names no machine's absolute path; a folder outside it stays absolute."""
    full = Path(path).resolve()
    try:
        return full.relative_to(Path.cwd().resolve()).as_posix()
    except ValueError:
        return str(full)


SEGMENTATION_CHECKPOINT = "best_seg"  # <run_dir>/best_seg.ckpt: the epoch of the best val/seg_miou

# Keys that say how or where a run executes, not what it computes: left out of the config hash.
_RUN_KEYS = ("experiment", "row", "profile", "run_root", "ckpt_path", "config", "seed_everything", "synth", "run_key",
             "slurm")
_TRAINER_RUN_KEYS = ("logger", "callbacks", "default_root_dir", "enable_progress_bar", "devices",
                     "num_nodes", "accelerator", "strategy", "enable_model_summary")
_DATA_RUN_KEYS = ("num_workers", "prepare_workers", "cache_dir")


def _affects_results(callback) -> bool:
    """Whether a config's callback changes what a run computes (the multi-task stage schedule),
    so that it belongs in the config hash. A callback class that only watches or disturbs a run
    (a test's injected fault, a progress printer) says ``affects_results = False``: a run killed
    by it resumes, without it, in the same folder. Unknown classes count."""
    path = callback.get("class_path") if isinstance(callback, dict) else None
    if not path:
        return True
    module, _, name = path.rpartition(".")
    try:
        cls = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError):
        return True
    return bool(getattr(cls, "affects_results", True))


def fit_config_hash(cfg: dict) -> str:
    """The config hash that names a plain ``fit``'s run folder: what the run computes, without
    where or how it runs (the seed names the folder separately)."""
    core = {k: v for k, v in cfg.items() if k not in _RUN_KEYS}
    trainer = core.get("trainer") or {}
    core["trainer"] = {k: v for k, v in trainer.items() if k not in _TRAINER_RUN_KEYS}
    schedule = [c for c in trainer.get("callbacks") or [] if _affects_results(c)]
    if schedule:  # another stage schedule is another run, not one to resume
        core["trainer"]["callbacks"] = schedule
    core["data"] = {k: v for k, v in (core.get("data") or {}).items() if k not in _DATA_RUN_KEYS and k != "seed"}
    return config_hash(core)


def accumulation(effective: int, batch_size: int, devices=None, num_nodes=None) -> int:
    """Batches whose gradients make one optimiser step of ``effective`` scenes: the paper's batch of
    16 on a device that holds only a smaller batch (the paper profile's ``effective_batch_size``)."""
    from benchmark.errors import UsageError

    replicas = (devices if isinstance(devices, int) and devices > 0 else 1) * (num_nodes or 1)
    per_step = batch_size * replicas
    if effective < 1 or effective % per_step:
        raise UsageError(f"effective_batch_size {effective} is not a multiple of data.batch_size {batch_size}"
                         + (f" x {replicas} devices (try --data.batch_size {max(1, effective // replicas)})"
                            if replicas > 1 else ""))
    return effective // per_step


class SceneCLI(LightningCLI):
    def add_arguments_to_parser(self, parser) -> None:
        parser.add_argument("--experiment", type=str, default="scenebench", help="MLflow experiment name")
        parser.add_argument("--row", type=str, default="", help="table row this run belongs to")
        parser.add_argument("--profile", type=str, default="custom", help="smoke, quick or paper")
        parser.add_argument("--run_key", type=str, default="",
                            help="identity given by `scenebench run` (hash of its configs, row and seed)")
        parser.add_argument("--run_root", type=str, default="runs",
                            help="folder of the run folders (checkpoints, MLflow run id)")
        parser.add_argument("--synth", type=dict, default={},
                            help="embedded dataset of the profile: scans, seed, scale (used by `scenebench data`)")
        parser.add_argument("--slurm", type=dict, default={},
                            help="SLURM resources of the profile (used by `scenebench run --launcher slurm`)")
        parser.add_argument("--effective_batch_size", type=int | None, default=None,
                            help="scenes per optimiser step; with a smaller data.batch_size the gradients of "
                                 "effective / (batch_size x devices) batches are accumulated")
        parser.link_arguments("seed_everything", "data.seed")

    def before_instantiate_classes(self) -> None:
        """The trainer's numbers checked before anything is built (the data's in ScanNetDataModule)."""
        from benchmark.errors import UsageError

        cfg = self.config[self.subcommand] if self.subcommand else self.config
        trainer = cfg.get("trainer") or {}
        checks = [("max_epochs", lambda v: v is None or v == -1 or v >= 1, "an integer >= 1 (or -1: no limit)"),
                  ("check_val_every_n_epoch", lambda v: v is None or v >= 1, "an integer >= 1"),
                  ("accumulate_grad_batches", lambda v: v is None or v >= 1, "an integer >= 1"),
                  ("num_sanity_val_steps", lambda v: v is None or v >= -1, "an integer >= -1")]
        for key, ok, what in checks:
            value = trainer.get(key)
            if not ok(value):
                raise UsageError(f"trainer.{key} must be {what} (got {value!r})")
        effective = cfg.get("effective_batch_size")
        batch = cfg.get("data.batch_size")
        if effective is not None and isinstance(batch, int) and batch >= 1:  # a bad batch: the data module says so
            cfg["trainer.accumulate_grad_batches"] = accumulation(effective, batch,
                                                                  trainer.get("devices"), trainer.get("num_nodes"))

    def _parse_ckpt_path(self) -> None:
        # The config defines the model; a checkpoint only brings weights, checked against that model
        # (check_checkpoint) so that one of another architecture is one clear error.
        return

    # --- identity of a run ---------------------------------------------------------------------
    def _plain_config(self) -> dict:
        cfg = self.config[self.subcommand] if self.subcommand else self.config
        return json.loads(json.dumps(cfg.as_dict(), default=str))

    def run_identity(self) -> tuple[str, int, dict]:
        cfg = self._plain_config()
        return fit_config_hash(cfg), int(cfg.get("seed_everything") or 0), cfg

    def run_dir(self) -> Path:
        # `scenebench run` names the run by its run_key, which covers every config value (the
        # stage schedule among the callbacks too) and the data; a plain fit by its config hash.
        h, seed, cfg = self.run_identity()
        key = cfg.get("run_key") or h
        return Path(cfg.get("run_root") or "runs") / (cfg.get("experiment") or "scenebench") / f"{key}-s{seed}"

    # --- trainer with logger, checkpoints and provenance ---------------------------------------
    def _instantiate_trainer(self, config: dict, callbacks: list):
        h, seed, cfg = self.run_identity()
        run_dir = self.run_dir()
        if self.subcommand == "fit" and (run_dir / "finished").exists():
            # A finished run asked for again by a plain `fit` starts afresh (`scenebench run` skips it).
            for p in run_dir.glob("*"):
                p.unlink()
        run_dir.mkdir(parents=True, exist_ok=True)
        for tmp in run_dir.glob(".*.ckpt.*.tmp"):  # a save that a killed process never finished
            tmp.unlink(missing_ok=True)
        run_id_file = run_dir / "mlflow_run_id"
        run_id = run_id_file.read_text().strip() if run_id_file.exists() and self.subcommand == "fit" else None
        # The checkpoints stay in the run folder only (resume, evaluation, classify read them there;
        # the run's `run_dir` tag points to it): copying them into MLflow doubled the disk use.
        experiment = cfg.get("experiment") or "scenebench"
        tracking.experiment_id(tracking.client(), experiment)  # created as a model-training experiment
        logger = ScenebenchLogger(experiment_name=experiment, run_name=cfg.get("row") or None,
                                  tracking_uri=tracking.tracking_uri(), log_model=False, run_id=run_id)
        config["logger"] = logger
        config["default_root_dir"] = str(run_dir)
        config.setdefault("callbacks", [])
        if config["callbacks"] is None:
            config["callbacks"] = []
        config["callbacks"] += [
            ModelCheckpoint(dirpath=run_dir, filename="best", monitor="val/acc", mode="max", save_last=True,
                            auto_insert_metric_name=False, enable_version_counter=False),
            BestLastTracker(), StepSeeder(seed), CostMeter(), ValidateLastEpoch()]
        if not config.get("enable_progress_bar", True):  # logs and shared terminals: plain lines instead
            where = cfg.get("experiment") or "fit"
            config["callbacks"].append(ProgressLines(f"[{where} {cfg.get('row') or 'run'} s{seed}]"))
        if hasattr(self.model, "seg_metrics"):  # the multi-task net: its best segmentation feeds the
            # predicted-label histogram, whatever epoch classified best
            config["callbacks"].append(ModelCheckpoint(
                dirpath=run_dir, filename=SEGMENTATION_CHECKPOINT, monitor="val/seg_miou", mode="max",
                auto_insert_metric_name=False, enable_version_counter=False))
        plugins = config.get("plugins") or []
        plugins = list(plugins) if isinstance(plugins, (list, tuple)) else [plugins]
        if not any(isinstance(p, CheckpointIO) for p in plugins):
            config["plugins"] = plugins + [AtomicCheckpointIO()]
        trainer = super()._instantiate_trainer(config, callbacks)
        if validates_at_epoch_ends_only(trainer):
            ignore_mid_epoch_resume_warning()
        self._provenance = (h, seed, cfg, run_dir, logger)
        return trainer

    def _record_provenance(self) -> None:
        h, seed, cfg, run_dir, logger = self._provenance
        import yaml

        # Creating the MLflow run and naming it in the run folder come first and together: a runner
        # killed while the tags and config below are logged (a second or more on a busy store) then
        # resumes into this run instead of leaving it RUNNING forever beside a new one.
        write_text_atomic(run_dir / "mlflow_run_id", logger.run_id)
        dm = self.datamodule
        tags = run_tags(cfg.get("experiment"), cfg.get("row"), cfg.get("profile"), seed, cfg.get("run_key") or h,
                        dm.data_root if dm is not None else None, self.subcommand,
                        cache_dir=dm.cache_dir if dm is not None else None, config_hash=h,
                        run_dir=checkout_relative(run_dir), params_m=f"{self.model.reported_parameters() / 1e6:.4f}",
                        params_total_m=f"{self.model.num_parameters() / 1e6:.4f}",
                        precision=self.model.effective_precision(self.trainer.strategy.root_device.type),
                        **{"precision.effective": self.model.precision_text(self.trainer.strategy.root_device.type)})
        logger.set_tags(tags)
        data_keys = ("input", "num_points", "voxel_size", "use_color", "voxel_num_points", "seed")
        self.model.scenebench_config = {"model": cfg["model"],
                                        "data": {k: cfg["data"].get(k) for k in data_keys}}
        logger.log_config(flatten({k: v for k, v in cfg.items() if k != "config"}),
                          yaml.safe_dump(cfg, sort_keys=False))

    def before_fit(self) -> None:
        if not _is_main_process():  # DDP children: rank 0 prepared the data and owns the MLflow run
            return
        self.datamodule.prepare_data()  # fail before the run exists when the data is missing
        self.datamodule.prepared = True
        self._record_provenance()
        last = self.run_dir() / "last.ckpt"
        if last.exists() and self.config_init[self.subcommand].get("ckpt_path") is None:
            self.config_init[self.subcommand]["ckpt_path"] = str(last)

    def after_fit(self) -> None:
        if self.trainer.interrupted:
            return
        if self.datamodule.labelled_test:
            self._test_best()
        if self.trainer.is_global_zero:
            (self.run_dir() / "finished").write_text(self.trainer.logger.run_id)

    def _test_best(self) -> None:
        """The held-out test: once, at the best validation epoch's checkpoint (``best.ckpt``),
        after the last epoch, so that choosing the epoch never sees a test scan. A run killed
        here resumes at its end and tests again: only a finished run's numbers count. The time
        split is logged again with the test in it (CostMeter logged it at the end of the fit)."""
        from benchmark.train import timing

        best = self.run_dir() / "best.ckpt"
        with timing.spent("test"):
            self.trainer.test(self.model, datamodule=self.datamodule, ckpt_path=str(best), verbose=False)
        logger = self.trainer.logger
        if not self.trainer.is_global_zero or not isinstance(logger, ScenebenchLogger):
            return
        done = self.trainer.callback_metrics
        logger.log_metrics({f"test_{k}": float(done[f"test/{k}"]) for k in ("acc", "miou") if f"test/{k}" in done},
                           step=self.trainer.current_epoch)
        cm = getattr(self.model, "last_confusion", None)
        write_predictions(logger, self.model.last_predictions.get("test", []),
                          cm.tolist() if cm is not None else None, TEST_PREDICTIONS, "confusion_test.png")
        lines = next((c for c in self.trainer.callbacks if isinstance(c, ProgressLines)), None)
        if lines is not None and "test/acc" in done:
            lines.say(f"test acc {100 * float(done['test/acc']):.1f} % on {int(done.get('test/num_scans', 0))} "
                       f"held-out scans (best validation epoch's checkpoint)")
        meter = next((c for c in self.trainer.callbacks if isinstance(c, CostMeter)), None)
        if meter is not None and meter.batch_s:
            logger.log_metrics(meter.time_split(), step=self.trainer.current_epoch)

    def before_validate(self) -> None:
        if not _is_main_process():
            return
        ckpt = self.config_init[self.subcommand].get("ckpt_path")
        if ckpt:
            check_checkpoint(str(ckpt), self.model)
        self.datamodule.prepare_data()
        self.datamodule.prepared = True
        self._record_provenance()

    before_test = before_validate


def _is_main_process() -> bool:
    return int(os.environ.get("LOCAL_RANK", "0")) == 0 and int(os.environ.get("NODE_RANK", "0")) == 0


def die_with_launcher() -> None:
    """In a rank that a launcher started (``LOCAL_RANK`` > 0: Lightning's DDP launcher re-runs the
    command line of rank 0, torchrun its agent's), ask the kernel for SIGKILL when that parent
    dies (Linux). Rank 0 is the runner's training child and is killed when the runner dies or
    loses the run's claim (benchmark/run/runner.py); without this its other ranks would live on,
    blocked in a collective or training beside the run's taker."""
    if int(os.environ.get("LOCAL_RANK", "0")) == 0 or not sys.platform.startswith("linux"):
        return
    import ctypes
    import signal

    parent = os.getppid()
    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:  # the launcher died before prctl: nobody will send the signal
        os._exit(1)


def validates_at_epoch_ends_only(trainer: Trainer) -> bool:
    """Every checkpoint is then an epoch's end: they are written at validation end."""
    return (isinstance(trainer.val_check_interval, float) and trainer.val_check_interval == 1.0
            and getattr(trainer, "_val_check_time_interval", None) is None)


def ignore_known_warnings() -> None:
    import warnings

    warnings.filterwarnings("ignore", message=".*Checkpoint directory.*exists and is not empty.*")
    warnings.filterwarnings("ignore", message=".*isinstance.treespec, LeafSpec.*")


def ignore_mid_epoch_resume_warning() -> None:
    """Only for a Trainer whose checkpoints all end an epoch (``validates_at_epoch_ends_only``)."""
    import warnings

    # Lightning takes a checkpoint for mid-epoch when the global step is no multiple of the current
    # epoch's batches: true of every epoch-end checkpoint of the multi-task net, whose stages batch
    # differently. A resume equals a straight run (tests/models/test_multitask.py). With validation
    # inside epochs (val_check_interval) the warning stands: it is true there.
    warnings.filterwarnings("ignore", message=".*resuming from a checkpoint that ended before the epoch ended.*")


def run_lightning_cli(args: list[str]) -> SceneCLI:
    die_with_launcher()
    torch.set_float32_matmul_precision("high")
    ignore_known_warnings()
    # Through sys.argv rather than args=: DDP's launcher re-runs sys.argv in its child processes.
    sys.argv = sys.argv[:1] + list(args)
    return SceneCLI(SceneModule, ScanNetDataModule, subclass_mode_model=True,
                    save_config_callback=None, seed_everything_default=0,
                    trainer_defaults={"deterministic": "warn", "use_distributed_sampler": False,
                                      "enable_model_summary": False, "log_every_n_steps": 1},
                    auto_configure_optimizers=False, parser_kwargs={"parser_mode": "yaml", "exit_on_error": False})

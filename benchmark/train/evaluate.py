"""Evaluation-only runs: a trained model on edited evaluation scenes (crop, class removal).

The models are those of finished training runs (trained on complete scenes); only the
evaluation scenes change. Each variant is one MLflow run with the deep rows' tags and the same
``val/*`` metrics and ``predictions.csv``, so reports read every run alike; where the data has a
labelled test list, the variant is scored on the test scans instead (``test/*``,
``test_predictions.csv``, as a training run's test), since every study reports test. Evaluation runs in
this process with a Lightning Trainer (no logger, no checkpoints): loading the model once for
all variants costs a fraction of a subprocess per variant.
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

import torch
import yaml

from benchmark.store.tracking import recorded_run
from benchmark.train.provenance import TEST_PREDICTIONS, predictions_frame, run_tags


def evaluate_checkpoint(checkpoint: Path, data_kwargs: dict, variants: list[dict],
                        test: bool = False) -> list[tuple[dict, list, list]]:
    """[(metrics, prediction rows, test rows)] of one checkpoint on each data variant (dict of
    datamodule kwargs). ``test``: also predict the split's test scans (labels withheld), when
    there are any, for the ScanNet benchmark's submission file. With a labelled test list the
    metrics are ``test/*`` of the test scans and the prediction rows are theirs (no validation)."""
    import lightning as L

    from benchmark.train.checkpoints import load_model
    from datamodules.datamodule import ScanNetDataModule

    model, data = load_model(checkpoint)
    out = []
    for v in variants:
        dm = ScanNetDataModule(**{**data_kwargs, **{k: x for k, x in data.items() if x is not None}, **v})
        dm.prepared = True  # the source run prepared this cache
        trainer = L.Trainer(logger=False, enable_checkpointing=False, enable_progress_bar=False,
                            enable_model_summary=False, accelerator="auto", devices=1)
        dm.setup()
        if dm.labelled_test:
            trainer.test(model, datamodule=dm, verbose=False)
            rows = model.last_predictions.get("test", [])
            out.append((_scalars(trainer, "test/"), rows, rows if test else []))
            continue
        trainer.validate(model, datamodule=dm, verbose=False)
        metrics = _scalars(trainer, "val/")
        test_rows = []
        if test and dm.splits.get("test"):
            trainer.test(model, datamodule=dm, verbose=False)
            test_rows = model.last_predictions.get("test", [])
        out.append((metrics, model.last_predictions.get("val", []), test_rows))
    return out


def _scalars(trainer, prefix: str) -> dict[str, float]:
    return {k: float(x) for k, x in trainer.callback_metrics.items()
            if k.startswith(prefix) and torch.is_tensor(x) and x.ndim == 0}


def submission_text(rows: list) -> str:
    """ScanNet's scene-type benchmark format: ``scene_id id`` per line (ids 1..21), sorted by scene."""
    return "".join(f"{sid} {1 + max(range(len(p)), key=p.__getitem__)}\n" for sid, _, p in sorted(rows))


def log_evaluation_run(spec, variant: dict, metrics: dict, rows: list, source_run, data_root: Path,
                       test_rows: list | None = None) -> str:
    from mlflow.entities import Metric

    tags = run_tags(spec.experiment, spec.row, spec.profile, spec.seed, spec.run_key, data_root, "evaluate",
                    config_hash=spec.run_key, source_row=spec.params.get("source_row", ""),
                    source_run_id=source_run.info.run_id, params_m=source_run.data.tags.get("params_m", "-"),
                    method=spec.method, input=spec.input, **{f"variant.{k}": x for k, x in variant.items()})
    with recorded_run(spec.experiment, spec.row, tags) as (client, run_id):
        now = int(time.time() * 1000)
        from benchmark.train.callbacks import headline

        split = "test" if "test/acc" in metrics else "val"
        top = headline(metrics.get(f"{split}/acc"), metrics.get(f"{split}/miou"), None, None)
        client.log_batch(run_id, metrics=[Metric(k, v, now, 0) for k, v in {**metrics, **top}.items()])
        client.log_text(run_id, yaml.safe_dump({"variant": variant, "source_run": source_run.info.run_id}),
                        "config.yaml")
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / (TEST_PREDICTIONS if split == "test" else "predictions.csv")
            predictions_frame(rows).to_csv(path, index=False)
            client.log_artifact(run_id, str(path))
            if split == "test" and test_rows:
                client.log_text(run_id, submission_text(test_rows), "submission.txt")
            elif test_rows:
                path = Path(tmp) / TEST_PREDICTIONS
                predictions_frame(test_rows).to_csv(path, index=False)
                client.log_artifact(run_id, str(path))
                client.log_text(run_id, submission_text(test_rows), "submission.txt")
    return run_id

"""Table 1's predicted class histogram for any multi-task checkpoint, outside an experiment.

``python -m perf.predicted_histogram CHECKPOINT [--data-root DIR] [--seed 0]``
labels every point of every train and evaluation scan with the checkpoint's segmentation and
classifies the normalised class histograms with the Random Forest of benchmark.train.baselines, on the
checkpoint's own split and data settings (the ones Table 1's row takes from its source run).
Prints accuracy and mIoU of the evaluation scans.
Why: Table 1's row finds its network through the MLflow run of its experiment; a pilot trained
with ``scenebench fit`` (a longer segmentation stage, say) is not one.
"""
from __future__ import annotations

import argparse

from benchmark.train.baselines import NETWORK_DATA_KEYS, BaselineResult, evaluate_baseline
from perf.multitask_heads import checkpoint_data


def predicted_histogram(checkpoint: str, data_root: str | None = None, seed: int = 0) -> BaselineResult:
    data = checkpoint_data(checkpoint, data_root)
    network = {k: data[k] for k in NETWORK_DATA_KEYS if data.get(k) is not None}
    return evaluate_baseline("class_histogram_predicted", data, seed, checkpoint=checkpoint,
                             predict_kwargs=network, trusted=True)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m perf.predicted_histogram", description=__doc__.splitlines()[0])
    p.add_argument("checkpoint", help="a multi-task checkpoint of this suite (e.g. runs/scenebench/<key>-s0/best_seg.ckpt)")
    p.add_argument("--data-root", help="data root (default: the checkpoint's own)")
    p.add_argument("--seed", type=int, default=0, help="the Random Forest's seed (Table 1: the run's seed)")
    a = p.parse_args(argv)
    m = predicted_histogram(a.checkpoint, a.data_root, a.seed).main.metrics
    print(f"{a.checkpoint}: predicted class histogram, accuracy {100 * m['acc']:.1f} %, mIoU {100 * m['miou']:.1f} %")


if __name__ == "__main__":
    main()

"""One fit, evaluation or baseline: what runs inside a training process.

The Lightning CLI and its callbacks, checkpoints, the wall-time clock (``timing``), what a run
records about itself (``provenance``), evaluation of a checkpoint, ``classify`` of one scan, and
the baselines. Imports ``benchmark.store`` (and models, datamodules); never the report or the
runner.
"""

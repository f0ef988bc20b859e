# The dry run's layer, last over a row's configs (benchmark/store/config.py, `make table1 DRYRUN=1`):
# the profile's own model, data and batch settings, on a small synthetic set at the profile's
# density (data/<profile>-dryrun), for three training batches and one validation batch, so that
# every row goes through the real run's code (data module, augmentation, voxelisation, Trainer,
# checkpoints, MLflow, predictions) at the real run's size. benchmark/train/callbacks.py's CostMeter
# logs what it costs; `scenebench report table1 --dry-run` projects the full run from it.
synth: {scans: 64, test_scans: 16}
trainer:
  max_epochs: 1
  limit_train_batches: 3
  limit_val_batches: 1
  limit_test_batches: 1
  check_val_every_n_epoch: 1
  num_sanity_val_steps: 0
  enable_progress_bar: false

# Pilot of issue 57 (an experiment file, not packaged; session 34, at af764fd's code):
# `scenebench run perf/configs/pilot57_doubling.yaml --profile quick --jobs 2`, read back with
# `scenebench status perf/configs/pilot57_doubling.yaml --profile quick`: seed 0 of every trained Table 1 row at twice its
# quick epochs (the doubling test), and the multi-task net under bf16-mixed at its own and at
# doubled epochs. Rule for bf16, pinned before any number: bf16 is taken for the multi-task net
# if its seed-0 best validation accuracy at the quick epochs is at least the lower float32 seed's
# (results/quick: 285/373) minus the float32 seeds' spread (2/373), i.e. >= 283/373 = 75.87 %.
# Measured (best validation accuracy, seed 0, against results/quick's seed 0 at the quick epochs;
# the test rooms read by nothing here), session 34 on the 2-core AMD EPYC beside test runs:
# - multitask_color_bf16 (21 epochs): 75.3 % (float32: 76.9 / 76.4): below the bf16 rule, float32 stays.
# - resnet14_xyz_x2 (32 epochs): 74.8 % against 70.0: +4.8 pp.
# - resnet14_color_x2 (32 epochs): 69.4 % against 64.3: +5.1 pp.
# - pointnet2_xyz_x2 (80 epochs): 76.4 % against 73.5: +2.9 pp.
# - multitask_color_bf16_x2 (42 epochs): 81.8 % (best at epoch 40, last 80.7) against bf16 at 21 epochs: 75.3: +6.5 pp.
# - not run in session 34: dgcnn_*, pointnext_*, pointnet2_color, pointnet_*.
# Session 35 (the same box, nothing beside the pilots until the make-test measurement at the end):
# the undoubled rows, and the next doubling of the three rows that gained >= 1 pp (pointnet2_xyz_x4
# at 160, resnet14_*_x4 at 64); the multi-task net's next doubling (84 epochs, about 4 h a run in
# float32) is not piloted: the budget cannot hold it (below).
# Measured in session 35 (seed 0, best validation, against results/quick's seed 0; scans of 373):
# - dgcnn_xyz_x2 (48): 78.0 % against 71.0: +7.0 pp.   dgcnn_color_x2 (48): 76.7 against 75.1: +1.6.
# - pointnet2_color_x2 (80): 58.7 against 54.7: +4.0.   pointnet2_xyz_x4 (160): 83.6 against 76.4 at 80: +7.2.
# - pointnext_xyz_x2 (80): 76.9 against 71.0: +5.9.    pointnext_color_x2 (80): 73.5 against 68.6: +4.8.
# - resnet14_xyz_x4 (64): 79.9 against 74.8 at 32: +5.1.   resnet14_color_x4 (64): 72.7 against 69.4: +3.2.
# - pointnet_xyz_x2 (48): 59.2 against 55.5: +3.8.     pointnet_color_x2 (48): 60.6 against 58.5: +2.1.
# Every doubling gained >= 1 pp: no network is converged at any epochs piloted. The rule below,
# applied by `python -m perf.budget --times ...` one candidate at a time (gain per added hour:
# PointNet 2.95 pp for 0.22 h, ResNet14 4.97 for 0.40 and then 4.15 for 0.78; PointNeXt-S 5.36 for
# 1.1 h gave 10.10 h, DGCNN 4.29 for 1.8 h 10.79, PointNet++ 3.49 for 1.7 h 10.72, the multi-task
# net 6.5 for 4.9 h 13.9: none fit), chose PointNet 48, ResNet14 64, the others as they were;
# `make all-results` 8.98 h, Table 1's paper rows 2.15 h. A first pass of the rule counted a
# changed row's doubling test at one seed (the store had no runs at its new epochs to spread) and
# took PointNeXt-S too (9.09 h); counted at both seeds, the upper bound, it no longer fits.
# How the epochs are chosen, pinned in session 35 before any second-round number was read:
# - epochs are per network (profile/quick/<network>.yaml: a network's xyz and colour rows share
#   them). A network's doubling E -> 2E is worth taking when a row of it gained >= 1 pp by it
#   (seed 0, best validation); a network whose every row gained < 1 pp by its last doubling stays
#   at that doubling's E: converged.
# - the budgets, projected by `python -m perf.budget --profile quick` (costs.csv, the runs' training
#   and validation scaled to their epochs, JOBS=2, this box): the paper's 12 rows of Table 1 <= 4.5 h,
#   `make all-results` (the doubling test included) <= 10 h.
# - starting from the quick epochs, the doublings worth taking are taken one at a time, the one with
#   the largest mean gain of its rows per added all-results hour first, each only if both budgets
#   still hold with it; a doubling that does not fit is skipped, and its network stays where it is,
#   converged False.
# - the multi-task net's gain at 21 -> 42 is the bf16-mixed pilots' (+6.5 pp): the float32 pair was
#   not run (the doubling of a float32 stage schedule by bf16's is the proxy).
name: pilot57
rows:
- row: multitask_color_bf16_x2
  method: Multi-task bf16, stages doubled
  input: XYZ+colour
  configs:
  - model/multitask_color.yaml
  overrides:
  - --model.init_args.precision
  - bf16-mixed
  - --trainer.callbacks
  - '[{"class_path": "models.multitask.StagedMultiTaskSchedule", "init_args": {"stages": [{"alpha": 0.0, "epochs": 6, "freeze": [], "name": "segmentation", "optimizer": {"lr": 0.001, "name": "adam"}, "scheduler": "poly"}, {"alpha": 1.0, "batch_size": 16, "epochs": 8, "freeze": ["encoder", "decoder", "seg_head"], "name": "classifier", "optimizer": {"lr": 0.001, "name": "adam"}, "scheduler": "none"}, {"alpha": 0.5, "batch_size": 16, "epochs": 28, "freeze": [], "name": "finetune", "optimizer": {"lr": 0.001, "name": "adam"}, "scheduler": "poly"}]}}]'
- row: multitask_color_bf16
  method: Multi-task bf16
  input: XYZ+colour
  configs:
  - model/multitask_color.yaml
  overrides:
  - --model.init_args.precision
  - bf16-mixed
- row: resnet14_xyz_x2
  method: ResNet14
  input: XYZ only
  configs:
  - model/resnet14_xyz.yaml
  overrides:
  - --trainer.max_epochs
  - '32'
- row: resnet14_color_x2
  method: ResNet14
  input: XYZ+colour
  configs:
  - model/resnet14_color.yaml
  overrides:
  - --trainer.max_epochs
  - '32'
- row: pointnet2_xyz_x2
  method: PointNet++
  input: XYZ only
  configs:
  - model/pointnet2_xyz.yaml
  overrides:
  - --trainer.max_epochs
  - '80'
- row: dgcnn_color_x2
  method: DGCNN
  input: XYZ+colour
  configs:
  - model/dgcnn_color.yaml
  overrides:
  - --trainer.max_epochs
  - '48'
- row: pointnext_xyz_x2
  method: PointNeXt-S (not in the paper)
  input: XYZ only
  configs:
  - model/pointnext_xyz.yaml
  overrides:
  - --trainer.max_epochs
  - '80'
- row: pointnext_color_x2
  method: PointNeXt-S (not in the paper)
  input: XYZ+colour
  configs:
  - model/pointnext_color.yaml
  overrides:
  - --trainer.max_epochs
  - '80'
- row: pointnet2_color_x2
  method: PointNet++
  input: XYZ+colour
  configs:
  - model/pointnet2_color.yaml
  overrides:
  - --trainer.max_epochs
  - '80'
- row: dgcnn_xyz_x2
  method: DGCNN
  input: XYZ only
  configs:
  - model/dgcnn_xyz.yaml
  overrides:
  - --trainer.max_epochs
  - '48'
- row: pointnet_color_x2
  method: PointNet
  input: XYZ+colour
  configs:
  - model/pointnet_color.yaml
  overrides:
  - --trainer.max_epochs
  - '48'
- row: pointnet_xyz_x2
  method: PointNet
  input: XYZ only
  configs:
  - model/pointnet_xyz.yaml
  overrides:
  - --trainer.max_epochs
  - '48'
- row: pointnet2_xyz_x4
  method: PointNet++
  input: XYZ only
  configs:
  - model/pointnet2_xyz.yaml
  overrides:
  - --trainer.max_epochs
  - '160'
- row: resnet14_xyz_x4
  method: ResNet14
  input: XYZ only
  configs:
  - model/resnet14_xyz.yaml
  overrides:
  - --trainer.max_epochs
  - '64'
- row: resnet14_color_x4
  method: ResNet14
  input: XYZ+colour
  configs:
  - model/resnet14_color.yaml
  overrides:
  - --trainer.max_epochs
  - '64'
seeds:
  quick:
  - 0

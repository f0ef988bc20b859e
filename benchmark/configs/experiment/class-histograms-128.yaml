# "Geometry or semantics?" (paper section of that name): at 128 points, the class histogram of a
# segmentation network trained on 128-point clouds collapses (42 %) while the oracle histogram of
# the same 128 points holds (81 %). The multi-task net is trained on the first 128 points of each
# scan's FPS order (voxelised at the profile's voxel size, as the sparsity study's ResNet14), its
# best-segmentation checkpoint labels the same 128 points of every train and val scan, and a
# Random Forest classifies the histograms (benchmark/train/baselines.py). Finding C9 reads this study.
name: class-histograms-128
rows:
  - {row: multitask_color_128, method: Multi-task (128 points), input: XYZ+colour, configs: [model/multitask_color.yaml], overrides: [--data.voxel_num_points, "128"]}
  - {row: class_hist_oracle_128, method: "Point class histogram (oracle, 128 points)", input: "labels", baseline: class_histogram_oracle_128}
  - {row: class_hist_pred_128, method: "Point class histogram (pred, 128 points)", input: "labels", baseline: class_histogram_predicted_128, after: [multitask_color_128]}
# Two seeds in quick and paper: a study of one seed a row gives finding C9 no interval.
seeds: {smoke: [0], quick: [0, 1], paper: [0, 1]}

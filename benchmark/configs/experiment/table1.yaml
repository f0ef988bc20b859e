# Table 1 of the paper (docs/facts.md section 12): one entry per row, in the paper's order.
# `configs` are model configs under benchmark/configs/; the profile's YAML comes first and
# profile/<profile>/<family>.yaml (when present) after them, so a profile can make one model
# family cheaper (fewer PointNet++ centres, say) without touching layer widths.
# `after` rows run once the named rows have finished (the predicted-label histogram needs
# the multi-task network's segmentation).
name: table1
# `scenebench run table1 --extra-rows my_rows.yaml` adds the user's own backbones as rows
# (benchmark/experiments/user_rows.py, docs/own_model.md).
extra_rows: true
rows:
  - {row: colour_hist, method: Colour histogram, input: "colour", baseline: colour_histogram}
  - {row: class_hist_pred, method: Point class histogram (pred), input: "labels", baseline: class_histogram_predicted, after: [multitask_color]}
  - {row: class_hist_oracle, method: Point class histogram (oracle), input: "labels", baseline: class_histogram_oracle}
  - {row: pointnet_xyz, method: PointNet, input: XYZ only, configs: [model/pointnet_xyz.yaml]}
  - {row: pointnet_color, method: PointNet, input: XYZ+colour, configs: [model/pointnet_color.yaml]}
  - {row: dgcnn_xyz, method: DGCNN, input: XYZ only, configs: [model/dgcnn_xyz.yaml]}
  - {row: dgcnn_color, method: DGCNN, input: XYZ+colour, configs: [model/dgcnn_color.yaml]}
  - {row: pointnet2_xyz, method: PointNet++, input: XYZ only, configs: [model/pointnet2_xyz.yaml]}
  - {row: pointnet2_color, method: PointNet++, input: XYZ+colour, configs: [model/pointnet2_color.yaml]}
  - {row: resnet14_xyz, method: ResNet14, input: XYZ only, configs: [model/resnet14_xyz.yaml]}
  - {row: resnet14_color, method: ResNet14, input: XYZ+colour, configs: [model/resnet14_color.yaml]}
  - {row: multitask_color, method: Multi-task, input: XYZ+colour, configs: [model/multitask_color.yaml]}
# Not in the paper: a modern point backbone beside its rows (models/pointnext.py).
  - {row: pointnext_xyz, method: PointNeXt-S (not in the paper), input: XYZ only, configs: [model/pointnext_xyz.yaml], profiles: [quick, paper]}
  - {row: pointnext_color, method: PointNeXt-S (not in the paper), input: XYZ+colour, configs: [model/pointnext_color.yaml], profiles: [quick, paper]}
seeds: {smoke: [0], quick: [0, 1], paper: [0, 1, 2]}

# Table 1 on the by-scan split (data.split: scans): the same scans and val sizes per scene type as
# the room-disjoint default, drawn by scan, so that re-scans of training rooms are in validation:
# the leakage structure of the paper's own split (docs/facts.md section 6). `make table1-by-scan`
# trains it (and `make all-results`); the report of Table 1 then says by how much this protocol
# inflates each row and which claims it changes. On real ScanNet the same pair is data.split rooms
# vs paper. Smoke (CI) runs two rows; quick and paper all 12 of the paper's rows, quick at one seed
# (Table 1 itself has two): about 210 more run-minutes than Table 1's 3.9 h on 2 cores, which is why
# it is a target of its own.
name: table1-by-scan
extra_rows: true  # the user's rows of --extra-rows too, on this split
row_overrides: [--data.split, scans]
rows:
  - {row: colour_hist, method: Colour histogram, input: "colour", baseline: colour_histogram, overrides: [--data.split, scans]}
  - {row: class_hist_pred, method: Point class histogram (pred), input: "labels", baseline: class_histogram_predicted, after: [multitask_color], overrides: [--data.split, scans], profiles: [quick, paper]}
  - {row: class_hist_oracle, method: Point class histogram (oracle), input: "labels", baseline: class_histogram_oracle, overrides: [--data.split, scans], profiles: [quick, paper]}
  - {row: pointnet_xyz, method: PointNet, input: XYZ only, configs: [model/pointnet_xyz.yaml], overrides: [--data.split, scans]}
  - {row: pointnet_color, method: PointNet, input: XYZ+colour, configs: [model/pointnet_color.yaml], overrides: [--data.split, scans], profiles: [quick, paper]}
  - {row: dgcnn_xyz, method: DGCNN, input: XYZ only, configs: [model/dgcnn_xyz.yaml], overrides: [--data.split, scans], profiles: [quick, paper]}
  - {row: dgcnn_color, method: DGCNN, input: XYZ+colour, configs: [model/dgcnn_color.yaml], overrides: [--data.split, scans], profiles: [quick, paper]}
  - {row: pointnet2_xyz, method: PointNet++, input: XYZ only, configs: [model/pointnet2_xyz.yaml], overrides: [--data.split, scans], profiles: [quick, paper]}
  - {row: pointnet2_color, method: PointNet++, input: XYZ+colour, configs: [model/pointnet2_color.yaml], overrides: [--data.split, scans], profiles: [quick, paper]}
  - {row: resnet14_xyz, method: ResNet14, input: XYZ only, configs: [model/resnet14_xyz.yaml], overrides: [--data.split, scans], profiles: [quick, paper]}
  - {row: resnet14_color, method: ResNet14, input: XYZ+colour, configs: [model/resnet14_color.yaml], overrides: [--data.split, scans], profiles: [quick, paper]}
  - {row: multitask_color, method: Multi-task, input: XYZ+colour, configs: [model/multitask_color.yaml], overrides: [--data.split, scans], profiles: [quick, paper]}
seeds: {smoke: [0], quick: [0], paper: [0, 1, 2]}

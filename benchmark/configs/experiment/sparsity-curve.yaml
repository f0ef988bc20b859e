# The sparsity study (paper section "Sparsity", Fig. vary_points): accuracy vs number of input
# points, trained and evaluated at each count. PointNet++ takes a prefix of the cached FPS
# order; ResNet14 first takes that prefix, then voxelises (as the paper). `null` = all points.
name: sparsity-curve
# Smoke (CI) and quick train the xyz rows only, to keep `make test` and `make all-results` short;
# quick reaches past its own 512 points to 2048, so that saturation between 512 and 1024 shows.
rows:
  - {row: pointnet2_xyz, method: PointNet++, input: XYZ only, configs: [model/pointnet2_xyz.yaml], vary_key: data.num_points}
  - {row: pointnet2_color, method: PointNet++, input: XYZ+colour, configs: [model/pointnet2_color.yaml], vary_key: data.num_points, profiles: [paper]}
  - {row: resnet14_xyz, method: ResNet14, input: XYZ only, configs: [model/resnet14_xyz.yaml], vary_key: data.voxel_num_points}
  - {row: resnet14_color, method: ResNet14, input: XYZ+colour, configs: [model/resnet14_color.yaml], vary_key: data.voxel_num_points, profiles: [paper]}
vary:
  smoke: [32, 128]
  quick: [128, 512, 1024, 2048]
  paper: [32, 64, 128, 256, 512, 1024, 2048, 4096, 8192, 16384, null]
# Two seeds in quick and paper: a study of one seed a row gives finding C8 no interval.
seeds: {smoke: [0], quick: [0, 1], paper: [0, 1]}

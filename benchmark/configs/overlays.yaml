# Which overlay of a profile applies to which model config: profile -> model config -> overlay(s),
# applied right after the model config (benchmark/store/config.py). An overlay makes one model cheaper
# in that profile (fewer sampled centres, coarser voxels, shorter stages) and never changes a
# layer width, so parameter counts are the same in every profile.
smoke:
  model/pointnet2_xyz.yaml: profile/smoke/pointnet2.yaml
  model/pointnet2_color.yaml: profile/smoke/pointnet2.yaml
  model/multitask_color.yaml: profile/smoke/multitask.yaml
quick:
  model/pointnet_xyz.yaml: profile/quick/pointnet.yaml
  model/pointnet_color.yaml: profile/quick/pointnet.yaml
  model/resnet14_xyz.yaml: profile/quick/resnet14.yaml
  model/resnet14_color.yaml: profile/quick/resnet14.yaml
  model/pointnet2_xyz.yaml: profile/quick/pointnet2.yaml
  model/pointnet2_color.yaml: profile/quick/pointnet2.yaml
  model/dgcnn_xyz.yaml: profile/quick/dgcnn.yaml
  model/dgcnn_color.yaml: profile/quick/dgcnn.yaml
  model/multitask_color.yaml: profile/quick/multitask.yaml
  model/pointnext_xyz.yaml: profile/quick/pointnext.yaml
  model/pointnext_color.yaml: profile/quick/pointnext.yaml
paper: {}
# The dry run's own layer per model (after benchmark/configs/dryrun/base.yaml), whatever the profile.
dryrun:
  model/multitask_color.yaml: dryrun/multitask.yaml

# smoke: a whole experiment in a few minutes on 2 CPU cores, for CI and the end-to-end tests.
# Small scans (scale 0.05 -> a few thousand points), few points per scene and coarse voxels, a
# handful of epochs: enough to show every row learns (well above chance), nothing more.
# Layer widths and depths are never changed by a profile: parameter counts stay the paper's.
profile: smoke
synth: {scans: 120, seed: 0, scale: 0.05, test_scans: 40}
seed_everything: 0
# SLURM resources per job (`scenebench run --launcher slurm`, overridable there; they do not change
# the numbers, so run keys leave them out). A run longer than `time` minutes is requeued and resumes.
slurm: {cpus: 1, mem: 4, time: 30}
trainer:
  max_epochs: 3
  accelerator: cpu
  devices: 1
  enable_progress_bar: false
  num_sanity_val_steps: 0
data:
  data_root: data/smoke
  split: rooms
  num_points: 512      # prefix of the cached FPS order
  voxel_size: 0.1      # metres; only used by sparse models (data.input: voxels)
  voxel_num_points: 1024  # the voxel nets' FPS prefix (all points: the multi-task fit 178 s, most of Table 1's; that net: 512, profile/smoke/multitask.yaml)
  batch_size: 16
  num_workers: 0
  augment:
    rotation: true
    scale: {low: 0.8, high: 1.25}
    translation: {max_shift: 0.2}
    jitter: {sigma: 0.01, clip: 0.05}
    dropout: {ratio: 0.125}
    cutout: {min_frac: 0.1, max_frac: 0.3, p: 0.5}

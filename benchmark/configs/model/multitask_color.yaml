# Multi-task network (XYZ + colour), docs/facts.md section 7: Res16UNet34C (sparse U-Net) with a
# 20-class segmentation head and a scene classification head on the stride-16 encoder output;
# 35.3 M parameters in encoder + classification head (48.5 M with the decoder).
# Trained by the paper's three stages in one fit (models/multitask.py); the stage epochs
# are not given in the paper: the paper profile splits its 300 epochs evenly.
model:
  class_path: models.multitask.MultiTaskSceneNet
  init_args:
    network:
      class_path: models.unet.Res16UNet34C
      init_args: {in_channels: 3, num_sem_classes: 20}
trainer:
  callbacks:
    - class_path: models.multitask.StagedMultiTaskSchedule
      init_args:
        stages:
          - {name: segmentation, epochs: 100, alpha: 0.0, freeze: [],
             optimizer: {name: adam, lr: 0.001}, scheduler: poly}
          - {name: classifier, epochs: 100, alpha: 1.0, freeze: [encoder, decoder, seg_head],
             optimizer: {name: adam, lr: 0.001}, scheduler: none}
          - {name: finetune, epochs: 100, alpha: 0.5, freeze: [],
             optimizer: {name: adam, lr: 0.00001}, scheduler: none}
data:
  input: voxels
  use_color: true

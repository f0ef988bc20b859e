# quick: the multi-task U-Net (48 M parameters, ~27 GFLOP per 10 cm scene) is by far the
# costliest row: 15 cm voxels (about half the sites of 10 cm) and the three stages in
# 5 + 3 + 2 epochs (the paper profile: 100 each, 2 cm). Stage 2 trains the classifier on the
# frozen network (forward only through the U-Net), so it is the cheap one.
data:
  voxel_size: 0.15
trainer:
  callbacks:
    - class_path: models.multitask.StagedMultiTaskSchedule
      init_args:
        stages:
          - {name: segmentation, epochs: 5, alpha: 0.0, freeze: [],
             optimizer: {name: sgd, lr: 0.1, momentum: 0.9, weight_decay: 0.0001}, scheduler: poly}
          - {name: classifier, epochs: 3, alpha: 1.0, freeze: [encoder, decoder, seg_head],
             optimizer: {name: adam, lr: 0.001}, scheduler: none}
          - {name: finetune, epochs: 2, alpha: 0.5, freeze: [],
             optimizer: {name: adam, lr: 0.00001}, scheduler: none}

# quick: the multi-task U-Net (48 M parameters) is by far the costliest row: 4.4 s a step at batch
# 16 on one core (ResNet14: 0.22 s). 10 cm voxels of 2048 points, as ResNet14 (at 15 cm its
# stride-64 classification head saw about one site per room). Stages of 6 + 2 + 2 epochs (the
# paper profile: 100 each; 18 min a run here): segmentation with SGD 0.1 and poly decay over
# the stage's steps; the classifier on the frozen network (forward only through the U-Net, the
# cheap stage); then end-to-end at Adam 1e-4. The paper says only "a small learning rate" for
# stage 3; the authors' code uses 1e-5, which over the quick profile's few steps (52 in the
# previous quick run) barely moves the network.
trainer:
  callbacks:
    - class_path: models.multitask.StagedMultiTaskSchedule
      init_args:
        stages:
          - {name: segmentation, epochs: 6, alpha: 0.0, freeze: [],
             optimizer: {name: sgd, lr: 0.1, momentum: 0.9, weight_decay: 0.0001}, scheduler: poly}
          - {name: classifier, epochs: 2, alpha: 1.0, freeze: [encoder, decoder, seg_head],
             optimizer: {name: adam, lr: 0.001}, scheduler: none}
          - {name: finetune, epochs: 2, alpha: 0.5, freeze: [],
             optimizer: {name: adam, lr: 0.0001}, scheduler: none}

# smoke: the three stages in 1 + 1 + 1 epochs (the paper profile: 100 each), on the first 512 FPS
# points (the other voxel nets: 1024): the net and the predicted-label histogram that waits for it
# were the longest chain of `make table1 PROFILE=smoke`, and so of `make test`.
data:
  voxel_num_points: 512
trainer:
  callbacks:
    - class_path: models.multitask.StagedMultiTaskSchedule
      init_args:
        stages:
          - {name: segmentation, epochs: 1, alpha: 0.0, freeze: [],
             optimizer: {name: adam, lr: 0.001}, scheduler: poly}
          - {name: classifier, epochs: 1, alpha: 1.0, freeze: [encoder, decoder, seg_head],
             optimizer: {name: adam, lr: 0.001}, scheduler: none}
          - {name: finetune, epochs: 1, alpha: 0.5, freeze: [],
             optimizer: {name: adam, lr: 0.00001}, scheduler: none}

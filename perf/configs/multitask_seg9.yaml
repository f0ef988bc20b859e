# Pilot overlay (session 15), applied after the quick profile's multi-task overlay: the
# segmentation stage at 9 epochs instead of 3 (poly decay over the 9), the other stages as quick's
# were then (9d4f262: stage 3 one epoch at a constant Adam 1e-4; since session 16 quick's is 7 at 1e-3).
# `scenebench fit --profile quick --config model/multitask_color.yaml --config perf/configs/multitask_seg9.yaml`
# Measured (two seeds): val seg mIoU 54.9 / 56.0 % at the end of the stage (quick's 3 epochs: 37.2),
# scene accuracy 33.8 / 34.0 % (quick: 39.7), predicted class histogram 79.1 / 79.1 % (quick: 74.9),
# 43-45 min a run beside another (quick's: about 21). Not adopted: see results/README.md.
trainer:
  callbacks:
    - class_path: models.multitask.StagedMultiTaskSchedule
      init_args:
        stages:
          - {name: segmentation, epochs: 9, alpha: 0.0, freeze: [],
             optimizer: {name: adam, lr: 0.001}, scheduler: poly}
          - {name: classifier, epochs: 4, alpha: 1.0, freeze: [encoder, decoder, seg_head],
             optimizer: {name: adam, lr: 0.001}, scheduler: none, batch_size: 16}
          - {name: finetune, epochs: 1, alpha: 0.5, freeze: [],
             optimizer: {name: adam, lr: 0.0001}, scheduler: none, batch_size: 16}

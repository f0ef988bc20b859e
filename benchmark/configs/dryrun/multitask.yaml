# The dry run of the multi-task net: its three stages one epoch each, so that the stage switches,
# the frozen classifier stage and the segmentation checkpoint are exercised. At the paper's 2 cm
# voxels on full-density scans one batch of 16 takes about 120 s and 16.6 GiB on the 2-core
# CPU machine (`make bench`, results/bench): the dry run takes
# micro-batches of 4, two per stage, which with the paper profile's effective_batch_size of 16
# also runs the gradient accumulation a smaller GPU would use.
data:
  batch_size: 4
trainer:
  limit_train_batches: 2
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

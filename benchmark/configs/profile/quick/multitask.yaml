# quick: the three stages in 6 + 4 + 2 epochs (the paper profile: 100 each). Stage 2 trains the
# classifier on the frozen network (forward only through the U-Net), so it is the cheap one.
trainer:
  callbacks:
    - class_path: benchmark.callbacks.StagedMultiTaskSchedule
      init_args:
        stages:
          - {name: segmentation, epochs: 6, alpha: 0.0, freeze: [],
             optimizer: {name: sgd, lr: 0.1, momentum: 0.9, weight_decay: 0.0001}, scheduler: poly}
          - {name: classifier, epochs: 4, alpha: 1.0, freeze: [encoder, decoder, seg_head],
             optimizer: {name: adam, lr: 0.001}, scheduler: none}
          - {name: finetune, epochs: 2, alpha: 0.5, freeze: [],
             optimizer: {name: adam, lr: 0.00001}, scheduler: none}

# quick: the multi-task U-Net (48 M parameters) is by far the costliest row: 4.4 s a step at batch
# 16 on one core (ResNet14: 0.22 s). In a run beside another: 1.6 s a step at batch 4, 6.4 s at
# batch 16: an epoch costs the same at either batch size, so batches of 4 give it four times the
# optimiser steps (104 an epoch instead of 26). The paper trains every model at batch 16; on two
# cores its segmentation stage then gets 156 steps in the budget (val seg mIoU 0.17 after 6
# epochs at SGD 0.1, the results of 4efcd52), against 0.29 after 4 epochs
# at batch 4 (pilot: `scenebench fit --profile quick --config model/multitask_color.yaml
# --data.batch_size 4`, stage 1 only, Adam 1e-3: 0.16, 0.21, 0.27, 0.29 per epoch; SGD 0.1:
# 0.14, 0.15, 0.19, 0.21). 10 cm voxels of 2048 points, as ResNet14 (at 15 cm its stride-64
# classification head saw about one site per room). Stages of 5 + 7 + 2 epochs (the paper
# profile: 100 each): segmentation at Adam 1e-3 (the paper's text; the authors' code: SGD 0.1)
# with poly decay over the stage's steps, in batches of 4; the classifier on the frozen network
# (forward only through the encoder, the cheap stage: 7 epochs cost about 3 min) and the
# end-to-end stage in batches of 16: the classification head ends at stride 64,
# one or two sites a scan at 10 cm, so its last BatchNorm sees about one value per scan of the
# batch, 4 values at batch 4. Measured on the first run of this profile (batch 4 in every stage,
# 5 + 2 + 1 epochs, seed 0): the head reached 35.9 % while a logistic regression on the frozen
# encoder's pooled stride-16 features reached 51.6 % and the predicted class histogram 65.8 %.
# At 1200 scans (quick since session 13) the stages were 3 + 4 + 1 epochs with stage 3 at a
# constant Adam 1e-4 (39.7 % over two seeds in f602c34's Table 1, seg mIoU 37.2, about 21 min a
# run beside another). Session 15's pilots (results/README.md): 9 segmentation epochs lift seg
# mIoU to 55-56 % but not the scene accuracy (34 %); stage 3 at 1e-3 instead of 1e-4 gains 20 pp
# in 3 epochs. So stage 3 is now 7 epochs at Adam 1e-3 with poly decay to zero (session 16's pilot,
# `scenebench fit --profile quick --config model/multitask_color.yaml --seed_everything S` with
# this file, two seeds side by side on a 2-core AMD EPYC, 74-75 min a run): 69.2 / 69.2 % scene
# accuracy, seg mIoU 51.7 / 53.8; after stage-3 epochs 1, 3, 5: 43.2 / 37.8, 53.6 / 60.6,
# 56.0 / 59.8 %. 1e-3 is the paper's rate for its other stages; for this one the paper says only
# "a small learning rate" and the authors' code uses 1e-5, which over the quick profile's few
# steps barely moves the network.
data:
  batch_size: 4
trainer:
  callbacks:
    - class_path: models.multitask.StagedMultiTaskSchedule
      init_args:
        stages:
          - {name: segmentation, epochs: 3, alpha: 0.0, freeze: [],
             optimizer: {name: adam, lr: 0.001}, scheduler: poly}
          - {name: classifier, epochs: 4, alpha: 1.0, freeze: [encoder, decoder, seg_head],
             optimizer: {name: adam, lr: 0.001}, scheduler: none, batch_size: 16}
          - {name: finetune, epochs: 7, alpha: 0.5, freeze: [],
             optimizer: {name: adam, lr: 0.001}, scheduler: poly, batch_size: 16}

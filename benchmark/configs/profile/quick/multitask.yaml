# quick: the multi-task U-Net is by far the costliest row (4.4 s a step at batch 16 on one core;
# ResNet14 0.22 s). It sees 10 cm voxels of the first 2048 FPS points, as ResNet14 (at 15 cm its
# stride-64 classification head saw about one site per room). Its stages, 3 + 4 + 14 epochs (the
# paper profile: 100 each; results/README.md has the pilots behind them):
# - segmentation at Adam 1e-3 (the paper's text; the authors' code: SGD 0.1) with poly decay, in
#   batches of 4: an epoch costs about the same at batch 4 as at 16 (1.6 vs 6.4 s a step beside
#   another run), so batches of 4 give it four times the optimiser steps (val seg mIoU 0.29 after
#   4 epochs at batch 4, 0.17 after 6 at batch 16 in the results of 4efcd52).
# - the classifier on the frozen network, in batches of 16: the head ends at stride 64, one or two
#   sites a scan, so its last BatchNorm sees about one value per scan of the batch. Forward only
#   through the encoder: 4 epochs cost about 3 minutes.
# - end to end at Adam 1e-3 with poly decay to zero, in batches of 16. The paper says only "a small
#   learning rate"; the authors' code uses 1e-5, which over this profile's few steps barely moves
#   the network: one epoch at a constant 1e-4 left the row at 39.7 % (f602c34); 7 epochs at 1e-3
#   reached 69.2 / 69.2 % over two seeds with the train loss still falling fast (late gain 12.1
#   pp); 14 epochs reach 76.9 / 76.4 % (seg mIoU 0.60, late gain 7.2: still not converged by the
#   1 pp rule) at 97 min a run instead of 57 (that round's costs; 58 min a run in results/quick
#   now, results/README.md, "Costs").
# Float32, not bf16-mixed: a pilot at these epochs under bf16-mixed (perf/configs/pilot57_doubling.yaml,
# seed 0) reached 75.3 % best validation accuracy (281 / 373 scans) against float32's 76.4 / 76.9 %
# (results/quick, two seeds), below the rule pinned before it ran (at least the lower float32 seed
# minus the seeds' spread: 283 / 373).
# Doubled (6 + 8 + 28 epochs, bf16-mixed as the proxy of float32's doubling) it reached 81.8 %,
# +6.5 pp: not converged at 21. The epoch rule of issue 57 (perf/configs/pilot57_doubling.yaml)
# could not fit that doubling: about 5 h more of `make all-results` (Table 1's two seeds, the
# by-scan table, the doubling test at 84 epochs and the 128-point study), 12.6 h against the 10 h
# budget even alone. So 3 + 4 + 14 stays, converged False.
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
          - {name: finetune, epochs: 14, alpha: 0.5, freeze: [],
             optimizer: {name: adam, lr: 0.001}, scheduler: poly, batch_size: 16}

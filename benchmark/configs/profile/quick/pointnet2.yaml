# quick: PointNet++ with the paper's ratio of centres to input points (512 / 128 for 4096 points)
# for the profile's 512 points: 64 / 16 centres, and half the samples per ball. Layer widths
# unchanged: the parameter count stays 1.74 M. 0.6 s a step on one core. 16 epochs annealed to
# zero by cosine instead of the paper's constant rate: at 12 (a209c10's store) the xyz row was
# still rising at its end (val acc 37.0, 39.1, 39.7 and 32.6, 36.4, 36.4 % at epochs 8, 10, 12:
# 3.3 pp gained over the last quarter), and 12 constant-rate epochs before that had left +3.8 /
# +10.9 pp. At 1200 scans (quick since session 13): 8 epochs (16's steps at 600) left a late
# gain of 3.9 pp (xyz, 51.6 %); 12 epochs gave 54.7 / 57.9 / 57.1 % (xyz) and 45.6 / 46.4 / 46.1
# (colour) at epochs 8 / 10 / 12, seed 0: flat from epoch 10, yet 9f7f837's Table 1 has it at a
# late gain of 5.4 / 3.8 pp (xyz / colour, two seeds): not converged by the 1 pp rule.
# bfloat16 autocast (models/ops/precision.py; float32 where the CPU lacks native bfloat16): the
# training step 2.28x faster on the AMD EPYC machine (`make bench`, section precision); xyz 60.9 /
# 59.2 % over two seeds in Table 1 against float32's 59.0 / 56.8 (results/README.md), a late gain
# of 5.2 / 4.0 pp (xyz / colour). At 20 epochs (260c746's Table 1) 66.4 / 56.0 %, late gains
# still 5.4 / 5.9 pp. At 40 (a pilot, seeds 0 and 1, two runs side by side, 782-791 s a run):
# xyz 73.5 / 73.5 %, colour 54.7 / 56.3, late gains 1.4 / 0.3 pp on average over the seeds.
# The doubling pilot of issue 57 (perf/configs/pilot57_doubling.yaml: seed 0, best validation,
# against results/quick at commit 8727846) and its epoch rule, pinned before the second round's
# numbers (`python -m perf.budget --profile quick` projects the budgets):
# 40 -> 80 epochs gained 2.9 / 4.0 pp (xyz / colour: 76.4 / 58.7 %), and xyz 80 -> 160 another 7.2
# (83.6 %): far from converged. The rule could not fit the first doubling (1.7 h of `make
# all-results`, which would then take 10.7 h against its 10 h budget), so 40 stays, converged False.
trainer:
  max_epochs: 40
model:
  init_args:
    scheduler: cosine
    precision: bf16-mixed
    backbone:
      init_args:
        npoint: [64, 16]
        nsample: [[8, 16, 64], [16, 32, 64]]

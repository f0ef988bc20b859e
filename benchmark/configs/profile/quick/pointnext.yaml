# quick: PointNeXt-S costs 0.9 s a step at batch 16 and 512 points on one core. 10 epochs (its
# recipe's cosine schedule). Tested longer at 381ad40: 14 epochs gave 36.4 / 37.0 % (xyz) and
# 37.5 / 41.8 % (colour) against 37.0 / 34.8 and 41.3 / 38.6 at 10, the same within the seeds'
# spread, so 10 stayed. At 1200 scans (quick since session 13): 5 epochs, 10's steps at 600 (38.3 /
# 44.0 % xyz / colour, seed 0, against 35.9 / 39.9 at 600).
# bfloat16 autocast (models/ops/precision.py): the training step is faster where the CPU multiplies
# bfloat16 natively (`make bench`, section precision; results/README.md). It pays for 10 epochs
# again: at 5 Table 1 had 41.0 / 38.9 % (xyz, two seeds) at a late gain of 5.9 pp; a session-19
# pilot at 10 reached 42.1 / 47.7 %.
# 40 epochs since the regeneration of results/quick at the held-out test split: the epochs of its
# closest relative, PointNet++ (profile/quick/pointnet2.yaml), so that the modern backbone is
# compared at the budget of the 2017 one. At 10 it scored 47.6 / 51.5 % (xyz / colour) against
# PointNet++'s 73.7, at a small late gain that showed only that its cosine schedule had ended.
# The doubling pilot of issue 57 (perf/configs/pilot57_doubling.yaml: seed 0, best validation,
# against results/quick at commit 8727846) and its epoch rule, pinned before the second round's
# numbers (`python -m perf.budget --profile quick` projects the budgets):
# 40 -> 80 epochs gained 5.9 / 4.8 pp (xyz / colour: 76.9 / 73.5 %). The rule could not fit it once
# PointNet's and ResNet14's doublings had been taken (1.1 h of `make all-results`, which would
# then take 10.1 h against its 10 h budget), so 40 stays, PointNet++'s epochs, converged False.
model:
  init_args:
    precision: bf16-mixed
trainer:
  max_epochs: 40

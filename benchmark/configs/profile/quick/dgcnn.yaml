# quick: DGCNN's EdgeConvs cost k = 20 edges per point in every layer (about 6.5 GFLOP per
# 512-point scene, 16x PointNet's): 1.2 s a step at batch 16 on one core, the costliest point
# network. 12 epochs (cosine, as the paper): at 8 (a209c10's store) the curve looked flat under
# the cosine decay (late gain 0.3 / 0.0 pp), yet 12 epochs reached 44.6 / 40.8 % (xyz) and
# 50.0 / 52.7 % (colour) against 33.7 / 34.2 and 37.5 / 40.2 at 8: a longer schedule is the test
# of convergence, not a flat end of a decayed one. Still rising at 12 (late gain 7.3 / 10.3 pp at
# e293527): not converged. 16 epochs, tried after: xyz 52.2 / 50.5 % (still rising), colour
# 51.1 / 54.3 (flattening). At 1200 scans (quick since session 13): 8 epochs (16's steps at 600)
# left a late gain of 8.2 pp (xyz, two seeds: 54.2 %); 12 epochs gave 57.6 / 60.9 / 61.7 % at
# epochs 8 / 10 / 12 (seed 0), 13-14 min a run beside another; in 9f7f837's Table 1 (two DGCNN
# runs side by side) 24.5-25.3 min a run on session 13's machine, 15.0-15.4 on session 14's (the
# same numbers): 62.1 / 64.5 %, late gain 5.0 / 5.9 pp: not converged.
# A pilot at 24 epochs (seed 0, xyz and colour side by side, 2116 / 2121 s a run): 75.3 / 73.7 %,
# both best at epoch 18, late gain 0.0 / 0.0 pp, against 5.5 / 9.7 pp for Table 1's two seeds at
# 12 (results/README.md, "What DGCNN needs to converge"); again with 5dfb189's EdgeConv
# reduction: 76.1 / 75.1 %, late gain 0.0 / 2.7 pp, 30 min a run: 24 epochs. results/README.md
# says whether the committed DGCNN rows were trained with 24 or the earlier 12.
# The doubling pilot of issue 57 (perf/configs/pilot57_doubling.yaml: seed 0, best validation,
# against results/quick at commit 8727846) and its epoch rule, pinned before the second round's
# numbers (`python -m perf.budget --profile quick` projects the budgets):
# 24 -> 48 epochs gained 7.0 / 1.6 pp (xyz / colour: 78.0 / 76.7 %). The rule could not fit it (1.8 h of
# `make all-results`, which would then take 10.8 h against its 10 h budget), so 24 stays,
# converged False.
trainer:
  max_epochs: 24

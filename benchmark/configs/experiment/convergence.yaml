# The doubling test of convergence: every trained row of Table 1 (user rows included) with the
# same recipe at twice its epochs (the multi-task net: every stage doubled), scored like Table 1.
# A row whose doubled runs gain less than 1 pp of best validation accuracy over its own runs is
# `converged` in table1.csv (benchmark/report/convergence.py). Validation only: the test rooms
# play no part in the verdict, nor in choosing the epochs.
name: convergence
rows_of: table1
epochs_factor: 2
# The first seed for every row; the others of Table 1's seeds only for a row whose Table 1 runs
# spread by more than 1 pp of best validation accuracy (max - min over its seeds), where one
# doubled seed would say little (benchmark/experiments/specs.py).
seeds: {smoke: [0], quick: [0, 1], paper: [0, 1, 2]}
spread_seeds_above: 1.0

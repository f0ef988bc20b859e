"""Who trains what, and how: the top floor below the verbs.

The runner (``runner``: claims, the deadline, runners side by side), the claims in the store,
``status``, SLURM jobs, the fit process (a forkserver for ``scenebench fit``), and ``reproduce``.
It may import every other floor (store, experiments, train, report); none imports it.
"""

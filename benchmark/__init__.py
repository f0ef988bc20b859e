"""scenebench: the benchmark's verbs over four floors, each importing only the floors below it.

- ``store/``: MLflow and what identifies a run (tracking, identity, records, the team server, the
  data reference, config resolution, atomic files). Imports nothing of the benchmark but ``errors``.
- ``experiments/``: what runs exist and what they cost (run specs and keys, user rows, costs).
  Imports ``store``.
- ``train/``: one fit, evaluation or baseline in its own process (the Lightning CLI, callbacks,
  checkpoints, timing, provenance, evaluate, classify, baselines). Imports ``store``.
- ``report/``: tables, figures, findings and predictions from the store. Imports ``store`` and
  ``experiments``.
- ``run/``: who trains what, and how (the runner, claims, status, SLURM, the fit process,
  reproduce). Imports every floor above.
- ``cli.py`` (the ``scenebench`` command's parser) and ``verbs.py`` (what each verb does) sit on
  top; ``errors.py`` (the expected faults) is below everything.
tests/test_imports.py checks the order: no import runs back up, and there is no cycle.
"""

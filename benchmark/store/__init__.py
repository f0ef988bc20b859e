"""The store: MLflow and what identifies a run.

Tracking (the MLflow client, run look-ups by run key), identity (data fingerprints, git state,
CPU kind), records (a finished run as files under results/, and their import), the team server,
the data reference of a profile, config resolution, and atomic file writes. The bottom floor:
imports nothing of the benchmark but ``benchmark.errors``.
"""

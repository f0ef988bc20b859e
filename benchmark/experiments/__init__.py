"""What runs exist and what they cost.

The experiments as data (configs/experiment/*.yaml expanded into run specs and their run keys:
``specs``), a user's own rows (``user_rows``) and the measured cost of each row (``costs``:
costs.csv, the estimates ``run`` and ``status`` print). Imports ``benchmark.store`` only; the
report reads it, and the runner above it trains what it lists.
"""

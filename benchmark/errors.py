"""Expected faults that the CLI turns into one line (kept apart from cli.py, which also runs as
``python -m benchmark.cli``: as ``__main__`` its classes would be other objects)."""


class UsageError(ValueError):
    """A fault in what the user asked for; printed as one line."""


class RunTakenOver(RuntimeError):
    """This runner's claim on a run expired while it worked and another runner took the run over
    (benchmark/run/claims.py): its result is not recorded, the taker's is."""

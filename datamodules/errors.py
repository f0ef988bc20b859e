"""The data layer's expected faults, in a module that imports nothing heavy: the CLI catches them
around every verb, and importing them from their modules would cost every `scenebench` process
the import of Lightning (datamodule.py) or torch (prepare.py), about 9 s of CPU on this machine."""


class DataError(ValueError):
    """An expected fault in the data set-up (missing root, missing cache, bad split)."""


class CacheError(ValueError):
    """A cache file that is unreadable or not in the expected format; the message names it."""


class PrepareError(RuntimeError):
    """A bad argument to :func:`datamodules.prepare.prepare` as a whole (the message is one line)."""

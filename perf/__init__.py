"""Performance benchmarks of the suite (`make bench`): not part of the installed package.

They import benchmark, models and datamodules; nothing imports them. ``perf.bench`` is the one
command; ``perf.points``, ``perf.sparse`` and ``perf.prepare`` are its sections, also runnable
alone (``python -m perf.<name>``); ``perf.common`` holds the timers, the matmul-rate probe and
the room generator they share.
"""

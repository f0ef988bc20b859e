"""Where a run's wall time goes: one exclusive clock per process, split into named parts.

``with spent("checkpoint"):`` charges the block's wall time to ``checkpoint``. Blocks nest and the
charge is exclusive: a metric logged (``tracking``) during a validation epoch (``validation``) is
taken out of the validation's time, so the parts of one process never add up to more than its
wall time. ``start`` and ``stop`` are the same clock for spans that begin in one callback hook and
end in another (a training step, a validation epoch). The parts are logged once per fit as
``workload/time/<part>`` (benchmark.train.callbacks.CostMeter): training steps, validation, test,
checkpointing, tracking, start-up and what is left (data loading, Lightning's loop, teardown).

Nothing heavy is imported here: the checkpoint writer and the logger use it too.
"""
from __future__ import annotations

import time
from collections import defaultdict
from collections.abc import Iterator
from contextlib import contextmanager

RUN_T0_ENV = "SCENEBENCH_RUN_T0"  # when the runner began the run (time.time()): the start-up part
PARTS: dict[str, float] = defaultdict(float)  # part -> seconds, this process
_stack: list[list] = []  # [part, since]: the running spans, innermost last


_IMPORTED = time.time()


def process_age() -> float:
    """Seconds since this process started (Linux: from /proc; elsewhere since this module's import)."""
    import os
    from pathlib import Path

    try:
        ticks = int(Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()[19])  # field 22: starttime
        boot = next(float(ln.split()[1]) for ln in Path("/proc/stat").read_text().splitlines()
                    if ln.startswith("btime"))
        return max(0.0, time.time() - (boot + ticks / os.sysconf("SC_CLK_TCK")))
    except (OSError, ValueError, IndexError, StopIteration):
        return time.time() - _IMPORTED


def start(part: str) -> None:
    now = time.perf_counter()
    if _stack:  # the enclosing part pauses
        outer = _stack[-1]
        PARTS[outer[0]] += now - outer[1]
    _stack.append([part, now])


def stop(part: str) -> None:
    """End the innermost span of ``part`` (a span that was never started is ignored: a resumed
    fit can enter a hook's end without its start)."""
    now = time.perf_counter()
    for i in range(len(_stack) - 1, -1, -1):
        if _stack[i][0] == part:
            break
    else:
        return
    while len(_stack) > i:  # spans left open inside it end with it
        name, since = _stack.pop()
        PARTS[name] += now - since
    if _stack:
        _stack[-1][1] = now


@contextmanager
def spent(part: str) -> Iterator[None]:
    start(part)
    try:
        yield
    finally:
        stop(part)


def reset() -> None:
    PARTS.clear()
    _stack.clear()

"""benchmark.run.runner: run_order, the order the runners take an experiment's runs in,
_run_pending's choice of the next run beside another runner, and _signals_held, which keeps a
stop signal from cutting a fit's start in two (the runner itself, with faults and a deadline, is
tested end to end in tests/reliability/)."""
from __future__ import annotations

import os
import signal
import time
from contextlib import contextmanager
from types import SimpleNamespace

import pytest

from benchmark.run import runner
from benchmark.run.runner import Deadline, _alarm, _signals_held, run_order


def _spec(row: str, after=()):
    return SimpleNamespace(row=row, after=list(after), run_key=f"key-{row}", seed=0, is_evaluation=False,
                           baseline=None)


def test_prerequisites_first_then_the_longest_measured_then_the_unmeasured_in_the_experiments_order():
    specs = [_spec("short"), _spec("pred", after=["multitask"]), _spec("new_a"), _spec("long"),
             _spec("multitask"), _spec("new_b"), _spec("middle")]
    seconds = {"key-short": 10.0, "key-pred": 50.0, "key-long": 900.0, "key-multitask": 300.0, "key-middle": 60.0}
    assert [s.row for s in run_order(specs, seconds)] == ["multitask", "long", "middle", "pred", "short",
                                                         "new_a", "new_b"]
    assert [s.row for s in run_order(specs, {})] == ["multitask", "short", "pred", "new_a", "long", "new_b", "middle"], \
        "no costs at all: the experiment's order, prerequisites first"


@pytest.fixture
def default_stop_handlers():
    """Python's own SIGINT handler and SIGTERM's default, whatever an earlier test of this process
    left (a runner run in-process installs verbs._interrupt_once, which ends at SIG_IGN once used)."""
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    yield
    for s, handler in saved.items():
        signal.signal(s, handler)


def test_a_signal_while_a_fit_starts_is_raised_once_the_start_is_over(default_stop_handlers):
    done = []
    with pytest.raises(KeyboardInterrupt), _signals_held():
        os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C during the start: the start still completes
        done.append("started")
    assert done == ["started"]
    with pytest.raises(Deadline), _alarm(time.time() + 0.01), _signals_held():
        time.sleep(0.2)  # the deadline's SIGALRM comes meanwhile, and its own handler raises it at the end
        done.append("started again")
    assert done == ["started", "started again"]
    with _signals_held():
        pass  # no signal: nothing raised
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler, "the handlers are given back"


def test_a_run_without_a_cost_starts_beside_a_measured_run_that_another_runner_trains(monkeypatch):
    """With a deadline, a run without a measured cost waits while a measured run fits; not while
    the measured run is another runner's: this runner would sit idle until that one finished."""
    held, unmeasured = _spec("held"), _spec("unmeasured")
    finished, events = set(), []

    @contextmanager
    def claim(spec):
        if spec.row == "held":  # the other runner's, which finishes it after a few of our looks
            events.append("held elsewhere")
            if events.count("held elsewhere") == 3:
                finished.add("held")
            yield None
        else:
            yield SimpleNamespace(skipped=False, ok=None, error="", lost=SimpleNamespace(is_set=lambda: False))

    def train(spec, *args, **kwargs):
        events.append(f"trained {spec.row}")
        finished.add(spec.row)
        return True

    monkeypatch.setattr(runner, "finished_run", lambda spec: spec.row if spec.row in finished else None)
    monkeypatch.setattr(runner, "claim", claim)
    monkeypatch.setattr(runner, "_train", train)
    monkeypatch.setattr(runner, "_after_finish", lambda *args: None)
    monkeypatch.setattr(runner.time, "sleep", lambda s: None)
    at = time.time() + 3600
    status = runner._run_pending("exp", [held, unmeasured], [held, unmeasured], SimpleNamespace(label=lambda: ""),
                                 {}, None, None, 0, (at, {"key-held": 100.0}), [])
    assert status == 0
    assert events[:2] == ["held elsewhere", "trained unmeasured"], events

"""benchmark.run.runner.run_order: the order the runners take an experiment's runs in (the
runner itself, with faults and a deadline, is tested end to end in tests/reliability/)."""
from __future__ import annotations

from types import SimpleNamespace

from benchmark.run.runner import run_order


def _spec(row: str, after=()):
    return SimpleNamespace(row=row, after=list(after), run_key=f"key-{row}")


def test_prerequisites_first_then_the_longest_measured_then_the_unmeasured_in_the_experiments_order():
    specs = [_spec("short"), _spec("pred", after=["multitask"]), _spec("new_a"), _spec("long"),
             _spec("multitask"), _spec("new_b"), _spec("middle")]
    seconds = {"key-short": 10.0, "key-pred": 50.0, "key-long": 900.0, "key-multitask": 300.0, "key-middle": 60.0}
    assert [s.row for s in run_order(specs, seconds)] == ["multitask", "long", "middle", "pred", "short",
                                                         "new_a", "new_b"]
    assert [s.row for s in run_order(specs, {})] == ["multitask", "short", "pred", "new_a", "long", "new_b", "middle"], \
        "no costs at all: the experiment's order, prerequisites first"

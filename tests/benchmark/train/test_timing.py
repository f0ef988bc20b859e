"""benchmark/train/timing.py: one exclusive clock, so that the parts of a run's time add up."""
from __future__ import annotations

import time

import pytest

from benchmark.train import timing


@pytest.fixture(autouse=True)
def fresh():
    timing.reset()
    yield
    timing.reset()


def test_nested_parts_are_charged_exclusively():
    t0 = time.perf_counter()
    timing.start("validation")
    time.sleep(0.05)
    with timing.spent("tracking"):
        time.sleep(0.05)
    time.sleep(0.05)
    timing.stop("validation")
    wall = time.perf_counter() - t0
    assert timing.PARTS["tracking"] == pytest.approx(0.05, abs=0.03)
    assert timing.PARTS["validation"] == pytest.approx(0.10, abs=0.04), "the upload is taken out of validation"
    assert sum(timing.PARTS.values()) <= wall + 1e-6


def test_a_stop_without_its_start_is_ignored_and_a_stop_closes_what_it_holds():
    timing.stop("validation")  # a resumed fit: the hook's end without its start
    assert dict(timing.PARTS) == {}
    timing.start("validation")
    timing.start("tracking")  # left open by an exception inside
    timing.stop("validation")
    assert set(timing.PARTS) == {"validation", "tracking"} and not timing._stack

"""The suite's own verbs: argument handling of `scenebench run --jobs`."""
import pytest

from benchmark.errors import UsageError
from benchmark.verbs import _without_jobs, run


@pytest.mark.parametrize("argv, expected", [
    (["table1", "--profile", "quick", "--jobs", "2"], ["table1", "--profile", "quick"]),
    (["table1", "--jobs=3", "--seeds", "2"], ["table1", "--seeds", "2"]),
    (["table1", "--jobs", "2", "--seeds", "2"], ["table1", "--seeds", "2"]),  # a value equal to the jobs stays
])
def test_each_runner_gets_the_arguments_without_jobs(argv, expected):
    assert _without_jobs(argv) == expected


def test_jobs_below_one_is_a_usage_error():
    with pytest.raises(UsageError, match="--jobs must be at least 1"):
        run(["table1", "--jobs", "0"])


@pytest.mark.parametrize("experiment, trains", [("table1", True), ("sparsity-curve", True), ("crop-curve", False),
                                                ("class-removal", False), ("table2", False), ("figures", False)])
def test_jobs_start_runners_only_where_there_is_training_to_share(experiment, trains):
    import argparse

    from benchmark.verbs import _trains

    a = argparse.Namespace(experiment=experiment, profile="smoke", seeds=None)
    assert _trains(a) is trains

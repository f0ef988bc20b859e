"""benchmark/store/tracking.py on a real SQLite store: a new store made from the cached empty one,
and the newest FINISHED run of a run key, looked up one query at a time or from a report's snapshot
of the store."""
import time

import pytest

from benchmark.store import tracking


@pytest.fixture
def store(tmp_path, monkeypatch):
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")
    return tracking.client()


def _run(c, key: str, status: str = "FINISHED", experiment: str = "exp") -> str:
    run_id = c.create_run(tracking.experiment_id(c, experiment), tags={tracking.RUN_KEY: key, "row": key[:1]}).info.run_id
    c.set_terminated(run_id, status)
    time.sleep(0.002)  # start times in ms: the newest is unambiguous
    return run_id


def test_a_snapshot_finds_what_single_queries_find_and_keeps_the_store_as_it_began(store, monkeypatch, tmp_path):
    c = store
    old_a = _run(c, "a1")
    new_a = _run(c, "a1")
    _run(c, "a1", "FAILED")  # newest, not finished: never chosen
    b = _run(c, "b2")
    _run(c, "c3", "KILLED")
    monkeypatch.setattr(tracking, "PAGE", 2)  # three pages of finished runs
    _run(c, "d4")
    _run(c, "e5")
    keys = ["a1", "b2", "c3", "d4", "e5", "zz"]
    single = {k: getattr(tracking.finished("exp", **{tracking.RUN_KEY: k}), "info", None) for k in keys}
    with tracking.snapshot():
        snap = {k: getattr(tracking.finished("exp", **{tracking.RUN_KEY: k}), "info", None) for k in keys}
        assert tracking.finished("exp", **{tracking.RUN_KEY: "a1", "row": "a"}).info.run_id == new_a
        assert tracking.finished("exp", **{tracking.RUN_KEY: "a1", "row": "b"}) is None
        assert tracking.finished("nope", **{tracking.RUN_KEY: "a1"}) is None
        late = _run(c, "zz")  # finished while a report reads: that report does not see it
        assert tracking.finished("exp", **{tracking.RUN_KEY: "zz"}) is None
        with tracking.snapshot():  # nested: the same snapshot
            assert tracking.finished("exp", **{tracking.RUN_KEY: "zz"}) is None
        monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'other.db'}")
        assert tracking.finished("exp", **{tracking.RUN_KEY: "a1"}) is None, "another store: its own copy"
        monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")
    assert {k: v and v.run_id for k, v in snap.items()} == {k: v and v.run_id for k, v in single.items()}
    assert single["a1"].run_id == new_a != old_a and single["b2"].run_id == b
    assert single["c3"] is None and single["zz"] is None
    assert tracking.finished("exp", **{tracking.RUN_KEY: "zz"}).info.run_id == late, "outside: the store as it is"


def _new_store(monkeypatch, path):
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{path}")
    monkeypatch.chdir(path.parent)
    tracking.tracking_uri()
    return tracking.client()


def test_a_new_store_is_a_copy_of_the_cached_empty_one_with_its_own_default_experiment(tmp_path, monkeypatch):
    import mlflow

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    template = tmp_path / "cache" / "scenebench" / f"empty-store-mlflow-{mlflow.__version__}.db"
    stores = []
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        stores.append(_new_store(monkeypatch, tmp_path / name / "mlflow.db"))
        assert template.exists(), "made by the first new store, kept for the next"
    for name, c in zip("ab", stores, strict=True):
        [default] = c.search_experiments()
        assert (default.experiment_id, default.name) == ("0", "Default")
        assert default.artifact_location == str(tmp_path / name / "mlruns" / "0"), "this store's, not the template's"
        run_id = _run(c, "k1")
        assert c.get_run(run_id).info.status == "FINISHED"
    assert _run(stores[0], "k2") and len(stores[1].search_runs([tracking.experiment_id(stores[1], "exp")])) == 1

    template.write_bytes(b"not a database")  # a cache gone bad: the store is made anyway, the template again
    (tmp_path / "c").mkdir()
    c = _new_store(monkeypatch, tmp_path / "c" / "mlflow.db")
    assert [e.name for e in c.search_experiments()] == ["Default"] and not template.exists()
    (tmp_path / "d").mkdir()
    _new_store(monkeypatch, tmp_path / "d" / "mlflow.db")
    assert template.read_bytes()[:16] == b"SQLite format 3\x00"

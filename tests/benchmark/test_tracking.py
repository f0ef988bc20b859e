"""benchmark.tracking: a new SQLite store starts as a copy of the migrated schema, and is the same
store MLflow's own migrations make."""
import sqlite3
import subprocess
import sys

from benchmark import tracking

SNIPPET = """
import sys
from benchmark import tracking
from mlflow.tracking import MlflowClient
tracking._create_sqlite_store(sys.argv[1])
c = MlflowClient(sys.argv[1])
exp = c.create_experiment("e")
run = c.create_run(exp, tags={"row": "r"})
c.log_metric(run.info.run_id, "val/acc", 0.5, step=3)
c.set_terminated(run.info.run_id)
got = c.search_runs([exp], "tags.row = 'r'")[0]
print(c.get_experiment("0").artifact_location, got.data.metrics["val/acc"], got.info.status)
"""


def _open_new_store(db, env) -> list[str]:
    """(default experiment's artifact location, a logged metric, a run's status) of a new store,
    opened by a process of its own in the store's folder."""
    db.parent.mkdir(parents=True, exist_ok=True)
    p = subprocess.run([sys.executable, "-c", SNIPPET, f"sqlite:///{db}"], cwd=db.parent, env=env,
                       capture_output=True, text=True, check=False)
    assert p.returncode == 0, p.stderr[-3000:]
    return p.stdout.split()


def _schema(db) -> list:
    con = sqlite3.connect(db)
    try:
        return con.execute("select type, name, sql from sqlite_master order by name").fetchall() + \
            con.execute("select * from alembic_version").fetchall()
    finally:
        con.close()


def test_new_stores_copy_one_migrated_schema_and_work_like_migrated_ones(tmp_path, monkeypatch):
    env = {"XDG_CACHE_HOME": str(tmp_path / "cache"), "PATH": "/usr/bin:/bin"}
    first = _open_new_store(tmp_path / "a" / "first.db", env)  # makes the template, then copies it
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    template = tracking._template_path()
    assert template.is_file() and template.parent == tmp_path / "cache" / "scenebench"
    second = _open_new_store(tmp_path / "b" / "second.db", env)  # a copy of it
    # each store's default experiment points at its own folder: the template holds no path
    assert first == [f"{tmp_path}/a/mlruns/0", "0.5", "FINISHED"]
    assert second == [f"{tmp_path}/b/mlruns/0", "0.5", "FINISHED"]

    # MLflow's own migrations (no template: the cache is not writable) give the same schema
    (tmp_path / "file").write_text("")
    plain = _open_new_store(tmp_path / "c" / "plain.db", {**env, "XDG_CACHE_HOME": str(tmp_path / "file")})
    assert plain == [f"{tmp_path}/c/mlruns/0", "0.5", "FINISHED"]
    assert _schema(tmp_path / "b" / "second.db") == _schema(tmp_path / "c" / "plain.db")


def test_a_damaged_template_is_made_again(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    template = tracking._template_path()
    template.parent.mkdir(parents=True)
    template.write_bytes(b"SQLite format 3\x00" + b"\x00" * 84)  # a cut-off file
    got = _open_new_store(tmp_path / "w" / "s.db", {"XDG_CACHE_HOME": str(tmp_path / "cache"), "PATH": "/usr/bin:/bin"})
    assert got[1:] == ["0.5", "FINISHED"]
    assert tracking._has_schema_version(template)

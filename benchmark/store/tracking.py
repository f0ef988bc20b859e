"""The tracking store: one client factory, the tag names, run look-ups, and one way to record a run.

Store: ``MLFLOW_TRACKING_URI`` or ``sqlite:///mlflow.db`` in the working directory (MLflow's own
default). Every module that talks to MLflow goes through here, so the store's set-up (a SQLite
file created under a lock), the names of the tags runs are found by, and the rule that a run ends
FINISHED or FAILED are each written once.
"""
from __future__ import annotations

import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

DEFAULT_TRACKING_URI = "sqlite:///mlflow.db"

# Tags every run of the suite carries (docs/architecture.md section 8).
EXPERIMENT, ROW, PROFILE, SEED = "experiment", "row", "profile", "seed"
RUN_KEY, CONFIG_HASH = "run_key", "config_hash"
GIT_COMMIT, GIT_DIRTY = "git_commit", "git_dirty"
DATA_FINGERPRINT, DATA_ROOT = "data_fingerprint", "data_root"
STAGE, RUN_DIR, PARAMS_M = "stage", "run_dir", "params_m"

_READY: set[str] = set()  # SQLite stores this process has made sure exist


def tracking_uri() -> str:
    """The store's URI; a SQLite store is created first if need be, under a lock (see below)."""
    uri = os.environ.get("MLFLOW_TRACKING_URI") or DEFAULT_TRACKING_URI
    if uri.startswith("sqlite:///") and uri not in _READY:
        _create_sqlite_store(uri)
        _READY.add(uri)
    return uri


def _create_sqlite_store(uri: str) -> None:
    """Create (migrate) a SQLite store while holding an exclusive lock beside it.

    Two processes opening a new store at once both run MLflow's schema migrations and one
    crashes (``table _alembic_tmp_experiments already exists``); after the first has finished,
    opening the store only reads the schema version. A new store starts as a copy of this MLflow
    version's empty store (:func:`_empty_store`): its migrations, about 100 of them, take 4 to 7 s
    a store on this 2-core box, and the test suite makes dozens.
    """
    import fcntl

    from mlflow.tracking import MlflowClient

    db = Path(uri[len("sqlite:///"):].split("?", 1)[0])
    if db.name in ("", ":memory:"):
        return
    db.parent.mkdir(parents=True, exist_ok=True)
    with open(db.with_name(f".{db.name}.lock"), "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        template = None if db.exists() else _empty_store()
        if template is not None and not _copy_store(template, db):
            template.unlink(missing_ok=True)  # unreadable: made again by the next new store
            template = None
        try:
            MlflowClient(uri)  # opening the store creates and migrates it when needed
        except Exception:
            if template is None:
                raise
            db.unlink(missing_ok=True)  # a template gone bad: remade next time, this store migrated in place
            template.unlink(missing_ok=True)
            MlflowClient(uri)


def _empty_store() -> Path | None:
    """This MLflow version's migrated store with no experiment, made once in the user's cache
    (``$XDG_CACHE_HOME/scenebench``, else ``~/.cache/scenebench``); None where it cannot be made.
    Its Default experiment is deleted: MLflow makes one on opening a store without it, with the
    artifact location of the process that opens it, not the template's."""
    import fcntl
    import sqlite3
    import tempfile

    import mlflow
    from mlflow.tracking import MlflowClient

    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "scenebench"
    path = cache / f"empty-store-mlflow-{mlflow.__version__}.db"
    if path.exists():
        return path
    tmp = None
    try:
        cache.mkdir(parents=True, exist_ok=True)
        with open(cache / f".{path.name}.lock", "a") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            if not path.exists():
                fd, name = tempfile.mkstemp(dir=cache, prefix=f".{path.name}.")  # a new name: MLflow keeps
                os.close(fd)  # the store of every URI it has opened
                tmp = Path(name)
                MlflowClient(f"sqlite:///{tmp}")
                con = sqlite3.connect(tmp)
                try:
                    with con:
                        con.execute("delete from experiments")
                finally:
                    con.close()
                os.replace(tmp, path)
    except Exception:  # noqa: BLE001 - only a shortcut: without it the store is migrated in place
        if tmp is not None:
            tmp.unlink(missing_ok=True)
        return None
    return path


def _copy_store(template: Path, db: Path) -> bool:
    """``template`` copied to ``db`` whole or not at all (SQLite's backup, then a rename)."""
    import sqlite3

    tmp = db.with_name(f".{db.name}.{os.getpid()}.new")
    try:
        src, dst = sqlite3.connect(f"file:{template}?mode=ro", uri=True), sqlite3.connect(tmp)
        try:
            src.backup(dst)
        finally:
            src.close()
            dst.close()
        os.replace(tmp, db)
        return True
    except (OSError, sqlite3.Error):
        tmp.unlink(missing_ok=True)
        return False


_CLIENTS: dict[tuple[int, str], object] = {}


def client():
    """The ``MlflowClient`` of the store, one per process and URI: opening one checks the store's
    schema, which a report would otherwise do for each of its hundreds of look-ups."""
    from mlflow.tracking import MlflowClient

    key = (os.getpid(), tracking_uri())  # a forked child opens its own
    if key not in _CLIENTS:
        _CLIENTS[key] = MlflowClient(key[1])
    return _CLIENTS[key]


CREDENTIALS = ("MLFLOW_TRACKING_USERNAME", "MLFLOW_TRACKING_PASSWORD")  # MLflow's own: runners carry them


def check_access() -> None:
    """A server store that refuses this process fails here, before any data is made or run claimed
    (one line: benchmark.cli's ``refused``)."""
    if tracking_uri().startswith(("http://", "https://")):
        client().search_experiments(max_results=1)


def refused(error: BaseException) -> str | None:
    """The one line for a server's 401 or 403 (MLflow raises them as MlflowException), else None."""
    text = str(error)
    if type(error).__name__ not in ("MlflowException", "RestException"):
        return None
    uri, user = os.environ.get("MLFLOW_TRACKING_URI", ""), os.environ.get(CREDENTIALS[0])
    if "error code 401" in text or "not authenticated" in text.lower():
        if user:
            return (f"the tracking server {uri} refused user {user!r} (401: a wrong {CREDENTIALS[1]}, or no such "
                    f"user)")
        return (f"the tracking server {uri} wants a user (401): set {CREDENTIALS[0]} and {CREDENTIALS[1]} "
                f"(`scenebench server` prints where the passwords are)")
    if "error code 403" in text or "permission" in text.lower() and "denied" in text.lower():
        return (f"the tracking server {uri} does not let user {user!r} do this (403): its owner grants the "
                f"permission (`scenebench server --default-permission EDIT`, or MLflow's permission API)")
    return None


# MLflow 3's UI opens an experiment without this tag in its GenAI mode ("Evaluations", traces);
# ours are model training.
EXPERIMENT_KIND = {"mlflow.experimentKind": "custom_model_development"}

# MLflow 3.18's UI shows Source, Models and Dataset in a new runs table and keeps the 400-odd
# metric columns behind "Columns". A view saved as an experiment tag (MLflow's own "share view":
# ``mlflow.sharedViewState.<key>``, opened by ``?viewStateShareKey=<key>``) puts the headline
# metrics in the table, best first. The UI ignores the experiment kind and follows its own
# GenAI / model-training switch, which ``workflowType=machine_learning`` in the link sets.
VIEW_KEY = "scenebench"
VIEW_TAG = f"mlflow.sharedViewState.{VIEW_KEY}"
# Table 1's numbers as the tables show them (%, two decimals): the held-out test first, then the
# best validation epoch (the paper's protocol). The runner logs them when a run finishes (headline).
PCT = {"acc_pct/test": ("test/acc",), "acc_pct/val": ("val_best/acc", "val/acc"),
       "miou_pct/test": ("test/miou",), "miou_pct/val": ("val_best/miou", "val/miou")}
HEADLINE_COLUMNS = (*PCT, "best_epoch", "params_m")
SUPERSEDED = "superseded_by"  # tag: the run key of the newer run of the same row and seed
RUNS_VIEW = {
    "orderByKey": "metrics.`acc_pct/test`", "orderByAsc": False,
    "selectedColumns": [f"tags.`{ROW}`", f"tags.`{SEED}`", *(f"metrics.`{m}`" for m in HEADLINE_COLUMNS),
                        f"tags.`{SUPERSEDED}`", f"tags.`{RUN_KEY}`", "attributes.`Duration`"],
}


def _experiment_tags() -> dict[str, str]:
    import json

    return {**EXPERIMENT_KIND, VIEW_TAG: json.dumps(RUNS_VIEW)}


def experiment_id(mlflow_client, name: str) -> str:
    """The MLflow experiment's id, created when missing (safe against a concurrent creator) as a
    model-training experiment with the suite's runs-table view."""
    from mlflow.exceptions import MlflowException

    exp = mlflow_client.get_experiment_by_name(name)
    if exp is not None:
        for k, v in _experiment_tags().items():  # a store made before the view (or this view) existed
            if exp.tags.get(k) != v:
                mlflow_client.set_experiment_tag(exp.experiment_id, k, v)
        return exp.experiment_id
    try:
        return mlflow_client.create_experiment(name, tags=_experiment_tags())
    except MlflowException:
        return mlflow_client.get_experiment_by_name(name).experiment_id


def runs_page(base_url: str, exp_id: str) -> str:
    """The UI's runs table of an experiment, in model-training mode with the suite's view."""
    return (f"{base_url.rstrip('/')}/#/experiments/{exp_id}/runs"
            f"?workflowType=machine_learning&viewStateShareKey={VIEW_KEY}")


def run_page(base_url: str, exp_id: str, run_id: str) -> str:
    """A run's metric charts in the UI (model-training mode)."""
    return (f"{base_url.rstrip('/')}/#/experiments/{exp_id}/runs/{run_id}/model-metrics"
            "?workflowType=machine_learning")


PAGE = 1000  # runs per query


def find_runs(experiment: str, status: str | None = None, /, **tags) -> list:
    """Runs of an MLflow experiment with the given tags (and ``status``; default all), newest
    first, every page of them."""
    c = client()
    exp = c.get_experiment_by_name(experiment)
    if exp is None:
        return []
    flt = " and ".join([*(f"tags.{k} = '{v}'" for k, v in tags.items()),
                        *([f"attributes.status = '{status}'"] if status else [])])
    runs, token = [], None
    while True:
        page = c.search_runs([exp.experiment_id], filter_string=flt, order_by=["attributes.start_time DESC"],
                             max_results=PAGE, page_token=token)
        runs += page
        token = page.token
        if not token:
            return runs


def all_finished(experiment: str) -> list:
    """Every FINISHED run of the experiment, newest first (inside :func:`snapshot`: its copy)."""
    if _SNAPSHOT is None:
        return find_runs(experiment, "FINISHED")
    key = (tracking_uri(), experiment)
    if key not in _SNAPSHOT:
        _SNAPSHOT[key] = find_runs(experiment, "FINISHED")
    return _SNAPSHOT[key]


def finished(experiment: str, /, **tags):
    """The newest FINISHED run with these tags, or None (inside :func:`snapshot`: from its copy)."""
    if _SNAPSHOT is None:
        return next(iter(find_runs(experiment, "FINISHED", **tags)), None)
    return next((r for r in all_finished(experiment) if all(r.data.tags.get(k) == str(v) for k, v in tags.items())),
                None)


_SNAPSHOT: dict[tuple[str, str], list] | None = None  # (store, experiment) -> its FINISHED runs, newest first


@contextmanager
def snapshot() -> Iterator[None]:
    """Inside the block, :func:`finished` reads each experiment's FINISHED runs from the store once
    and picks from that copy. A report looks up every run of every row, seed and source (a query
    each, about half of a study's report time); it reads the store as it was when it began.
    Nothing that waits for runs to finish (a runner) may look inside one."""
    global _SNAPSHOT
    outer = _SNAPSHOT
    if outer is None:
        _SNAPSHOT = {}
    try:
        yield
    finally:
        _SNAPSHOT = outer


@contextmanager
def recorded_run(experiment: str, run_name: str, tags: dict, reuse: dict | None = None) -> Iterator[tuple[object, str]]:
    """(client, run id) of a new run; it ends FINISHED when the block completes and FAILED when
    it raises (the error goes on), so no run is left RUNNING by an expected fault. With ``reuse``
    (tags), the newest run with those tags is opened again instead, its tags updated: a record that
    is rewritten, not added to, each time (a report's run)."""
    c = client()
    old = find_runs(experiment, **reuse) if reuse else []
    if old:
        run_id = old[0].info.run_id
        c.update_run(run_id, status="RUNNING", name=run_name)
        for k, v in tags.items():
            c.set_tag(run_id, k, str(v))
    else:
        run_id = c.create_run(experiment_id(c, experiment), run_name=run_name,
                              tags={k: str(v) for k, v in tags.items()}).info.run_id
    try:
        yield c, run_id
    except BaseException:
        c.set_terminated(run_id, "FAILED")
        raise
    c.set_terminated(run_id, "FINISHED")


def headline(run_id: str) -> None:
    """Log a finished run's :data:`PCT` metrics (the runs table's columns) from its own metrics."""
    from mlflow.entities import Metric

    c = client()
    m = c.get_run(run_id).data.metrics
    now = int(time.time() * 1000)
    out = []
    for key, sources in PCT.items():
        value = next((m[s] for s in sources if s in m), None)
        if value is not None:
            out.append(Metric(key, round(100 * float(value), 2), now, 0))
    if out:
        c.log_batch(run_id, metrics=out)


SUPERSEDED_NAME = " (superseded)"


def mark_superseded(experiment: str) -> None:
    """Mark every FINISHED run that a newer FINISHED run of the same row, seed, profile and data
    replaces (a retrained row: an edited user module, newer code, a retry): its ``superseded_by``
    tag names the newer run's key and its name says ``(superseded)``; reports read the newest
    only. Newer by start time, which an imported run keeps, so every store marks the same runs."""
    c = client()
    current: dict[tuple, object] = {}
    for r in sorted(find_runs(experiment, "FINISHED"), key=lambda r: -(r.info.start_time or 0)):
        t = r.data.tags
        if t.get(STAGE) == "report" or ROW not in t or SEED not in t:
            continue
        group = (t.get(ROW), t.get(SEED), t.get(PROFILE), t.get(DATA_FINGERPRINT))
        name = r.info.run_name or ""
        if group not in current:
            current[group] = r
            if SUPERSEDED in t:  # the newer run is gone (deleted): this one is current again
                c.delete_tag(r.info.run_id, SUPERSEDED)
                c.update_run(r.info.run_id, name=name.removesuffix(SUPERSEDED_NAME))
            continue
        newer = current[group].data.tags.get(RUN_KEY, "")
        if t.get(SUPERSEDED) != newer:
            c.set_tag(r.info.run_id, SUPERSEDED, newer)
        if not name.endswith(SUPERSEDED_NAME):
            c.update_run(r.info.run_id, name=name + SUPERSEDED_NAME)

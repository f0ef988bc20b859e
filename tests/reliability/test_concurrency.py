"""Two `scenebench run` processes on one MLflow store, a new SQLite file and the MLflow server that
`make ui` starts (SQLite behind it): every run is recorded exactly once, FINISHED, with all of
its metrics, and neither process crashes (no ``database is locked``). Two processes that make
the same synthetic dataset at once do not break each other either."""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import urllib.request
from pathlib import Path

import pytest

from tests.helpers.ui import serve_ui
from tests.reliability.conftest import BASELINES, REPO, runs_in_store, start_runner, write_experiment

pytestmark = pytest.mark.slow

DEEP = {"row": "pn", "method": "pn", "configs": ["model/pointnet_xyz.yaml"],
        "overrides": ["--data.num_points", "128", "--trainer.max_epochs", "1"]}
BASELINE_METRICS = {f"{p}/{m}" for p in ("val", "val_best", "val_last") for m in ("acc", "miou", "mrecall")}


def _run_two(exp: Path, cwd: Path, uri: str) -> list[tuple[str, str]]:
    procs = [start_runner(exp, cwd, uri) for _ in range(2)]
    outs = [p.communicate(timeout=400) for p in procs]
    for p, (out, err) in zip(procs, outs):
        assert p.returncode == 0, out[-2000:] + err[-4000:]
        assert "database is locked" not in err and "Traceback" not in err, err[-4000:]
    return outs


def _check_once(runs: list[dict], rows: list[dict]) -> None:
    assert sorted(r["row"] for r in runs) == sorted(r["row"] for r in rows), "every run recorded exactly once"
    assert all(r["status"] == "FINISHED" for r in runs), runs
    for r in runs:
        want = BASELINE_METRICS if r["row"] != "pn" else {"val/acc", "val_best/acc", "val_last/acc", "train/loss"}
        assert want <= r["metrics"], (r["row"], want - r["metrics"])


def test_two_runners_on_one_new_sqlite_store(smoke_cwd):
    exp = write_experiment(smoke_cwd / "conc.yaml", "conc", BASELINES + [DEEP])
    db = smoke_cwd / "mlflow.db"
    outs = _run_two(exp, smoke_cwd, f"sqlite:///{db}")
    _check_once(runs_in_store(db), BASELINES + [DEEP])
    done = "".join(out for out, _ in outs)
    for r in BASELINES + [DEEP]:  # each run was done by one of the two processes, not both
        assert len(re.findall(rf"\] (baseline|training) {r['row']} seed", done)) == 1, (r["row"], done)


# --- the MLflow server of `make ui` ---------------------------------------------------------------
def _listening(port: int) -> set[str]:
    """Local addresses (hex, as in /proc/net/tcp*) on which something listens on ``port``."""
    out = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for ln in Path(table).read_text().splitlines()[1:]:
            local, state = ln.split()[1], ln.split()[3]
            addr, p = local.split(":")
            if state == "0A" and int(p, 16) == port:  # 0A: LISTEN
                out.add(addr)
    return out


def _api(base: str, path: str, body: dict | None = None) -> dict:
    req = urllib.request.Request(base + path, data=json.dumps(body).encode() if body is not None else None,
                                 headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(req, timeout=30) as r:
        return json.loads(r.read())


@pytest.fixture
def ui_server(smoke_cwd):
    """`make ui` on a free port, on a store that already holds one run; yields (base URL, run id)."""
    from mlflow.tracking import MlflowClient

    store = f"sqlite:///{smoke_cwd / 'team.db'}"
    client = MlflowClient(store)
    before = client.create_run(client.create_experiment("earlier"), run_name="earlier-run")
    client.log_metric(before.info.run_id, "acc", 0.5)
    client.set_terminated(before.info.run_id)
    with serve_ui(smoke_cwd, store) as (base, port, _):
        yield base, port, before.info.run_id


def test_make_ui_serves_the_store_on_loopback_and_two_runners_share_it(smoke_cwd, ui_server):
    base, port, earlier = ui_server
    listening = _listening(port)
    assert listening == {"0100007F"}, f"listens on {listening}, not only on 127.0.0.1"

    exp = write_experiment(smoke_cwd / "server.yaml", "server", BASELINES)
    _run_two(exp, smoke_cwd, base)

    got = _api(base, "/api/2.0/mlflow/experiments/get-by-name?experiment_name=earlier")
    runs = _api(base, "/api/2.0/mlflow/runs/search", {"experiment_ids": [got["experiment"]["experiment_id"]]})
    assert [r["info"]["run_id"] for r in runs["runs"]] == [earlier], "the store's earlier run is served"
    exp_id = _api(base, "/api/2.0/mlflow/experiments/get-by-name?experiment_name=server")["experiment"]
    runs = _api(base, "/api/2.0/mlflow/runs/search", {"experiment_ids": [exp_id["experiment_id"]],
                                                      "max_results": 100})["runs"]
    found = [{"row": next((t["value"] for t in r["data"].get("tags", []) if t["key"] == "row"), None),
              "status": r["info"]["status"], "metrics": {m["key"] for m in r["data"].get("metrics", [])}}
             for r in runs]
    _check_once(found, BASELINES)
    arts = _api(base, f"/api/2.0/mlflow/artifacts/list?run_id={runs[0]['info']['run_id']}")
    assert "predictions.csv" in {f["path"] for f in arts.get("files", [])}, arts


# --- two processes making the same synthetic dataset ---------------------------------------------------
ENSURE = """
import sys, time
from pathlib import Path
import benchmark.store.dataset as dataset
import datamodules.prepare, datamodules.synthetic as synthetic  # imported first: both start writing at once
root = sys.argv[1]
dataset.profile_settings = lambda profile: {"data": {"data_root": root}, "synth": {"scans": 48, "seed": 0, "scale": 0.02}}
generate = synthetic.generate
def counted(*a, **k):
    print("generating", flush=True)
    return generate(*a, **k)
synthetic.generate = counted
print("ready", flush=True)
while not Path(sys.argv[2]).exists():
    time.sleep(0.01)
dataset.ensure_data("smoke", workers=1)
"""


def test_two_processes_make_the_same_dataset(tmp_path):
    root, go = tmp_path / "data", tmp_path / "go"
    env = dict(os.environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="1")
    procs = [subprocess.Popen([sys.executable, "-c", ENSURE, str(root), str(go)], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    try:
        for p in procs:
            assert p.stdout.readline().strip() == "ready", p.stderr.read()
        go.touch()  # both start at once
        outs = [p.communicate(timeout=300) for p in procs]
    finally:
        for p in procs:
            p.kill()
    for p, (_, err) in zip(procs, outs):
        assert p.returncode == 0, err[-3000:]
    assert sum(out.count("generating") for out, _ in outs) == 1, "one writes the dataset, the other waits for it"
    manifest = json.loads((root / "cache" / "manifest.json").read_text())["scans"]
    assert len(manifest) == 48 and all(s["status"] == "ok" for s in manifest.values()), manifest
    assert sorted(p.name for p in (root / "scans").iterdir()) == sorted([*manifest, ".complete"])

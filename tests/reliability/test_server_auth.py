"""The team server lets only the team in (benchmark/store/server.py): PostgreSQL asks every connection for
a password, MLflow's basic auth answers 401 to a request without credentials and changes nothing,
the secrets are their owner's alone, and a runner without credentials, or with wrong ones, is one
line and exit 2 with nothing claimed; a member added by the admin trains through the server."""
from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import sys
import urllib.error
import urllib.request

import pytest

from benchmark.run.claims import CLAIMS_EXPERIMENT
from tests.helpers.cluster import team_server
from tests.reliability.conftest import BASELINES, runner_env, start_runner, write_experiment

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def server():
    if shutil.which("runuser") is None and os.geteuid() == 0:
        pytest.fail("runuser is missing: PostgreSQL cannot be started as the postgres user")
    where: list = []
    with team_server(where) as (url, _):
        yield url, where[0]


def _status(url: str, path: str, body: dict | None = None, auth: tuple[str, str] | None = None) -> int:
    import base64

    req = urllib.request.Request(url + path, data=json.dumps(body).encode() if body is not None else None,
                                 headers={"Content-Type": "application/json"}, method="POST" if body else "GET")
    if auth:
        req.add_header("Authorization", "Basic " + base64.b64encode(f"{auth[0]}:{auth[1]}".encode()).decode())
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status
    except urllib.error.HTTPError as e:
        return e.code


def test_only_the_team_gets_in_and_the_secrets_are_private(server):
    url, folder = server
    admin = ("admin", (folder / "admin_password").read_text().strip())
    assert _status(url, "/api/2.0/mlflow/experiments/search?max_results=5") == 401
    assert _status(url, "/api/2.0/mlflow/experiments/create", {"name": "intruder"}) == 401
    assert _status(url, "/api/2.0/mlflow/experiments/search?max_results=5", auth=("admin", "wrong")) == 401
    assert _status(url, "/api/2.0/mlflow/experiments/get-by-name?experiment_name=intruder", auth=admin) == 404, \
        "a refused request changes nothing"
    assert _status(url, "/api/2.0/mlflow/experiments/search?max_results=5", auth=admin) == 200
    for name in ("admin_password", "pg_password", "flask_secret", "basic_auth.ini", "auth.db"):
        assert stat.S_IMODE((folder / name).stat().st_mode) == 0o600, name
    assert stat.S_IMODE((folder / "artifacts").stat().st_mode) == 0o700
    assert stat.S_IMODE(folder.stat().st_mode) & 0o077 in (0, 0o011), "others may at most pass through"
    pg_port = next(ln.split()[-1] for ln in (folder / "pg" / "postmaster.pid").read_text().splitlines()[3:4])
    if os.geteuid() == 0:  # another account of this machine, without the password
        psql = shutil.which("psql") or "psql"
        other = subprocess.run(["runuser", "-u", "nobody", "--", psql, "-h", "127.0.0.1", "-p", pg_port, "-U",
                                "scenebench", "-d", "mlflow", "-w", "-c", "select count(*) from experiments"],
                               capture_output=True, text=True, check=False, env={"PATH": os.environ["PATH"]})
        assert other.returncode != 0 and "password" in other.stderr, other.stdout + other.stderr
    hba = subprocess.run(["runuser", "-u", "postgres", "--", "cat", str(folder / "pg" / "pg_hba.conf")]
                         if os.geteuid() == 0 else ["cat", str(folder / "pg" / "pg_hba.conf")],
                         capture_output=True, text=True, check=True).stdout
    rules = [ln.split() for ln in hba.splitlines() if ln.strip() and not ln.startswith("#")]
    assert rules and all("trust" not in r for r in rules), rules


def _runs(url: str, experiment: str) -> list:
    from mlflow.tracking import MlflowClient

    client = MlflowClient(url)
    exp = client.get_experiment_by_name(experiment)
    return client.search_runs([exp.experiment_id], max_results=1000) if exp else []


def test_a_runner_without_the_right_credentials_is_one_line_and_claims_nothing(server, smoke_cwd):
    url, _ = server
    exp = write_experiment(smoke_cwd / "refused.yaml", "refused", BASELINES[:1])
    claims_before = len(_runs(url, CLAIMS_EXPERIMENT))
    for name, password in ((None, None), ("admin", "wrong")):
        env = {k: v for k, v in runner_env(url).items() if k not in ("MLFLOW_TRACKING_USERNAME",
                                                                    "MLFLOW_TRACKING_PASSWORD")}
        if name:
            env.update(MLFLOW_TRACKING_USERNAME=name, MLFLOW_TRACKING_PASSWORD=password)
        proc = subprocess.run([sys.executable, "-m", "benchmark.cli", "run", str(exp),
                               "--profile", "smoke"], cwd=smoke_cwd, env=env, capture_output=True, text=True,
                              timeout=300, check=False)
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2 and len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr[-3000:]
        assert "MLFLOW_TRACKING_PASSWORD" in lines[0] and "401" in lines[0], lines
    assert _runs(url, "refused") == [] and len(_runs(url, CLAIMS_EXPERIMENT)) == claims_before, "nothing claimed"


def test_a_member_added_by_the_admin_trains_through_the_server(server, smoke_cwd):
    url, folder = server
    port = url.rsplit(":", 1)[1]
    add = subprocess.run([sys.executable, "-m", "benchmark.cli", "server", "--dir", str(folder), "--port", port,
                          "--add-user", "alice"], env=runner_env(url), capture_output=True, text=True, timeout=120,
                         check=False)
    assert add.returncode == 0, add.stdout + add.stderr
    secret = folder / "users" / "alice"
    assert stat.S_IMODE(secret.stat().st_mode) == 0o600 and secret.read_text().strip() not in add.stdout
    exp = write_experiment(smoke_cwd / "member.yaml", "member", BASELINES)
    proc = start_runner(exp, smoke_cwd, url, MLFLOW_TRACKING_USERNAME="alice",
                        MLFLOW_TRACKING_PASSWORD=secret.read_text().strip())
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, out[-2000:] + err[-3000:]
    runs = _runs(url, "member")
    assert sorted(r.data.tags["row"] for r in runs) == sorted(r["row"] for r in BASELINES), "each run once"
    assert all(r.info.status == "FINISHED" for r in runs), [(r.data.tags["row"], r.info.status) for r in runs]

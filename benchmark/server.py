"""``scenebench server`` (``make server``): a team's MLflow tracking server on PostgreSQL.

One foreground process that owns two children: a PostgreSQL cluster under ``DIR/pg`` (created on
the first start; it listens on 127.0.0.1 only, trust authentication for the local user, so only
this machine reaches the database) and ``mlflow server`` on it with the artifacts under
``DIR/artifacts``, served by the server (runners upload and download through HTTP, no shared
file system needed). ``--host`` is the MLflow server's bind address, 127.0.0.1 unless you mean
to expose it. SIGTERM or Ctrl-C stops both. Runners point at it with
``MLFLOW_TRACKING_URI=http://HOST:PORT``.

PostgreSQL refuses to run as root: as root, the cluster belongs to Debian's ``postgres`` user.
"""
from __future__ import annotations

import glob
import os
import shutil
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

from benchmark.errors import UsageError

DATABASE, ROLE = "mlflow", "scenebench"


def pg_bin() -> Path:
    """PostgreSQL's server programs (Debian keeps them out of PATH)."""
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"), key=lambda p: int(p.split("/")[4]))
    if found:
        return Path(found[-1]).parent
    initdb = shutil.which("initdb")
    if initdb:
        return Path(initdb).parent
    raise UsageError("PostgreSQL is not installed (Debian: apt-get install postgresql)")


def _as_db_user() -> list[str]:
    """The prefix that runs a PostgreSQL program as a non-root user."""
    if os.geteuid() != 0:
        return []
    return ["runuser", "-u", "postgres", "--"]


def _run(cmd: list[str], what: str) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        last = (proc.stderr.strip() or proc.stdout.strip() or "no output").splitlines()[-1]
        raise UsageError(f"{what} failed: {last}")


def start_postgres(pgdata: Path, port: int, log: Path) -> None:
    bindir, prefix = pg_bin(), _as_db_user()
    if os.geteuid() == 0:
        pgdata.mkdir(parents=True, exist_ok=True)
        shutil.chown(pgdata, "postgres", "postgres")
        log.touch()
        shutil.chown(log, "postgres", "postgres")
        probe = subprocess.run(prefix + ["test", "-w", str(pgdata)], check=False)
        if probe.returncode != 0:
            raise UsageError(f"{pgdata}: the postgres user cannot reach it (a parent folder is private); "
                             "use a --dir under a world-readable folder")
    if not (pgdata / "PG_VERSION").is_file():
        pgdata.mkdir(parents=True, exist_ok=True)
        _run(prefix + [str(bindir / "initdb"), "-D", str(pgdata), "-U", ROLE, "--auth=trust", "-E", "UTF8"],
             f"initdb {pgdata}")
    opts = f"-p {port} -c listen_addresses=127.0.0.1 -k {pgdata}"
    _run(prefix + [str(bindir / "pg_ctl"), "-D", str(pgdata), "-o", opts, "-l", str(log), "-w", "-t", "60", "start"],
         f"PostgreSQL on 127.0.0.1:{port} (log: {log})")
    psql = prefix + [str(bindir / "psql") if (bindir / "psql").exists() else (shutil.which("psql") or "psql"),
                     "-h", "127.0.0.1", "-p", str(port), "-U", ROLE, "-d", "postgres", "-tAc"]
    have = subprocess.run(psql + [f"SELECT 1 FROM pg_database WHERE datname = '{DATABASE}'"],
                          capture_output=True, text=True, check=False).stdout.strip()
    if have != "1":
        _run(psql + [f"CREATE DATABASE {DATABASE}"], "creating the mlflow database")


def stop_postgres(pgdata: Path) -> None:
    subprocess.run(_as_db_user() + [str(pg_bin() / "pg_ctl"), "-D", str(pgdata), "-m", "fast", "-w", "stop"],
                   capture_output=True, check=False)


def backend_uri(pg_port: int) -> str:
    return f"postgresql+psycopg2://{ROLE}@127.0.0.1:{pg_port}/{DATABASE}"


def serve(folder: Path, host: str, port: int, pg_port: int) -> int:
    folder = folder.resolve()
    folder.mkdir(parents=True, exist_ok=True)
    pgdata, artifacts = folder / "pg", folder / "artifacts"
    artifacts.mkdir(exist_ok=True)
    t0 = time.time()
    start_postgres(pgdata, pg_port, folder / "postgres.log")
    print(f"scenebench server: PostgreSQL up on 127.0.0.1:{pg_port} in {time.time() - t0:.1f} s", flush=True)
    mlflow = Path(sys.executable).with_name("mlflow")
    cmd = [str(mlflow) if mlflow.exists() else "mlflow", "server", "--host", host, "--port", str(port),
           "--backend-store-uri", backend_uri(pg_port), "--artifacts-destination", str(artifacts),
           "--serve-artifacts"]
    env = dict(os.environ, MLFLOW_SERVER_ENABLE_JOB_EXECUTION="false")
    server = subprocess.Popen(cmd, env=env, start_new_session=True)
    stopping = []

    def stop(*_):
        stopping.append(True)

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    try:
        url = f"http://{'127.0.0.1' if host in ('0.0.0.0', '::') else host}:{port}"
        up = False
        while not stopping and server.poll() is None:
            if not up:
                try:
                    with urllib.request.urlopen(url + "/health", timeout=2):
                        up = True
                        print(f"scenebench server: MLflow on {url} (PostgreSQL backend, artifacts in {artifacts}) "
                              f"in {time.time() - t0:.1f} s; runners: MLFLOW_TRACKING_URI={url}", flush=True)
                except OSError:
                    pass
            time.sleep(0.5)
        if not stopping:
            print(f"scenebench: error: the MLflow server exited ({server.returncode}); PostgreSQL stopped",
                  file=sys.stderr)
        return 0 if stopping else (server.returncode or 1)
    finally:
        if server.poll() is None:
            os.killpg(server.pid, signal.SIGTERM)
            try:
                server.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(server.pid, signal.SIGKILL)
                server.wait()
        stop_postgres(pgdata)

"""``scenebench server`` (``make server``): a team's MLflow tracking server on PostgreSQL that lets
only the team in.

One foreground process that owns two children: a PostgreSQL cluster under ``DIR/pg`` and ``mlflow
server`` on it with the artifacts under ``DIR/artifacts``, served by the server (runners upload and
download through HTTP, no shared file system needed). SIGTERM or Ctrl-C stops both.

Who gets in:

- **PostgreSQL** listens on 127.0.0.1 only and asks every connection for a password
  (``scram-sha-256``; no ``trust`` line): another account of this machine cannot read or edit the
  store. The database role's password is generated at the first start into ``DIR/pg_password``
  (0600); the MLflow server gets it in its environment, never on a command line.
- **MLflow's own authentication** (``mlflow server --app-name basic-auth``, MLflow's ``auth``
  extra), on loopback too: a request without a user and password gets 401. The admin's password is
  generated at the first start into ``DIR/admin_password`` (0600); ``--add-user NAME`` makes a team
  member (the server running), with a password in ``DIR/users/NAME`` (0600). What a user may do is
  ``--default-permission`` (MLflow's ``default_permission``, kept in ``DIR/basic_auth.ini``):
  ``EDIT`` by default, so every member logs runs and claims into every experiment; ``READ``
  makes members readers (the admin grants more through MLflow's permission API);
  ``NO_PERMISSIONS`` lets no one but the admin in. Runners carry MLflow's own variables,
  ``MLFLOW_TRACKING_USERNAME`` and ``MLFLOW_TRACKING_PASSWORD``.
- **A checked password is remembered for a minute** (MLflow's ``auth_cache_ttl_seconds``, off by
  default): without it every request hashes the password again (PBKDF2 or scrypt, made slow on
  purpose), about 0.2 s a request on a busy 2-core box, 12 times a cached one's, and a runner makes
  several for every run (claims, heartbeats, lookups). The price: a password changed through
  MLflow's API still lets a process that used it in the last minute in, for up to that minute.
- ``--host`` is the bind address, 127.0.0.1 unless you mean to expose it; another one also sets
  MLflow's DNS-rebinding guard (``--allowed-hosts``) to that host, and the server says that it is
  reachable from the network. MLflow's AI gateway, which the benchmark does not use, stays off.

``DIR``, the artifacts and the secrets are their owner's alone (0700, 0600). PostgreSQL refuses to
run as root: as root, the cluster belongs to Debian's ``postgres`` user, which must reach
``DIR/pg``, so ``DIR`` is then 0711 (others may pass through, not list or read).
"""
from __future__ import annotations

import glob
import os
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

from benchmark.errors import UsageError

DATABASE, ROLE = "mlflow", "scenebench"
ADMIN = "admin"
PG_PASSWORD, ADMIN_PASSWORD, FLASK_SECRET, AUTH_INI, USERS = (
    "pg_password", "admin_password", "flask_secret", "basic_auth.ini", "users")
PERMISSIONS = ("EDIT", "READ", "NO_PERMISSIONS")


def secret(path: Path) -> str:
    """The secret in ``path``, generated there (0600, created exclusively) when missing."""
    if not path.is_file():
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        except FileExistsError:  # a second start at the same moment: its secret stands
            return path.read_text().strip()
        with os.fdopen(fd, "w") as f:
            f.write(secrets.token_urlsafe(24) + "\n")
    path.chmod(0o600)
    return path.read_text().strip()


def private(folder: Path, mode: int = 0o700) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    folder.chmod(mode)
    return folder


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


def _run(cmd: list[str], what: str, env: dict | None = None) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False, env=env)
    if proc.returncode != 0:
        last = (proc.stderr.strip() or proc.stdout.strip() or "no output").splitlines()[-1]
        raise UsageError(f"{what} failed: {last}")


def start_postgres(pgdata: Path, port: int, log: Path, password: str) -> None:
    """The cluster (made on the first start, password authentication only) running on 127.0.0.1:port."""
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
        with tempfile.TemporaryDirectory() as tmp:  # initdb reads the role's password from a file
            pwfile = Path(tmp) / "pw"
            pwfile.write_text(password + "\n")
            pwfile.chmod(0o600)
            if os.geteuid() == 0:
                shutil.chown(tmp, "postgres", "postgres")
                shutil.chown(pwfile, "postgres", "postgres")
            _run(prefix + [str(bindir / "initdb"), "-D", str(pgdata), "-U", ROLE, "--auth=scram-sha-256",
                           f"--pwfile={pwfile}", "-E", "UTF8"], f"initdb {pgdata}")
    hba = pgdata / "pg_hba.conf"
    lines = [ln.split() for ln in _read_as_db_user(hba).splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if any("trust" in ln for ln in lines):
        raise UsageError(f"{hba}: this cluster lets connections in without a password (trust; made by an older "
                         f"scenebench): move {pgdata.parent} away and start again (its runs: `scenebench import` "
                         f"from their records)")
    opts = f"-p {port} -c listen_addresses=127.0.0.1 -k {pgdata}"
    _run(prefix + [str(bindir / "pg_ctl"), "-D", str(pgdata), "-o", opts, "-l", str(log), "-w", "-t", "60", "start"],
         f"PostgreSQL on 127.0.0.1:{port} (log: {log})")
    psql = prefix + [str(bindir / "psql") if (bindir / "psql").exists() else (shutil.which("psql") or "psql"),
                     "-h", "127.0.0.1", "-p", str(port), "-U", ROLE, "-d", "postgres", "-tAc"]
    env = dict(os.environ, PGPASSWORD=password)  # libpq's own variable: not on any command line
    have = subprocess.run(psql + [f"SELECT 1 FROM pg_database WHERE datname = '{DATABASE}'"],
                          capture_output=True, text=True, check=False, env=env).stdout.strip()
    if have != "1":
        _run(psql + [f"CREATE DATABASE {DATABASE}"], "creating the mlflow database", env)


def _read_as_db_user(path: Path) -> str:
    if os.geteuid() != 0:
        return path.read_text()
    return subprocess.run(_as_db_user() + ["cat", str(path)], capture_output=True, text=True, check=True).stdout


def stop_postgres(pgdata: Path) -> None:
    subprocess.run(_as_db_user() + [str(pg_bin() / "pg_ctl"), "-D", str(pgdata), "-m", "fast", "-w", "stop"],
                   capture_output=True, check=False)


def backend_uri(pg_port: int) -> str:
    return f"postgresql+psycopg2://{ROLE}@127.0.0.1:{pg_port}/{DATABASE}"


LOOPBACK = ("127.0.0.1", "localhost", "::1")
AUTH_CACHE_S = 60  # how long MLflow keeps a checked password (the module's docstring says why)


def write_auth_config(folder: Path, default_permission: str) -> Path:
    """MLflow's basic_auth.ini (0600): its user store beside the secrets, and what users may do."""
    if default_permission not in PERMISSIONS:
        raise UsageError(f"--default-permission {default_permission!r}: choose one of {', '.join(PERMISSIONS)}")
    path = folder / AUTH_INI
    text = ("[mlflow]\n"
            f"default_permission = {default_permission}\n"
            f"database_uri = sqlite:///{folder / 'auth.db'}\n"
            f"admin_username = {ADMIN}\n"
            "authorization_function = mlflow.server.auth:authenticate_request_basic_auth\n"
            f"auth_cache_ttl_seconds = {AUTH_CACHE_S}\n")
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    path.chmod(0o600)
    return path


def server_env(folder: Path, pg_password: str) -> dict[str, str]:
    """What the MLflow server runs with: its secrets in its environment, not on its command line."""
    return dict(os.environ, MLFLOW_SERVER_ENABLE_JOB_EXECUTION="false", MLFLOW_ENABLE_AI_GATEWAY="false",
                PGPASSWORD=pg_password, MLFLOW_AUTH_CONFIG_PATH=str(folder / AUTH_INI),
                MLFLOW_AUTH_ADMIN_PASSWORD=secret(folder / ADMIN_PASSWORD),
                MLFLOW_FLASK_SERVER_SECRET_KEY=secret(folder / FLASK_SECRET))


def serve(folder: Path, host: str, port: int, pg_port: int, default_permission: str = "EDIT") -> int:
    folder = folder.resolve()
    private(folder, 0o711 if os.geteuid() == 0 else 0o700)
    pgdata, artifacts = folder / "pg", private(folder / "artifacts")
    pg_password = secret(folder / PG_PASSWORD)
    write_auth_config(folder, default_permission)
    for f in (folder / "auth.db", folder / "postgres.log"):  # password hashes, the database's log: private
        os.close(os.open(f, os.O_WRONLY | os.O_CREAT, 0o600))
        f.chmod(0o600)
    t0 = time.time()
    start_postgres(pgdata, pg_port, folder / "postgres.log", pg_password)
    print(f"scenebench server: PostgreSQL up on 127.0.0.1:{pg_port} in {time.time() - t0:.1f} s (password "
          f"authentication only)", flush=True)
    mlflow = Path(sys.executable).with_name("mlflow")
    cmd = [str(mlflow) if mlflow.exists() else "mlflow", "server", "--app-name", "basic-auth", "--host", host,
           "--port", str(port), "--backend-store-uri", backend_uri(pg_port), "--artifacts-destination",
           str(artifacts), "--serve-artifacts"]
    if host not in LOOPBACK:  # MLflow 3's DNS-rebinding guard: requests must name this host
        import socket

        names = sorted({"localhost", "127.0.0.1"} | (
            {socket.gethostname(), socket.getfqdn()} if host in ("0.0.0.0", "::") else {host}))
        cmd += ["--allowed-hosts", ",".join([*names, *(f"{n}:{port}" for n in names)])]
        print(f"scenebench server: bound to {host}: reachable from the network, by anyone with a user and "
              f"password of this server", flush=True)
    server = subprocess.Popen(cmd, env=server_env(folder, pg_password), start_new_session=True)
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
                              f"in {time.time() - t0:.1f} s, basic auth, users may {default_permission}; runners: "
                              f"MLFLOW_TRACKING_URI={url} MLFLOW_TRACKING_USERNAME={ADMIN} "
                              f"MLFLOW_TRACKING_PASSWORD=\"$(cat {folder / ADMIN_PASSWORD})\" (a member's: "
                              f"`scenebench server --dir {folder} --add-user NAME`)", flush=True)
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


def add_user(folder: Path, name: str, port: int, host: str = "127.0.0.1") -> Path:
    """A team member on the running server: an MLflow user with a generated password in
    ``DIR/users/NAME`` (0600); the admin's credentials (``DIR/admin_password``) make it."""
    import re
    import warnings

    with warnings.catch_warnings():  # the auth client imports MLflow's server app: a starlette notice
        warnings.simplefilter("ignore")
        from mlflow.server.auth.client import AuthServiceClient

    if not re.fullmatch(r"[A-Za-z0-9_.@-]{1,64}", name):
        raise UsageError(f"--add-user {name!r}: a user name is letters, digits and _ . @ - (64 at most)")
    folder = folder.resolve()
    if not (folder / ADMIN_PASSWORD).is_file():
        raise UsageError(f"{folder}: no team server here (no {ADMIN_PASSWORD}; start it with `scenebench server "
                         f"--dir {folder}` first)")
    path = private(folder / USERS) / name
    if path.exists():
        raise UsageError(f"user {name!r} exists already (its password: {path})")
    password = secret(path)
    os.environ["MLFLOW_TRACKING_USERNAME"], os.environ["MLFLOW_TRACKING_PASSWORD"] = (
        ADMIN, (folder / ADMIN_PASSWORD).read_text().strip())
    try:
        AuthServiceClient(f"http://{host}:{port}").create_user(name, password)
    except Exception as e:  # noqa: BLE001 - the server's refusal, whatever its kind, is one line
        path.unlink(missing_ok=True)
        raise UsageError(f"could not add {name!r} on http://{host}:{port}: {str(e).splitlines()[0][:200]}") from None
    return path

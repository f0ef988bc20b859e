"""Real daemons a test starts and stops by PID: a one-node SLURM cluster (munge, slurmctld, slurmd)
and the team server of `make server` (PostgreSQL + MLflow). Nothing is left behind: every daemon
lives in a temp folder of its own and is killed at the end."""
from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from benchmark.store.tracking import CREDENTIALS
from tests.helpers.ui import REPO, free_port, stop

SLURM_CONF = """ClusterName=scenebench
SlurmctldHost={host}
SlurmUser=root
SlurmctldPort={ctld_port}
SlurmdPort={d_port}
AuthType=auth/munge
AuthInfo=socket={dir}/munge.sock,cred_expire=10
StateSaveLocation={dir}/state
SlurmdSpoolDir={dir}/spool
SlurmctldPidFile={dir}/slurmctld.pid
SlurmdPidFile={dir}/slurmd.pid
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
ReturnToService=2
MpiDefault=none
JobCompType=jobcomp/none
KillWait=5
MinJobAge=600
SlurmctldLogFile={dir}/slurmctld.log
SlurmdLogFile={dir}/slurmd.log
NodeName={host} CPUs={cpus} RealMemory={mem_mb} State=UNKNOWN
PartitionName=debug Nodes={host} Default=YES MaxTime=INFINITE State=UP
"""


def slurm_missing() -> str | None:
    """Why a SLURM cluster cannot be started here, or None."""
    if os.geteuid() != 0:
        return "the one-node SLURM cluster runs its daemons as root"
    for prog in ("munged", "slurmctld", "slurmd", "sbatch"):
        if shutil.which(prog) is None and not Path(f"/usr/sbin/{prog}").exists():
            return f"{prog} is not installed (make test installs slurm-wlm and munge)"
    return None


def _pid(path: Path) -> int | None:
    try:
        return int(path.read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return None


def _kill(pid: int | None) -> None:
    if pid is None:
        return
    try:
        os.kill(pid, signal.SIGTERM)
    except ProcessLookupError:
        return
    for _ in range(100):
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return
        time.sleep(0.1)
    try:
        os.kill(pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


@contextmanager
def slurm_cluster() -> Iterator[dict]:
    """A one-node cluster on this host; yields the environment (SLURM_CONF) its clients need."""
    d = Path(tempfile.mkdtemp(prefix="scenebench-slurm-"))
    (d / "state").mkdir()
    (d / "spool").mkdir()
    mem_kib = int(next(ln for ln in Path("/proc/meminfo").read_text().splitlines() if ln.startswith("MemTotal")).split()[1])
    conf = d / "slurm.conf"
    conf.write_text(SLURM_CONF.format(host=socket.gethostname(), dir=d, ctld_port=free_port(), d_port=free_port(),
                                      cpus=os.cpu_count() or 1, mem_mb=int(mem_kib / 1024 * 0.8)))
    key = d / "munge.key"
    key.write_bytes(os.urandom(128))
    key.chmod(0o600)
    env = dict(os.environ, SLURM_CONF=str(conf))
    sbin = "/usr/sbin"
    t0 = time.monotonic()
    try:
        subprocess.run([f"{sbin}/munged", "--force", f"--socket={d}/munge.sock", f"--key-file={key}",
                        f"--pid-file={d}/munged.pid", f"--log-file={d}/munged.log", f"--seed-file={d}/munged.seed"],
                       check=True, env=env)
        subprocess.run([f"{sbin}/slurmctld"], check=True, env=env)
        subprocess.run([f"{sbin}/slurmd"], check=True, env=env)
        deadline = time.monotonic() + 60
        while True:
            out = subprocess.run(["sinfo", "-h", "-o", "%t"], capture_output=True, text=True, env=env, check=False).stdout.strip()
            if out in ("idle", "mix", "alloc"):
                break
            assert time.monotonic() < deadline, f"the node did not come up ({out!r}):\n" + \
                (d / "slurmctld.log").read_text()[-2000:]
            time.sleep(0.3)
        env["SCENEBENCH_TEST_SLURM_START_S"] = f"{time.monotonic() - t0:.2f}"
        yield env
    finally:
        for name in ("slurmd", "slurmctld", "munged"):
            _kill(_pid(d / f"{name}.pid"))
        shutil.rmtree(d, ignore_errors=True)


@contextmanager
def team_server(folder: list | None = None) -> Iterator[tuple[str, float]]:
    """`make server`'s process (PostgreSQL + MLflow) in a temp folder; yields (URL, start-up s), with
    this process (and so the runners it starts) carrying the admin's credentials; ``folder``, when
    given, gets the server's folder appended."""
    d = Path(tempfile.mkdtemp(prefix="scenebench-server-"))
    d.chmod(0o755)  # PostgreSQL runs as the postgres user when we are root
    port, pg_port = free_port(), free_port()
    env = dict(os.environ, PYTHONPATH=str(REPO))
    log = open(d / "server.log", "w")  # noqa: SIM115 - open for the server's lifetime
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "benchmark.cli", "server", "--dir", str(d / "srv"),
                             "--port", str(port), "--pg-port", str(pg_port)], env=env, stdout=log,
                            stderr=subprocess.STDOUT, start_new_session=True)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 120
        while True:
            assert proc.poll() is None, (d / "server.log").read_text()[-3000:]
            assert time.monotonic() < deadline, "the team server did not come up"
            try:
                with urllib.request.urlopen(url + "/health", timeout=2):
                    break
            except OSError:
                time.sleep(0.3)
        before = {k: os.environ.get(k) for k in CREDENTIALS}
        os.environ[CREDENTIALS[0]] = "admin"
        os.environ[CREDENTIALS[1]] = (d / "srv" / "admin_password").read_text().strip()
        if folder is not None:
            folder.append(d / "srv")
        try:
            yield url, time.monotonic() - t0
        finally:
            for k, v in before.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
    finally:
        stop(proc, 60)  # SIGTERM to the server process: it stops MLflow and PostgreSQL itself
        log.close()
        leftover = subprocess.run(["pgrep", "-f", str(d)], capture_output=True, text=True, check=False).stdout.split()
        for pid in leftover:
            _kill(int(pid))
        shutil.rmtree(d, ignore_errors=True)

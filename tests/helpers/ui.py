"""`make ui` as a test starts it: the Makefile's own recipe on a free loopback port, stopped by PID."""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def make_ui_command() -> str:
    """The recipe of the Makefile's ``ui`` target, as make would hand it to the shell."""
    lines = (REPO / "Makefile").read_text().splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith("ui:"))
    recipe = []
    for ln in lines[start + 1:]:
        if not ln.startswith("\t"):
            break
        recipe.append(ln[1:].removeprefix("@"))  # make's "do not echo" marker is not the shell's
    cmd = "\n".join(recipe)  # backslash-newline continuations go to the shell as make passes them
    return cmd.replace("$(VENV)", str(Path(sys.executable).parents[1])).replace("$$", "$")


def stop(proc: subprocess.Popen, timeout: float, group: bool = False) -> None:
    """SIGTERM (to its process group when ``group``), then SIGKILL to the group after ``timeout``."""
    if group:
        os.killpg(proc.pid, signal.SIGTERM)
    else:
        proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


@contextmanager
def serve_ui(cwd: Path, store: str, log_name: str = "ui.log") -> Iterator[tuple[str, int, Path]]:
    """`make ui` for ``store``; yields (base URL, port, log file) once /health answers."""
    port = free_port()
    env = dict(os.environ, PORT=str(port), MLFLOW_TRACKING_URI=store, MLFLOW_SERVER_ENABLE_JOB_EXECUTION="false",
               PYTHONPATH=str(REPO))
    log_path = cwd / log_name
    log = open(log_path, "w")  # noqa: SIM115 - open for the server's lifetime
    server = subprocess.Popen(["bash", "-c", make_ui_command()], cwd=cwd, env=env, stdout=log,
                              stderr=subprocess.STDOUT, start_new_session=True)
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 120
        while True:
            assert server.poll() is None, log_path.read_text()[-3000:]
            assert time.monotonic() < deadline, "the MLflow UI did not come up"
            try:
                with urllib.request.urlopen(base + "/health", timeout=2) as r:
                    if r.status == 200:
                        break
            except OSError:
                time.sleep(0.25)
        yield base, port, log_path
    finally:
        stop(server, 20, group=True)
        log.close()

"""The training child of a runner, forked from a process that has imported Lightning once.

A runner trains each run in a child process of its own, so that a crash or a kill loses that run
only and leaves the runner (and its claims on the other runs) alone. Started as a fresh
``python -m benchmark.cli fit``, every child imported Lightning, torch, MLflow and the networks
again: about 10 s of CPU per run on a 2-core machine, a third of a smoke-sized fit. Here a
forkserver (multiprocessing's) imports them once per runner and forks each child from that
state; the child then runs ``benchmark.cli`` as ``python -m`` does, the very command a user types.

The child dies with its runner: the forkserver asks the kernel for SIGKILL when the runner dies
(benchmark/run/fit_server.py, the first module it imports), and each child asks for the same when
the forkserver dies. The child's name (``comm``, what ``ps`` and ``top`` show) is ``scenebench fit``.
"""
from __future__ import annotations

import ctypes
import multiprocessing
import os
import runpy
import signal
import subprocess
import sys
import warnings
from collections.abc import Iterator
from pathlib import Path

# benchmark.run.fit_server first, then what a fit imports, all but the user's own modules: Lightning,
# torch and the data module (through benchmark.train.lightning_cli), the networks the configs name,
# MLflow, its SQL store and what its run context looks for (git, IPython), pandas, and
# matplotlib's Agg canvas (the confusion matrix).
PRELOAD = ["benchmark.run.fit_server", "benchmark.train.lightning_cli", "models.pointnet", "models.dgcnn", "models.pointnet2",
           "models.pointnext", "models.resnet14", "models.multitask", "datamodules.prepare", "mlflow",
           "mlflow.tracking", "mlflow.store.tracking.sqlalchemy_store", "git", "IPython", "pandas",
           "matplotlib.figure", "matplotlib.backends.backend_agg"]
NAME = b"scenebench fit"  # at most 15 bytes: the kernel's limit for a task's name
_PR_SET_NAME, _PR_SET_PDEATHSIG = 15, 1
_PACKAGES = ("benchmark", "models", "datamodules")
_context = None
_stamp: tuple | None = None  # the suite's source files when the forkserver imported them


def _source_stamp() -> tuple:
    root = Path(__file__).resolve().parents[1]
    return tuple(sorted((str(f), st.st_mtime_ns, st.st_size) for pkg in _PACKAGES for f in (root / pkg).rglob("*.py")
                        for st in [f.stat()]))


def _forkserver():
    global _context, _stamp
    if _context is None:
        _stamp = _source_stamp()
        _context = multiprocessing.get_context("forkserver")
        _context.set_forkserver_preload(PRELOAD)
    return _context


def _child(argv: list[str], python_path: list[str], stderr, runner: int, env: dict[str, str],
           cwd: str | None, stdout: str | None) -> None:
    os.dup2(stderr.fileno(), 2)
    stderr.close()
    if stdout is not None:
        fd = os.open(stdout, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
        os.dup2(fd, 1)
        os.close(fd)
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
        prctl(_PR_SET_NAME, ctypes.c_char_p(NAME), 0, 0, 0)
        prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)  # when the forkserver goes
    except (OSError, AttributeError):
        pass
    _let_the_forkserver_go()
    try:
        os.kill(runner, 0)  # the runner died before the signal was armed: nobody is waiting
    except ProcessLookupError:
        os._exit(1)
    os.environ.clear()  # the parent's environment now, as a new process would have it
    os.environ.update(env)
    import tempfile

    tempfile.tempdir = None  # chosen again from this environment (TMPDIR) on next use
    if "OMP_NUM_THREADS" in env:  # torch sized its thread pool from the forkserver's environment
        import torch

        torch.set_num_threads(int(env["OMP_NUM_THREADS"]))
    if cwd is not None:
        os.chdir(cwd)
    if python_path:  # a user's own backbone: its folder on the path, for this child and its own
        sys.path[:0] = python_path
        os.environ["PYTHONPATH"] = os.pathsep.join([*python_path, os.environ.get("PYTHONPATH", "")])
    sys.argv = ["scenebench", *argv]
    # runpy warns that benchmark.cli, imported by the forkserver, runs again as __main__: harmless
    # here (the module only defines functions), and a line of noise before every run.
    warnings.filterwarnings("ignore", message=r".*found in sys\.modules after import of package",
                            category=RuntimeWarning)
    # What `python -m benchmark.cli ARGV` runs, here from the imported state (the CLI also
    # imports this module, through the runner: running it by name keeps imports one way).
    runpy.run_module("benchmark.cli", run_name="__main__", alter_sys=False)


def _let_the_forkserver_go() -> None:
    """Close this child's copy of the runner's end of the forkserver's lifeline. multiprocessing
    hands it to every child (so that a child could fork from the same server), and the server
    exits only when no process holds it: with the copy, a killed runner's forkserver, and with it
    the training child, would live on."""
    from multiprocessing import forkserver

    server = getattr(forkserver, "_forkserver", None)
    fd = getattr(server, "_forkserver_alive_fd", None)
    if fd is not None:
        os.close(fd)
        server._forkserver_alive_fd = None


class FitProcess:
    """``scenebench fit ARGV`` in a forked child: ``stderr`` yields its lines, ``wait()`` its exit status.

    The child's environment is this process's at the start, updated by ``env``, as a new process
    would get it (not the forkserver's, which is this process's when the server started); ``cwd``
    is the child's working directory, ``stdout`` a file its output is appended to (else this
    process's standard output).
    """

    def __init__(self, argv: list[str], python_path: list[str] | None = None, env: dict[str, str] | None = None,
                 cwd: str | os.PathLike | None = None, stdout: str | os.PathLike | None = None):
        ctx = _forkserver()
        read, write = ctx.Pipe(duplex=False)
        args = (list(argv), list(python_path or []), write, os.getpid(), {**os.environ, **(env or {})},
                None if cwd is None else str(cwd), None if stdout is None else str(stdout))
        self._proc = ctx.Process(target=_child, args=args, name="scenebench fit")
        self._proc.start()
        write.close()
        self.pid = self._proc.pid
        self._stderr = os.fdopen(os.dup(read.fileno()), "r", errors="replace")
        read.close()

    @property
    def stderr(self) -> Iterator[str]:
        return self._stderr

    def wait(self, timeout: float | None = None) -> int:
        """The child's exit status; ``subprocess.TimeoutExpired`` if it runs past ``timeout`` s."""
        self._proc.join(timeout)
        if self._proc.exitcode is None and timeout is not None:
            raise subprocess.TimeoutExpired("scenebench fit", timeout)
        self._stderr.close()
        code = self._proc.exitcode
        return 1 if code is None else code


def forkable(argv: list[str]) -> bool:
    """Whether a fit can run in a forked child: one process, and the suite's code as the
    forkserver imported it. Lightning starts the other processes of a multi-device run by
    re-running this process's command line, which a forked child lacks; such fits
    (``--trainer.devices 2``, a strategy, nodes) start as a fresh ``scenebench fit``, and so does
    every fit once a source file changed after the server started (an edit or a checkout during a
    long ``run``: the run records the commit it finds, so it must run that commit's code)."""
    if _stamp is not None and _source_stamp() != _stamp:
        return False
    for flag, value in zip(argv, [*argv[1:], ""]):
        name, _, inline = flag.partition("=")
        if name in ("--trainer.strategy", "--trainer.num_nodes"):
            return False
        if name == "--trainer.devices" and (inline or value) != "1":
            return False
    return True

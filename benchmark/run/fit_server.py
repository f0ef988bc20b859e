"""Imported first, and only, by the forkserver of benchmark/run/fit_process.py: the server asks the
kernel for SIGKILL when its parent, the runner, dies. Left to notice the runner's death itself,
the server would first unload the hundreds of modules it imported (seconds), and its training
children, which die with it, would train on meanwhile, beside the rerun that takes their runs over."""
import ctypes
import signal

try:
    ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
except (OSError, AttributeError):  # not Linux: the server exits when the runner's end of its pipe closes
    pass

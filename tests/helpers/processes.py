"""Whether a process still runs, as the tests that kill runners, fits and DDP ranks ask it."""
from pathlib import Path


def alive(pid: int) -> bool:
    """False once the process has ended: gone, or a zombie (dead, not yet reaped by its parent)."""
    try:
        state = next(ln for ln in Path(f"/proc/{pid}/status").read_text().splitlines() if ln.startswith("State:"))
    except (FileNotFoundError, ProcessLookupError):
        return False
    return "Z" not in state.split()[1]

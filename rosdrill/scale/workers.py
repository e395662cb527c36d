"""Worker processes tied to their parent: they exit when it dies, even by SIGKILL."""

from __future__ import annotations

import os
import signal
import sys
from concurrent.futures import ProcessPoolExecutor

__all__ = ["die_with_parent", "process_pool"]

_PR_SET_PDEATHSIG = 1


def die_with_parent() -> None:
    """Pool initializer: ask the kernel to kill this process when its parent dies.

    Linux only (``prctl(PR_SET_PDEATHSIG, SIGKILL)``); elsewhere a no-op. A worker whose
    parent is already gone when it starts exits at once.
    """
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    parent = os.getppid()
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
    if os.getppid() != parent:
        os._exit(1)


def process_pool(workers: int) -> ProcessPoolExecutor:
    """A process pool whose workers die with the process that made it."""
    return ProcessPoolExecutor(max_workers=workers, initializer=die_with_parent)

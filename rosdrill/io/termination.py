"""A termination request (SIGTERM) that cannot be lost on its way to the main loop.

Python runs a signal handler between two bytecodes of the main thread, wherever that
thread is. When it is inside code that C calls and whose errors C drops, the handler's
exception goes nowhere: seen here inside a weakref callback of the import lock
(reported as "Exception ignored") and inside ``abc.register`` called from a compiled
module's import (pandas' ``_libs.interval``: nothing reported at all). The run then
went on to its end and exited 0, 3 times in 140 runs signalled just after the recording
started, with both cores busy (``scripts/sigterm_stress.py``).

So the handler also records the request here, and the places that loop for long or are
about to commit output call `check`, which raises the exit again. `quiet_dropped_exits`
keeps the dropped exit from printing a traceback on the way.
"""

from __future__ import annotations

import sys
from typing import Any

_requested: int | None = None

__all__ = ["check", "clear", "quiet_dropped_exits", "request", "requested"]


def request(signum: int) -> None:
    """Record that the process was asked to stop by signal ``signum``."""
    global _requested
    _requested = int(signum)


def requested() -> int | None:
    """The signal that asked the process to stop, or None."""
    return _requested


def clear() -> None:
    """Forget a request (tests; an embedding application that handled it)."""
    global _requested
    _requested = None


def check() -> None:
    """Raise ``SystemExit(128 + signum)`` if a stop was requested."""
    if _requested is not None:
        raise SystemExit(128 + _requested)


def quiet_dropped_exits() -> None:
    """Report nothing for an exit that Python drops as unraisable after a stop request.

    Every other unraisable exception goes to the hook that was installed before.
    """
    previous = sys.unraisablehook
    if getattr(previous, "_rosdrill_quiet", False):
        return

    def hook(unraisable: Any) -> None:
        if _requested is not None and isinstance(unraisable.exc_value, SystemExit):
            return  # raised again at the next check point
        previous(unraisable)

    hook._rosdrill_quiet = True  # type: ignore[attr-defined]
    sys.unraisablehook = hook

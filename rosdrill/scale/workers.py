"""Worker processes tied to their parent: they exit when it dies, even by SIGKILL."""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any, TypeVar

__all__ = ["die_with_parent", "fan_out", "fan_out_workers", "process_pool"]

T = TypeVar("T")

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


#: the tasks of the `fan_out` running now: a forked worker finds them here by index
_TASKS: Sequence[Callable[[], Any]] = ()


def _run_task(i: int) -> Any:
    return _TASKS[i]()


def fan_out_workers(tasks: int, workers: int | None = None) -> int:
    """The worker processes `fan_out` runs ``tasks`` tasks in: 1 where it runs them here."""
    from rosdrill.sim.plant import available_threads

    n = min(tasks, workers if workers is not None else available_threads())
    if n <= 1 or "fork" not in multiprocessing.get_all_start_methods() or _TASKS:
        return 1
    return n


def fan_out(tasks: Sequence[Callable[[], T]], workers: int | None = None) -> list[T]:
    """Each task's result, in order: the tasks run side by side in forked worker
    processes (``workers``, by default the threads a process may step MuJoCo in:
    `rosdrill.sim.plant.available_threads`). Serially, in this process, where one worker
    would do, for a single task, inside a worker, or where processes cannot be forked
    (not Linux or macOS).

    Each worker steps MuJoCo on as many threads as this process would: a plant splits
    its drills into as many models as it has threads, and a model's friction solve
    stops on all its drills together, so a stuck rotor's speed (its 1e-18 rad/s
    residual) depends on how the drills are split. With a thread per worker, one of the
    nineteenth encoder family's calibrations ended elsewhere than one after another;
    with the same split, the results are the same bit for bit
    (``scripts/bench_fan_out.py``).

    A task is a closure over whatever this process holds (a fork copies it): nothing is
    pickled but its result. It must not depend on what an earlier task changed: a worker
    runs several tasks, one after another, and what they change stays in that worker
    (its caches with it) and never reaches this process.
    """
    global _TASKS
    n = fan_out_workers(len(tasks), workers)
    if n <= 1:
        return [task() for task in tasks]
    sys.stdout.flush()
    sys.stderr.flush()
    _TASKS = tasks
    try:
        with ProcessPoolExecutor(
            max_workers=n,
            mp_context=multiprocessing.get_context("fork"),
            initializer=die_with_parent,
        ) as pool:
            return list(pool.map(_run_task, range(len(tasks))))
    finally:
        _TASKS = ()

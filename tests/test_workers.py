"""Pool workers die with their parent, even when the parent is killed with SIGKILL."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

PARENT = """
import time
from rosdrill.scale.workers import process_pool
pool = process_pool(1)
future = pool.submit(__import__("os").getpid)
print(future.result(), flush=True)
pool.submit(time.sleep, 60)
time.sleep(60)
"""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as fh:  # a zombie has exited
        return fh.read().split()[2] != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="prctl(PR_SET_PDEATHSIG) is Linux's")
def test_a_worker_exits_when_its_parent_is_killed() -> None:
    parent = subprocess.Popen([sys.executable, "-c", PARENT], stdout=subprocess.PIPE, text=True)
    assert parent.stdout is not None
    worker = int(parent.stdout.readline())
    assert _alive(worker)
    parent.send_signal(signal.SIGKILL)
    parent.wait(timeout=10)
    deadline = time.monotonic() + 10
    while _alive(worker) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(worker), f"worker {worker} outlived its killed parent"


# -- fan_out: independent tasks side by side in forked workers ----------------------------
def _pid_and_threads() -> tuple[int, str | None]:
    return os.getpid(), os.environ.get("ROSDRILL_THREADS")


def _nested() -> list[int]:
    from rosdrill.scale.workers import fan_out

    return [pid for pid, _ in fan_out([_pid_and_threads, _pid_and_threads])]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="forked workers")
def test_fan_out_returns_each_result_in_order_from_forked_workers(monkeypatch: pytest.MonkeyPatch) -> None:
    from functools import partial

    from rosdrill.scale.workers import fan_out

    monkeypatch.setenv("ROSDRILL_THREADS", "4")
    state = {"offset": 10, "runs": 0}  # a closure over this process's state: the fork copies it

    def task(i: int) -> int:
        state["runs"] += 1  # a worker's own copy: this process never sees it
        return i * i + state["offset"]

    assert fan_out([partial(task, i) for i in range(7)], workers=2) == [i * i + 10 for i in range(7)]
    assert state["runs"] == 0
    got = fan_out([_pid_and_threads] * 4, workers=2)
    assert all(pid != os.getpid() for pid, _ in got)
    assert len({pid for pid, _ in got}) <= 2
    assert {threads for _, threads in got} == {"4"}  # each steps MuJoCo as this process would


def test_fan_out_runs_here_for_one_worker_one_task_or_inside_a_worker(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from rosdrill.scale.workers import fan_out

    monkeypatch.setenv("ROSDRILL_THREADS", "1")
    assert [pid for pid, _ in fan_out([_pid_and_threads] * 3)] == [os.getpid()] * 3
    monkeypatch.setenv("ROSDRILL_THREADS", "2")
    assert fan_out([_pid_and_threads]) == [(os.getpid(), "2")]
    if sys.platform.startswith("linux"):
        inner = fan_out([_nested, _nested])
        for pids in inner:  # each worker ran its own tasks itself, not in workers of its own
            assert len(set(pids)) == 1 and pids[0] != os.getpid()


def _fails() -> None:
    raise ValueError("task 1 failed")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="forked workers")
def test_fan_out_raises_a_tasks_error() -> None:
    from rosdrill.scale.workers import fan_out

    with pytest.raises(ValueError, match="task 1 failed"):
        fan_out([_pid_and_threads, _fails], workers=2)

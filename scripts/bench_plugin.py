"""What the pytest plugin costs over a bare run, and 16 offsets through run_many.

    python scripts/bench_plugin.py [--repeats 3]

One pytest session (fresh process) runs a warm-up test, then alternately a bare test
(``rosdrill.run()`` and a check of the reading by hand) and a plugin test (the same run
through the ``rosdrill_run`` fixture and `rosdrill.testing.assert_symmetric_reading`);
the figure is the median of each test's setup + call + teardown, from pytest's own
``--durations``. Then, in this process, ``rosdrill.run_many(offsets(16))`` after a
warm-up run. Also printed: whole fresh processes, ``python -c "rosdrill.run()"``
against ``pytest`` on the plugin test alone (pytest's own start-up included).
"""

from __future__ import annotations

import argparse
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TESTS = """
import pytest
import rosdrill
from rosdrill.testing import assert_symmetric_reading

def test_0_warm_up():
    rosdrill.run(**{"loop.duration_s": 0.01})

@pytest.mark.parametrize("i", range(REPEATS))
def test_bare(i):
    run = rosdrill.run()
    assert all(c.values["symmetric"] and c.values["a_enc_counts"] == 4 for c in run.judged_cycles())

@pytest.mark.parametrize("i", range(REPEATS))
def test_plugin(rosdrill_run, i):
    assert_symmetric_reading(rosdrill_run(), steps=4)
"""

ONE = """
from rosdrill.testing import assert_symmetric_reading

def test_default(rosdrill_run):
    assert_symmetric_reading(rosdrill_run(), steps=4)
"""


def durations(output: str, name: str) -> list[float]:
    """Total setup + call + teardown per test id of ``name``, from --durations=0."""
    per: dict[str, float] = {}
    for m in re.finditer(r"^([\d.]+)s (setup|call|teardown)\s+(\S+)$", output, re.M):
        if f"::{name}[" in m.group(3):
            per[m.group(3)] = per.get(m.group(3), 0.0) + float(m.group(1))
    return list(per.values())


def wall(cmd: list[str], cwd: Path) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, cwd=cwd, check=True, capture_output=True)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        (d / "test_costs.py").write_text(TESTS.replace("REPEATS", str(args.repeats)))
        (d / "test_one.py").write_text(ONE)
        res = subprocess.run(
            [
                sys.executable,
                "-m",
                "pytest",
                "-q",
                "-p",
                "no:cacheprovider",
                "--durations=0",
                "--durations-min=0",
                "test_costs.py",
            ],
            cwd=d,
            capture_output=True,
            text=True,
            check=True,
        )
        bare_t = statistics.median(durations(res.stdout, "test_bare"))
        plugin_t = statistics.median(durations(res.stdout, "test_plugin"))
        proc_bare = statistics.median(
            wall([sys.executable, "-c", "import rosdrill; rosdrill.run()"], d) for _ in range(args.repeats)
        )
        proc_pytest = statistics.median(
            wall([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "test_one.py"], d)
            for _ in range(args.repeats)
        )
    import rosdrill
    from rosdrill.testing import offsets

    rosdrill.run(**{"loop.duration_s": 0.01})  # imports and the compiled solver, once
    many = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        rosdrill.run_many(offsets(16))
        many.append(time.perf_counter() - t0)
    print(f"bare test (rosdrill.run, by hand):  {bare_t:.3f} s")
    print(
        f"plugin test (rosdrill_run, assert): {plugin_t:.3f} s  "
        f"(adds {plugin_t - bare_t:+.3f} s; target < 0.5 s)"
    )
    print(f"run_many, 16 offsets, in-process:   {statistics.median(many):.2f} s  (target < 3 s)")
    print(
        f"fresh processes: python -c rosdrill.run() {proc_bare:.2f} s, "
        f"pytest on one plugin test {proc_pytest:.2f} s"
    )


if __name__ == "__main__":
    main()

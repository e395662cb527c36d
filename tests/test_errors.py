"""The one error type for bad input crosses process boundaries intact; the shared
check of a number of seconds, and the bench scripts' refusal of a bad physics step."""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pytest

from rosdrill.io.errors import InputError, check_seconds

ROOT = Path(__file__).resolve().parents[1]


def _fail(value: float) -> None:
    raise InputError("loop.duration_s", "a finite number > 0", value)


def test_input_error_pickles_with_its_field_and_range() -> None:
    e = pickle.loads(pickle.dumps(InputError("encoder.offset_angle", "in (0, resolution)", 2.0)))
    assert (e.field, e.allowed, e.got) == ("encoder.offset_angle", "in (0, resolution)", 2.0)
    assert str(e) == "encoder.offset_angle: must be in (0, resolution) (got 2.0)"


def test_input_error_from_a_worker_process_reaches_the_parent() -> None:
    with ProcessPoolExecutor(max_workers=1) as pool:
        with pytest.raises(InputError, match=r"loop\.duration_s: must be a finite number > 0 \(got -1\.0\)"):
            pool.submit(_fail, -1.0).result()


def test_check_seconds_takes_the_closed_or_half_open_range_and_nothing_else() -> None:
    assert check_seconds("2.5e-5", 1e-6, 5e-5, "f") == 2.5e-5  # a script's option, as text
    assert check_seconds(1e-6, 1e-6, 5e-5, "f") == 1e-6 and check_seconds(5e-5, 1e-6, 5e-5, "f") == 5e-5
    with pytest.raises(InputError, match=r"^f: must be a number of seconds in \(0, 5e-05\] \(got 0\.0\)$"):
        check_seconds(0.0, 0.0, 5e-5, "f", lo_open=True)
    for bad in (True, "fast", None, float("nan"), float("inf"), 5.0000001e-5, -1e-6, 9.99e-7):
        with pytest.raises(InputError, match=r"^f: must be a number of seconds in \[1e-06, 5e-05\]"):
            check_seconds(bad, 1e-6, 5e-5, "f")


@pytest.mark.parametrize(
    ("script", "argv", "option"),
    [
        ("calibration_cases.py", ["--physics-step-s", "0"], "--physics-step-s"),
        ("simulation_cases.py", ["--physics-step-s", "1e-4"], "--physics-step-s"),
        ("encoder_cases.py", ["--physics-step-s=-1e-6"], "--physics-step-s"),
        ("encoder_cases.py", ["--replay-step-s", "3e-6"], "--replay-step-s"),
        (
            "torque_ratio_bound.py",
            ["--family", "tuning", "--cases", "x", "--physics-step-s", "6e-5"],
            "--physics-step-s",
        ),
        ("friction_lead.py", ["--steps", "0"], "--steps"),
    ],
)
def test_a_bench_script_refuses_a_bad_step_in_one_line_with_status_2(
    tmp_path: Path, script: str, argv: list[str], option: str
) -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    res = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / script), *argv],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=env,
        timeout=120,
    )
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and option in lines[0] and "must be" in lines[0], res.stderr
    assert "Traceback" not in res.stderr and res.stdout == ""
    assert list(tmp_path.iterdir()) == []  # nothing written

"""calibrate refuses malformed input files with one line, exit 2, and no report."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.io import savemat

T = np.arange(2000) / 1000.0
GOOD = {"t": T, "qm": np.sin(T), "vir": np.cos(T), "gtau": np.array([35.15])}
BAD_MAT = {
    "short qm": ({**GOOD, "qm": np.sin(T[:5])}, "qm: must be as long as t"),
    "zero gain": ({**GOOD, "gtau": np.array([0.0])}, "gtau: must be one drive gain > 0"),
    "text signal": ({**GOOD, "vir": "volts"}, "vir: must be a numeric array"),
    "nan position": (
        {**GOOD, "qm": np.where(T > 1, np.nan, T)},
        "qm: must be a non-empty array of finite numbers",
    ),
    "no time": ({k: v for k, v in GOOD.items() if k != "t"}, "t: must be present"),
}


def _calibrate(tmp_path: Path, run: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rosdrill", "calibrate", str(run), "--report", str(tmp_path / "rep")],
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.mark.parametrize("case", sorted(BAD_MAT))
def test_a_malformed_emps_file_gets_one_line(tmp_path: Path, case: str) -> None:
    data, message = BAD_MAT[case]
    savemat(tmp_path / "x.mat", data)
    res = _calibrate(tmp_path, tmp_path / "x.mat")
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and f"x.mat: {message}" in lines[0], res.stderr
    assert not (tmp_path / "rep").exists()


def test_a_zero_torque_per_volt_is_refused_before_any_work(tmp_path: Path) -> None:
    rows = "\n".join(f"{i / 1000},0,0,0" for i in range(10))
    (tmp_path / "r.csv").write_text("time_s,command_V,encoder_counts,angle_ref_rad\n" + rows + "\n")
    side = {
        "format": "rosdrill-run/1",
        "counts_per_rev": 4000,
        "torque_per_volt_Nm_per_V": 0,
        "description": "",
    }
    (tmp_path / "r.json").write_text(json.dumps(side))
    res = _calibrate(tmp_path, tmp_path / "r.csv")
    assert res.returncode == 2
    assert res.stderr.startswith(
        "rosdrill: error: r.json: torque_per_volt_Nm_per_V: must be a finite number > 0"
    )


@pytest.mark.parametrize(("n", "q"), [(30, 2), (61, 10), (40_001, 10), (40_001, 4)])
def test_the_decimation_filter_with_its_initial_conditions_computed_once_equals_scipy(n: int, q: int) -> None:
    from scipy import signal

    from rosdrill.identify.signals import _decimation_sos, zero_phase_decimation_filter

    x = np.cumsum(np.random.default_rng(n + q).standard_normal(n))
    assert np.array_equal(zero_phase_decimation_filter(x, q), signal.sosfiltfilt(_decimation_sos(q), x))

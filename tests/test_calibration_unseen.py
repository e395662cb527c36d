"""Calibration on runs shaped like real benches (issue 12): rest phases, effects in part
of a run, honest report figures. The family-wide figures come from
``scripts/calibration_cases.py --family heldout`` (README); these are single cases."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from rosdrill.identify.benchsim import BenchCase, run_case
from rosdrill.identify.calibration import calibrate
from rosdrill.identify.report import _markdown, public_report

DELTA = 2 * math.pi / 4000

MULTISINE = {
    "kind": "multisine",
    "components": [[8e-3, 7.0], [2e-3, 37.0], [5e-4, 130.0], [2.5e-4, 310.0], [1.5e-4, 520.0]],
    "main": 4,
    "phases_rad": [0.0, 1.0, 2.0, 3.0, 4.0],
    "fade_s": 0.05,
}


def _calibrated(tmp_path: Path, case: BenchCase) -> dict:
    run_case(case).save(tmp_path / case.name)
    return public_report(calibrate(tmp_path / f"{case.name}.csv", simulate=False))


@pytest.mark.slow
def test_clean_step_and_hold_run_with_long_rests_adds_nothing(tmp_path: Path) -> None:
    """Rest phases (the holds) are left out of the regression: Coulomb sign(q') is not
    the friction of a drill at rest. Before, such runs came back with Stribeck, stiffness
    or cogging added."""
    levels = [0.0, 12, -6, 10, -12, 4, -9, 6, -3, 0.0]
    case = BenchCase(
        "steps",
        5,
        {"kind": "step-hold", "levels_rad": [x * DELTA for x in levels], "hold_s": 0.16, "ramp_s": 0.04},
        controller="pid",
        noise_rad=2e-6,
        offset_over_resolution=0.37,
        duration_s=1.6,
    )
    r = _calibrated(tmp_path, case)
    assert r["processing"]["rest_share"] > 0.3  # the holds are rest
    assert r["effects_added"] == []
    assert r["parameters"]["inertia_kg_m2"] == pytest.approx(case.inertia_kg_m2, rel=0.05)
    assert r["parameters"]["coulomb_Nm"] == pytest.approx(case.coulomb_Nm, rel=0.1)


@pytest.mark.slow
def test_a_bias_present_in_part_of_the_run_is_found_with_its_window(tmp_path: Path) -> None:
    case = BenchCase(
        "partial",
        6,
        MULTISINE,
        controller="pd-ff",
        hidden={"torque_bias": {"torque_bias": 2.5e-3}},
        windows_s={"torque_bias": (0.55, 1.35)},
        duration_s=2.0,
    )
    r = _calibrated(tmp_path, case)
    assert "torque_bias" in r["effects_added"]
    p = r["parameters"]
    assert p["torque_bias_start_s"] == pytest.approx(0.55, abs=0.03)
    assert p["torque_bias_end_s"] == pytest.approx(1.35, abs=0.03)
    assert p["torque_bias_Nm"] == pytest.approx(2.5e-3, rel=0.05)
    assert p["inertia_kg_m2"] == pytest.approx(case.inertia_kg_m2, rel=0.05)
    assert any(s["action"] == "gated" for s in r["steps"])
    md = _markdown(r)
    # every printed percentage is a measurement: none negative
    assert not re.search(r"-\d[\d.]*\s*%", md), md

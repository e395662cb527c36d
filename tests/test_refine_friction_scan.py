"""The output-error refinement's friction scan (`rosdrill.identify.refine`): a start
beside the IDIM fit where a loop hunting between encoder counts leaves the IDIM's
friction split wrong."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from rosdrill.identify import refine as R
from rosdrill.identify.benchsim import BenchCase, run_case
from rosdrill.identify.calibration import calibrate

ROOT = Path(__file__).resolve().parent.parent


def _vector(names: list[tuple[str, str]], values: list[float]) -> R._Vector:
    v = np.array(values)
    n = len(names)
    return R._Vector(names, np.abs(v), np.zeros(n), np.full(n, np.inf), np.ones(n))


def test_the_friction_scan_moves_only_the_friction_over_its_closed_form_grid() -> None:
    """Rows: the Coulomb level over `FRICTION_SCAN_SHARES` (log-spaced) of the IDIM
    friction at the run's rms speed (a sine's: A w / sqrt(2)), at each viscous share;
    every other entry is the IDIM fit's."""
    names = [
        ("plant", "inertia_kg_m2"),
        ("plant", "viscous_Nm_s_per_rad"),
        ("plant", "coulomb_Nm"),
        ("torque_bias", "torque_bias"),
    ]
    inertia, viscous, coulomb, bias = 2e-7, 3e-5, 1.5e-4, 4e-5
    vec = _vector(names, [inertia, viscous, coulomb, bias])
    dt, amp, w = 5e-5, 2e-3, 2 * math.pi * 40.0
    t = np.arange(0, 0.5, dt)
    rows = R._friction_starts(vec, amp * np.sin(w * t), dt)
    n = R.FRICTION_SCAN_POINTS
    assert rows.shape == (n * len(R.FRICTION_SCAN_VISCOUS), 4)
    theta = rows * vec.scale[None, :]
    assert np.all(theta[:, 0] == inertia) and np.all(theta[:, 3] == bias)
    level = coulomb + viscous * amp * w / math.sqrt(2)  # the rms speed of the sine
    shares = np.geomspace(*R.FRICTION_SCAN_SHARES, n)
    for i, share in enumerate(R.FRICTION_SCAN_VISCOUS):
        block = theta[i * n : (i + 1) * n]
        np.testing.assert_allclose(block[:, 1], share * viscous, rtol=1e-12)
        # np.gradient's central difference of the sine: within 1e-4 of the closed form
        np.testing.assert_allclose(block[:, 2], shares * level, rtol=1e-4)
    assert shares[1] / shares[0] == pytest.approx(1.02, abs=1e-3)  # 2 % apart


def test_the_friction_scan_leaves_a_structure_without_the_plant_friction_alone() -> None:
    """An asymmetric friction's lower level is not in the vector: no scan."""
    names = [("plant", "inertia_kg_m2"), ("plant", "viscous_Nm_s_per_rad")]
    vec = _vector(names, [2e-7, 3e-5])
    assert R._friction_starts(vec, np.linspace(0, 1e-3, 100), 5e-5).shape == (0, 2)
    no_friction = _vector([*names, ("plant", "coulomb_Nm")], [2e-7, 3e-5, 1e-4])
    no_friction.x0[1:] = 0.0
    assert R._friction_starts(no_friction, np.linspace(0, 1e-3, 100), 5e-5).shape == (0, 3)


def test_the_scan_is_fitted_from_where_it_screens_lower_or_its_coulomb_level_differs() -> None:
    """`_scan_fit_reason`: fitted again where the best start screens below the IDIM fit's
    end, or where that end's Coulomb level is more than `FRICTION_SCAN_COULOMB_TOLERANCE`
    (relative to the start's) away from the start's, whatever the costs' scale."""
    tol = R.FRICTION_SCAN_COULOMB_TOLERANCE
    assert 0 < tol < 0.1
    level = 2.5e-4
    assert R._scan_fit_reason(0.9, 1.0, level, level) == "screened below the IDIM fit's end"
    assert R._scan_fit_reason(1.1, 1.0, level, level) is None
    assert R._scan_fit_reason(1.1, 1.0, level, level * (1 + 0.9 * tol)) is None
    assert R._scan_fit_reason(1.1, 1.0, level, level * (1 - 0.9 * tol)) is None
    for factor in (1 + 1.1 * tol, 1 - 1.1 * tol, 1.16, 0.5):
        why = R._scan_fit_reason(1e3, 1e-3, level, level * factor)
        assert why is not None and "Coulomb level" in why and f"{100 * tol:g} %" in why


def test_a_dithering_step_hold_run_is_refined_to_its_friction(tmp_path: Path) -> None:
    """The thirty-ninth bench family's clean step-and-hold run under PD + feed-forward
    (seen when the scan was built): the loop hunts between encoder counts on 99 % of
    the samples, and the IDIM fit puts the dry friction into the viscous term. The
    refinement from the IDIM fit alone ends at 0.017 (rms of the scaled residual); from
    the scan's start at 0.0002, the truth's own level. Tolerances: the issue's 5 % on
    the inertia, 2 % on the Coulomb level (the notch the scan finds is a few percent
    wide), a held-out shooting error under 1 % (58 % with the IDIM values)."""
    frozen = json.loads((ROOT / "tests" / "families" / "heldout39.json").read_text())
    case = BenchCase.from_dict(next(c for c in frozen if c["name"] == "clean-0"))
    assert case.trajectory["kind"] == "step-hold" and case.controller == "pd-ff"
    run_case(case).save(tmp_path / "run")
    r = calibrate(tmp_path / "run.csv")
    assert r.effects_added == []
    ref = r.refinement
    assert ref is not None
    before = ref["before"]
    # the premise: the IDIM's friction split is far off (viscous many times the truth)
    assert before["plant.viscous_Nm_s_per_rad"] > 10 * case.viscous_Nm_s_per_rad
    scan = ref["friction_scan"]
    assert scan is not None and scan["taken"]
    assert scan["end_rms_from_scan"] < 0.1 * scan["end_rms_from_idim"]
    assert ref["kept"]
    p = r.parameters
    assert p["inertia_kg_m2"] == pytest.approx(case.inertia_kg_m2, rel=0.05)
    assert p["coulomb_Nm"] == pytest.approx(case.coulomb_Nm, rel=0.02)
    assert r.sim_error_after is not None and r.sim_error_after["position_error_pct"] < 1.0

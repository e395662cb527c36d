"""Dither on step-and-hold runs: the samples where a loop hunts between encoder counts
are left out of the IDIM, and the ramps left are cross-validated over whole segments."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from rosdrill.identify.benchsim import BenchCase, run_case
from rosdrill.identify.calibration import DITHER_FOLDS, GUARD, _segment_folds, calibrate
from rosdrill.identify.library import NOMINAL, library
from rosdrill.identify.problem import Problem
from rosdrill.identify.report import public_report
from rosdrill.identify.signals import MIN_KEPT_DITHER, REVERSAL_RATE_MAX, dither_marks, load_dataset

#: a clean step-and-hold run under PD + feed-forward (drawn like the bench families'):
#: between its ramps the loop hunts between two counts at 2-3 kHz
STEP_HOLD = {
    "name": "step-hold-pdff",
    "seed": 880011105,
    "trajectory": {
        "kind": "step-hold",
        "levels_rad": [
            0.0, 0.006314054910957987, -0.003811252783395955, 0.0056485366045804595,
            0.007238963485470351, 0.008644673517645833, 0.009367144405965663, 0.004682783608442204,
            0.0026619174984854714, -0.004000876266905136, 0.009898707118077136, 0.007435031548217225,
            -0.0028179913139732317, 0.01148412739940159, 0.003701220952628941, 0.00731770908569849,
        ],
        "hold_s": 0.12945106155179303,
        "ramp_s": 0.004979580045871826,
    },
    "inertia_kg_m2": 1.0690754151852507e-07,
    "torque_per_volt_Nm_per_V": 0.001,
    "coulomb_Nm": 0.00013519843470402148,
    "viscous_Nm_s_per_rad": 2.429884100679115e-06,
    "controller": "pd-ff",
    "noise_rad": 5.742915937078874e-07,
    "offset_over_resolution": 0.9405601996084945,
}  # fmt: skip


def test_dither_marks_an_oscillation_above_the_reversal_rate_and_not_a_750_hz_line() -> None:
    """Reversals per sample of a sine of frequency f sampled at fs: 2 f / fs (closed form):
    2.5 kHz at 20 kHz reverses 0.25 times per sample, 750 Hz 0.075."""
    fs = 20_000.0
    t = np.arange(40_000) / fs
    for f, marked in ((2500.0, True), (750.0, False), (500.0, False)):
        assert (2 * f / fs > REVERSAL_RATE_MAX) is marked
        inner = dither_marks(np.cos(2 * math.pi * f * t + 0.3), 20)[100:-100]
        assert (inner.mean() > 0.99) if marked else (inner.max() == 0.0), (f, inner.mean())


def test_segment_folds_deal_whole_segments_in_turn() -> None:
    starts = [10, 200, 400, 600, 800, 1000, 1200]
    kept = np.concatenate([np.arange(s, s + 9) for s in starts])
    folds = _segment_folds(kept)
    assert folds is not None
    for k, s in enumerate(starts):
        seg = (kept >= s) & (kept < s + 9)
        assert np.all(folds[seg] == k % DITHER_FOLDS)
    # a gap of 2 GUARD samples or fewer does not split a segment
    joined = np.concatenate([np.arange(0, 30), np.arange(30 + 2 * GUARD, 60)])
    assert _segment_folds(joined) is None  # one segment: fewer than DITHER_FOLDS
    # enough segments, too few samples
    sparse = np.arange(MIN_KEPT_DITHER) * 10
    assert _segment_folds(sparse) is not None
    assert _segment_folds(sparse[:-1]) is None


def test_cross_validated_held_out_error_is_the_leave_one_fold_out_residual(tmp_path: Path) -> None:
    """`Problem.solve` with folds against an independent loop of least-squares fits."""
    from rosdrill.identify.signals import Processed

    rec = run_case(BenchCase.from_dict(STEP_HOLD))
    rec.save(tmp_path / "run")
    p = Processed(load_dataset(tmp_path / "run.csv"))
    n = len(p.dec(p.sig.t))
    kept = np.arange(50, n - 50, 3)
    folds = np.arange(len(kept)) % 4
    lib = library()
    effects = [lib[k] for k in NOMINAL]
    fit = Problem(p, p, kept, kept, None, folds=folds).solve(effects, {})
    cols = {}
    for e in effects:
        cols.update(p.effect_columns(e, None))
    x = np.column_stack(list(cols.values()))[kept]
    y = p.torque([])[kept]
    r = np.empty(len(kept))
    for f in range(4):
        m = folds == f
        c = np.linalg.lstsq(x[~m], y[~m], rcond=None)[0]
        r[m] = y[m] - x[m] @ c
    assert fit.error_held == pytest.approx(100 * np.linalg.norm(r) / np.linalg.norm(y), rel=1e-9)
    c_all = np.linalg.lstsq(x, y, rcond=None)[0]
    assert fit.error_est == pytest.approx(100 * np.linalg.norm(y - x @ c_all) / np.linalg.norm(y), rel=1e-9)


@pytest.mark.slow
def test_a_clean_step_and_hold_run_is_fitted_on_its_ramps_not_its_dither(tmp_path: Path) -> None:
    """Before the dither rule this run's nominal fit put the Coulomb level at 1.50x the
    plant's, the inertia 6.7 % low, with a held-out torque error of 14.4 %; with the
    plant's own friction impulses in the friction column the error is 0.36 %
    (`python scripts/friction_impulses.py`): the friction column, not the plant."""
    case = BenchCase.from_dict(STEP_HOLD)
    run_case(case).save(tmp_path / "run")
    rep = public_report(calibrate(tmp_path / "run.csv", simulate=False))
    assert "dither" in rep["processing"]["excluded"]
    assert "folds" in rep["held_out"]
    assert rep["effects_added"] == []
    par = rep["parameters"]
    assert par["inertia_kg_m2"] == pytest.approx(case.inertia_kg_m2, rel=0.02)
    assert par["coulomb_Nm"] == pytest.approx(case.coulomb_Nm, rel=0.03)
    assert rep["error_after"] < 5.0

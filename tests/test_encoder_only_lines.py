"""Encoder-only calibration (issue 14): lines the IDIM located, windowed candidates, a
bias fitted afresh over its look-alike's window, and a run that rests too long for the
IDIM's hold-out. Split from `test_encoder_only_afresh.py` (see there)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from rosdrill.identify.benchsim import BenchCase, run_case
from rosdrill.identify.edge_fit import EdgeFit, EdgeModel, fit_edges
from rosdrill.identify.families import load_family
from rosdrill.identify.signals import load_dataset
from tests.test_encoder_only import (
    DELTA,
    _blind_run,
    _problem,
    _shares_start,
)

#: every test here calibrates a seen encoder-family run in part (the `long` tier)
pytestmark = pytest.mark.long


def test_a_line_the_idim_located_but_did_not_add_is_fitted_at_the_edges_where_the_screen_misses_it(
    tmp_path: Path,
) -> None:
    """A multisine run under the PID with a torque line of its own (the ninth encoder
    family's `periodic_disturbance-0`, seen): the IDIM on the edge reconstruction locates
    the line's frequency but does not add it (short of its line margin), and the edge
    screen at the nominal fit, which the line drives counts off, predicts too small a
    drop to fit it. The line is kept (`CalibrationResult.located`), its IDIM trial passes
    the IDIM's own margin (`_line_supported`), and fitted at the edges afresh from the
    IDIM's plant it reaches the true disturbance and plant."""
    from rosdrill.identify.calibration import Calibrator
    from rosdrill.identify.encoder_calibration import (
        SCREEN_FLOOR,
        _fresh_fits,
        _line_blocks,
        _line_supported,
        _screen_defaults,
        _start_model,
        screen,
    )

    case = next(c for c in load_family("encoder_heldout9") if c.name == "periodic_disturbance-0")
    truth = case.hidden["periodic_disturbance"]
    path = _blind_run(case, tmp_path, "d")
    prob, ds = _problem(path)
    idim = Calibrator().fit(load_dataset(path)).result_
    assert "periodic_disturbance" not in idim.effects_added
    lines = _line_blocks(idim)
    assert lines["periodic_disturbance"]["disturbance_frequency"] == pytest.approx(
        truth["disturbance_frequency"], abs=0.05
    )  # the spectrum's bin is 0.5 Hz
    assert _line_supported(idim, "periodic_disturbance")
    start, _ = _start_model(idim, ds, DELTA)
    nominal = fit_edges(prob, start)
    assert nominal.rms_held_out_counts > 1.0
    defaults = _screen_defaults(ds, nominal.model, lines)
    predicted = screen(prob, nominal.model, {"periodic_disturbance": defaults["periodic_disturbance"]}, DELTA)
    assert predicted["periodic_disturbance"].drop < SCREEN_FLOOR
    fit = _fresh_fits(prob, start, ds, lines, ["periodic_disturbance"], DELTA, set())["periodic_disturbance"]
    assert fit.rms_held_out_counts < 0.1
    assert fit.model.effects["periodic_disturbance"]["disturbance"] == pytest.approx(
        truth["disturbance"], rel=0.01
    )
    assert fit.model.overrides["inertia_kg_m2"] == pytest.approx(case.inertia_kg_m2, rel=0.01)


def test_a_line_fitted_afresh_starts_from_a_grid_of_amplitudes_and_phases(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A chirp run under the PID with a torque line between 0.70 and 1.33 s (the sixteenth
    encoder family's `periodic_disturbance-1`, seen), from the start and the line the
    IDIM gave there (its values when written): the line within 0.2 Hz, at an eighth of
    its amplitude and a phase 1 rad off. Fitted afresh over the line's window from the
    IDIM's block alone (no grid: `LINE_SHARES` empty), the fit does not climb out and
    ends over 0.5 counts off (0.62 when written); from the grid's best as well
    (`_amplitude_grid`), it ends under 0.3 counts off (0.19), the amplitude within 15 % of
    the truth (4 %), at the IDIM's frequency."""
    from rosdrill.identify import encoder_calibration as ec

    case = {c.name: c for c in load_family("encoder_heldout16")}["periodic_disturbance-1"]
    truth = case.hidden["periodic_disturbance"]
    prob, ds = _problem(_blind_run(case, tmp_path, "line"))
    lines = {
        "periodic_disturbance": {
            "disturbance": 0.0002646826339649913,
            "disturbance_frequency": 270.16395561091605,
            "disturbance_phase": -2.3840814642219534,
        }
    }
    start = _shares_start(case, 1.0025134614807154, 0.0, 1.1379448421493634)
    spans = {"periodic_disturbance": case.windows_s["periodic_disturbance"]}

    def fitted() -> EdgeFit:
        return ec._fresh_fits(prob, start, ds, lines, ["periodic_disturbance"], DELTA, set(), spans=spans)[  # type: ignore[arg-type]
            "periodic_disturbance"
        ]

    grid = fitted()
    monkeypatch.setattr(ec, "LINE_SHARES", ())
    alone = fitted()
    assert alone.rms_held_out_counts > 0.5
    assert grid.rms_held_out_counts < 0.3
    got = grid.model.effects["periodic_disturbance"]
    assert got["disturbance"] == pytest.approx(truth["disturbance"], rel=0.15)
    assert got["disturbance_frequency"] == lines["periodic_disturbance"]["disturbance_frequency"]


def _idim_start(inertia_kg_m2: float, viscous: float, coulomb_Nm: float, case: BenchCase) -> EdgeModel:
    """The start plant the IDIM gave (its values when written), a = Delta / 2."""
    return EdgeModel(
        {
            "inertia_kg_m2": inertia_kg_m2,
            "viscous_Nm_s_per_rad": viscous,
            "coulomb_Nm": coulomb_Nm,
            "torque_per_volt_Nm_per_V": case.torque_per_volt_Nm_per_V,
        },
        {},
        0.5 * DELTA,
    )


def test_a_bias_is_fitted_afresh_over_its_look_alikes_window_from_a_grid_of_both_signs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A ramped sine under the chattering PID with a torque bias of -0.95 times the
    friction in 0.36-1.20 s (the eighteenth encoder family's `torque_bias-1`, seen), from
    the start and the proposal the IDIM gave there (its values when written): an
    asymmetric friction in 0.37-1.19 s. The bias, the asymmetry's look-alike in level
    (`LEVEL_LOOKALIKES`), is started over that window too (`_window_starts`). Fitted
    afresh from its default start (a tenth of the friction, positive) it ends over a
    count off (1.74 when written; 1.47 nominal); from the best of its grid of both signs
    as well (`AMPLITUDE_GRID`), within 0.01 counts (0.0028), the bias and the inertia
    within 1 % of the truth."""
    from rosdrill.identify import encoder_calibration as ec

    case = {c.name: c for c in load_family("encoder_heldout18")}["torque_bias-1"]
    truth = case.hidden["torque_bias"]["torque_bias"]
    prob, ds = _problem(_blind_run(case, tmp_path, "bias"))
    start = _idim_start(2.0967954415687386e-07, 6.868338446512138e-06, 0.00022907253298788354, case)
    window = (0.3687866682086679, 1.1919964069613684)
    proposals = {
        "asymmetric_friction": {
            "coulomb_extra_pos": 0.0,
            "coulomb_extra_neg": 0.001350584148716887,
            "viscous_extra_pos": 0.00013059915213660978,
            "start_s": window[0],
            "end_s": window[1],
        }
    }
    windows = ec._window_starts(proposals, {}, ["torque_bias", "asymmetric_friction"])
    assert windows == {"torque_bias": [window], "asymmetric_friction": [window]}

    def fitted() -> EdgeFit:
        return ec._fresh_fits(prob, start, ds, proposals, ["torque_bias"], DELTA, set(), windows=windows)[  # type: ignore[arg-type]
            "torque_bias"
        ]

    grid = fitted()
    monkeypatch.delitem(ec.AMPLITUDE_GRID, "torque_bias")
    alone = fitted()
    assert alone.rms_held_out_counts > 1.0
    assert grid.rms_held_out_counts < 0.01
    got = grid.model.effects["torque_bias"]
    assert got["torque_bias"] == pytest.approx(truth, rel=0.01)
    assert (got["start_s"], got["end_s"]) == window
    assert grid.model.overrides["inertia_kg_m2"] == pytest.approx(case.inertia_kg_m2, rel=0.01)


def test_a_windowed_candidate_fitted_afresh_has_its_window_placed_again(tmp_path: Path) -> None:
    """A step-and-hold run under the chattering PID with a stiffness in 0.50-1.33 s (the
    eighteenth encoder family's `torsional_stiffness-1`, seen), from the start the IDIM
    gave there (its values when written). Fitted afresh over the span the screen at the
    nominal fit gave it (0.35-1.69 s), the stiffness ends over half a count off on the
    held-out windows (0.78 when written). With its window placed again on the
    estimation windows and refitted (`_span_refined`), it ends within 0.02 counts
    (0.0068), the stiffness within 1 % of the truth (0.08 %), the window's ends within a
    quarter of a second of the truth's (0.65-1.35 s)."""
    from rosdrill.identify import encoder_calibration as ec

    case = {c.name: c for c in load_family("encoder_heldout18")}["torsional_stiffness-1"]
    truth = case.hidden["torsional_stiffness"]["stiffness"]
    prob, ds = _problem(_blind_run(case, tmp_path, "stiff"))
    start = _idim_start(5.900509622653477e-08, 0.00014370468711769912, 0.0001863315327677551, case)
    spans = {"torsional_stiffness": (0.348625, 1.688625)}
    fit = ec._fresh_fits(prob, start, ds, {}, ["torsional_stiffness"], DELTA, set(), spans=spans)[  # type: ignore[arg-type]
        "torsional_stiffness"
    ]
    assert fit.rms_held_out_counts > 0.5
    placed = ec._span_refined(prob, fit, "torsional_stiffness", set())
    assert placed.rms_held_out_counts < 0.02
    got = placed.model.effects["torsional_stiffness"]
    assert got["stiffness"] == pytest.approx(truth, rel=0.01)
    lo, hi = case.windows_s["torsional_stiffness"]
    assert abs(got["start_s"] - lo) < 0.25 and abs(got["end_s"] - hi) < 0.25


def test_an_encoder_only_run_that_rests_too_long_for_the_idims_hold_out_is_calibrated(tmp_path: Path) -> None:
    """Step-and-hold that rests most of the time: the interleaved blocks in time leave
    fewer than `MIN_MOVING_SAMPLES` moving samples a side, so the IDIM holds out over
    the moving samples (`moving_holdout`); where even those are too few (here at a
    hold-out of 15 %) it refuses the run (`TooLittleMotion`). On an encoder-only run the
    IDIM only starts the edge fit, which holds out windows of its own, so the run is then
    calibrated from an IDIM with `ENCODER_START_MIN_MOVING_SAMPLES` and the report says
    so; the plant within the clean tolerances of issue 14. A run with a reference angle
    gets no such leave: it is refused as before."""
    import numpy as np

    from rosdrill.identify.calibration import (
        ENCODER_START_MIN_MOVING_SAMPLES,
        MIN_MOVING_SAMPLES,
        Calibrator,
        TooLittleMotion,
        calibrate,
        holdout_blocks,
    )
    from rosdrill.identify.signals import Processed

    # the twentieth encoder family's clean-3 (8 steps, each held 0.25 s; 44 moving samples
    # held out by the blocks in time): refused outright before 1e6e136
    case = next(c for c in load_family("encoder_heldout20") if c.name == "clean-3")
    path = _blind_run(case, tmp_path, "rest")
    ds = load_dataset(path)
    rest = Processed(ds).rest_mask()
    held, guard = holdout_blocks(len(rest), 0.3)
    assert np.count_nonzero(held & ~guard & ~rest) < MIN_MOVING_SAMPLES
    calibrator = Calibrator()
    calibrator._problem(ds, None)
    assert calibrator.split_["holdout_over"] == "moving samples"
    assert calibrator.split_["held_samples"] >= MIN_MOVING_SAMPLES
    with pytest.raises(TooLittleMotion, match="not at rest each side"):
        Calibrator(holdout_fraction=0.15).fit(ds)
    r = calibrate(path, simulate=False, holdout_fraction=0.15)
    assert ENCODER_START_MIN_MOVING_SAMPLES <= r.processing["held_samples"] < MIN_MOVING_SAMPLES
    assert any("moves too little for the IDIM's hold-out" in n for n in r.encoder_only["notes"])
    p = r.parameters
    assert p["inertia_kg_m2"] == pytest.approx(case.inertia_kg_m2, rel=0.05)
    assert p["coulomb_Nm"] == pytest.approx(case.coulomb_Nm, rel=0.10)
    assert abs(p["offset_angle_rad"] - case.offset_over_resolution * DELTA) < 0.02 * DELTA
    # the same run with a reference angle moves enough for the IDIM's 30 %; held out at
    # 1 % it does not, and is refused whatever its edges
    run_case(replace(case, sensor="bench")).save(tmp_path / "bench")
    with pytest.raises(TooLittleMotion, match="hold out 1 %"):
        calibrate(tmp_path / "bench.csv", holdout_fraction=0.01, simulate=False)

"""Encoder-only calibration (issue 14), the heavier half: candidates fitted afresh from
the start plant, the screens at the start (linear and by simulation on a grid), and the
nominal fit fitted again where it ends counts off. Split from `test_encoder_only.py` so
that pytest-xdist's `--dist loadfile` can run the two halves on different workers."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from rosdrill.identify.benchsim import BenchCase, run_case
from rosdrill.identify.edge_fit import EdgeFit, EdgeModel, fit_edges
from rosdrill.identify.families import load_family
from rosdrill.identify.signals import load_dataset
from tests.test_encoder_only import (
    DELTA,
    _assert_the_plant,
    _blind_run,
    _case,
    _problem,
    _shares_start,
    _truth_model,
)


def test_a_candidate_fitted_afresh_from_the_start_plant_finds_a_stiffness_the_nominal_fit_lost(
    tmp_path: Path,
) -> None:
    """A step-and-hold run under the PID with a stiff torsional spring (the eighth encoder
    family's `torsional_stiffness-0`, seen): the nominal edge fit from the IDIM's plant
    ends far off (the held-out rms near a count), and the stiffness the IDIM proposes,
    fitted from there in a candidate's few evaluations, does not recover; fitted as the
    nominal was, from the IDIM's plant (`_fresh_fits`), it reaches the true plant and
    stiffness."""
    from rosdrill.identify.calibration import Calibrator
    from rosdrill.identify.encoder_calibration import (
        _candidate_fit,
        _fresh_fits,
        _proposal_blocks,
        _start_model,
        _with_effect,
    )

    case = next(c for c in load_family("encoder_heldout8") if c.name == "torsional_stiffness-0")
    path = _blind_run(case, tmp_path, "k")
    prob, ds = _problem(path)
    idim = Calibrator().fit(load_dataset(path)).result_
    proposals = _proposal_blocks(idim)
    assert "torsional_stiffness" in proposals
    start, _ = _start_model(idim, ds, DELTA)
    nominal = fit_edges(prob, start)
    assert nominal.rms_held_out_counts > 0.5
    from_nominal = _candidate_fit(
        prob,
        _with_effect(nominal.model, "torsional_stiffness", proposals["torsional_stiffness"], DELTA),
        set(),
    )
    assert from_nominal.rms_held_out_counts > 0.5
    fresh = _fresh_fits(prob, start, ds, proposals, ["torsional_stiffness"], DELTA, set())
    fit = fresh["torsional_stiffness"]
    assert fit.rms_held_out_counts < 0.01
    assert fit.model.overrides["inertia_kg_m2"] == pytest.approx(case.inertia_kg_m2, rel=0.01)
    k = case.hidden["torsional_stiffness"]["stiffness"]
    assert fit.model.effects["torsional_stiffness"]["stiffness"] == pytest.approx(k, rel=0.01)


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


def test_the_screen_scans_a_clips_level_where_the_default_level_is_far_off(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A clip at 45 % of the peak command the loop asks for, screened at the true plant
    from the default level (80 % of the peak command): a clip's effect is not linear in
    its level, and the level scan (`CLIP_LEVELS`) screens it at the level nearest the
    truth, with a larger predicted drop than the default alone gives (the scan left out:
    0.43 against 0.15 when written)."""
    from rosdrill.identify import encoder_calibration as ec

    case = replace(_case(0.6), hidden={"command_saturation": {}}, saturation_share=0.45)
    path = _blind_run(case, tmp_path, "clip")
    prob, ds = _problem(path)
    peak = float(np.max(np.abs(ds.command_V)))  # type: ignore[attr-defined]
    level = run_case(case).metadata["hidden"]["command_saturation"]["saturation"]
    default = {"command_saturation": {"saturation": 0.8 * peak}}
    got = ec.screen(prob, _truth_model(case), default, DELTA)["command_saturation"]
    assert got.block is not None
    nearest = min(ec.CLIP_LEVELS, key=lambda s: abs(s * peak - level))
    assert got.block["saturation"] == pytest.approx(nearest * peak, rel=1e-12)
    monkeypatch.setattr(ec, "CLIP_LEVELS", ())
    alone = ec.screen(prob, _truth_model(case), default, DELTA)["command_saturation"]
    assert alone.block is None
    assert got.drop > alone.drop + 0.2, (got.drop, alone.drop)


def _step_hold_start(case: BenchCase, inertia_share: float, viscous_share: float) -> EdgeModel:
    """The start the IDIM on a step-and-hold run's reconstruction gives: the inertia and
    viscous friction as the given shares of the truth, no Coulomb friction, a = Delta / 2."""
    return _shares_start(case, inertia_share, viscous_share, 0.0)


def test_a_nominal_fit_that_ends_counts_off_is_fitted_again_from_the_friction_it_found(
    tmp_path: Path,
) -> None:
    """A clean step-and-hold run of the eleventh encoder family (seen), from the start the
    IDIM on its reconstruction gave there (inertia 0.61 times the truth, viscous friction
    30 times, no Coulomb friction): the first fit ends counts off; fitted again from the
    start's inertia with the friction it found, the plant is the truth. The first fit's
    end is sensitive to its start: from 0.608 and 29.8 times the truth it ends at 0.005
    counts, which is why the start is given to 16 digits."""
    from rosdrill.identify.encoder_calibration import _nominal_fit

    case = {c.name: c for c in load_family("encoder_heldout11")}["clean-2"]
    prob, _ = _problem(_blind_run(case, tmp_path, "sh"))
    start = _step_hold_start(case, 0.6079293361176544, 29.768424709578756)
    fit, restarted = _nominal_fit(prob, start, set())
    assert restarted  # the first fit ended above RESTART_COUNTS (0.43 counts when written)
    _assert_the_plant(fit, case, offset_counts=0.02, rms_counts=0.005)


def test_a_nominal_fit_off_from_both_starts_is_fitted_from_a_tenth_of_the_viscous_friction(
    tmp_path: Path,
) -> None:
    """A clean step-and-hold run of the twelfth encoder family (seen), from the start the
    IDIM on its reconstruction gave there (inertia 0.43 times the truth, viscous friction
    28 times, no Coulomb friction): the first fit ends counts off, and so does the fit
    from the friction it found (1.7-1.9 counts when written); from a tenth of the start's
    viscous friction (`RESTART_VISCOUS_SHARE`), the plant is the truth."""
    from rosdrill.identify.encoder_calibration import _nominal_fit

    case = {c.name: c for c in load_family("encoder_heldout12")}["clean-5"]
    prob, _ = _problem(_blind_run(case, tmp_path, "sh"))
    start = _step_hold_start(case, 0.4339077323323348, 28.29613737676994)
    first = fit_edges(prob, start)
    assert first.rms_held_out_counts > 0.5
    fit, restarted = _nominal_fit(prob, start, set())
    assert restarted
    _assert_the_plant(fit, case, offset_counts=0.02, rms_counts=0.005)


def test_an_effect_fitted_afresh_starts_from_the_reconstructions_window_states(tmp_path: Path) -> None:
    """A step-and-hold run with a torsional stiffness (the thirteenth encoder family's
    `torsional_stiffness-0`, seen), from the start the IDIM on its reconstruction gave
    there: a nominal plant that made up for the stiffness (inertia 5 % of the truth,
    viscous friction 48 times, Coulomb friction 2.5 %), with the stiffness it proposed.
    The nominal fit ends counts off. The stiffness fitted afresh (`_fresh_fits`: the
    windows' initial states the reconstruction gives) reaches the truth, the stiffness
    within 1 % and the plant within `_assert_the_plant`'s tolerances.

    Where the same fit starts from the window states the nominal fit ended with, where it
    ends turns on rounding: 0.40 counts off from the calibration's three-start nominal
    fit when written, over 0.2 from this nominal fit on the CPUs the suite ran on before
    2026-12-21 (asserted until then), and 0.0004 on an AMD EPYC of CPU family 26. So that contrast is not
    asserted: what the fresh fits do is."""
    from rosdrill.identify import encoder_calibration as ec

    case = {c.name: c for c in load_family("encoder_heldout13")}["torsional_stiffness-0"]
    prob, ds = _problem(_blind_run(case, tmp_path, "k"))
    start = _shares_start(case, 0.051659973481359554, 47.74960409824637, 0.024721647464059214)
    proposal = {"torsional_stiffness": {"stiffness": 0.04969764256283829, "neutral": 0.0009148579597246448}}
    nominal = fit_edges(prob, start)
    assert nominal.rms_held_out_counts > 0.5
    fit = ec._fresh_fits(prob, start, ds, proposal, ["torsional_stiffness"], DELTA, set())[
        "torsional_stiffness"
    ]  # type: ignore[arg-type]
    k_true = case.hidden["torsional_stiffness"]["stiffness"]
    assert fit.model.effects["torsional_stiffness"]["stiffness"] == pytest.approx(k_true, rel=0.01)
    _assert_the_plant(fit, case, offset_counts=0.02, rms_counts=0.005)


def test_the_screen_scans_a_stribeck_velocity_where_the_default_scale_is_off(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A ramped 500 Hz sine with a Stribeck excess (the fifteenth encoder family's
    `stribeck_friction-0`, seen), fitted without it from the plant its nominal fit ended
    at there: the Coulomb friction 1.65 times the truth and the viscous friction 2.5 % of
    it, which span most of the excess. At its default velocity scale (a tenth of the
    run's rms speed) the Stribeck screens below the floor (0.012 when written); the
    velocity scan (`STRIBECK_SPEED_FACTORS`) screens it above (0.35 at three times the
    default), and a candidate fit from the scanned block passes the add rule (0.126 to
    0.079 counts when written, before the round's polish)."""
    from rosdrill.identify import encoder_calibration as ec

    case = {c.name: c for c in load_family("encoder_heldout15")}["stribeck_friction-0"]
    prob, ds = _problem(_blind_run(case, tmp_path, "s"))
    nominal = fit_edges(
        prob, _shares_start(case, 1.012528009090393, 0.025460714024219303, 1.6506474450700952)
    )
    assert nominal.rms_held_out_counts > 0.1
    default = {"stribeck_friction": ec._screen_defaults(ds, nominal.model, {})["stribeck_friction"]}  # type: ignore[arg-type]
    got = ec.screen(prob, nominal.model, default, DELTA)["stribeck_friction"]
    assert got.block is not None and got.drop > ec.SCREEN_FLOOR + 0.1, got
    v0 = default["stribeck_friction"]["stribeck_velocity"]
    assert any(got.block["stribeck_velocity"] == pytest.approx(f * v0) for f in ec.STRIBECK_SPEED_FACTORS)
    with monkeypatch.context() as m:
        m.setattr(ec, "STRIBECK_SPEED_FACTORS", ())
        alone = ec.screen(prob, nominal.model, default, DELTA)["stribeck_friction"]
    assert alone.block is None and alone.drop < ec.SCREEN_FLOOR, alone
    # the screen is what changed: fitted from the scanned block, the candidate passes the
    # add rule (as it does from the default block, which the screen alone left unfitted)
    ec._restore(prob, nominal.states)
    fit = ec._candidate_fit(
        prob, ec._with_effect(nominal.model, "stribeck_friction", got.block, DELTA), set()
    )
    assert ec._enters(nominal.rms_held_out_counts, fit.rms_held_out_counts), fit.rms_held_out_counts


def test_the_screen_at_the_start_places_an_asymmetric_friction_the_nominal_fit_made_up_for(
    tmp_path: Path,
) -> None:
    """A multisine run with an asymmetric friction between 0.78 and 1.41 s (the fifteenth
    encoder family's `asymmetric_friction-1`, seen; its viscous excess 15 times the
    viscous friction). From the start the IDIM gave there (viscous friction 6.6 times the
    truth) the nominal fit ends counts off (4.76 when written, the inertia 47 % high).
    The screen at the start (`_start_screen_picks`) ranks the asymmetry first, over a
    span within 0.1 s of the truth's ends; fitted afresh over that span from its default
    block it reaches the truth (both excesses within 5 %, the held-out rms under 0.05
    counts). The edge fit moves no effect parameter that starts at 0: from a viscous
    excess of 0 (the default before) the fit keeps it at 0 and ends over 0.5 counts off."""
    from rosdrill.identify import encoder_calibration as ec

    case = {c.name: c for c in load_family("encoder_heldout15")}["asymmetric_friction-1"]
    prob, ds = _problem(_blind_run(case, tmp_path, "asym"))
    start = _shares_start(case, 1.014043542605583, 6.64237861993746, 1.0467629424599953)
    picks, _, spans = ec._start_screen_picks(prob, start, ds, {}, list(ec._NEUTRAL), DELTA, [])  # type: ignore[arg-type]
    assert picks[0] == "asymmetric_friction", picks
    span = spans["asymmetric_friction"]
    assert np.allclose(span, case.windows_s["asymmetric_friction"], atol=0.1), span
    fits = ec._fresh_fits(prob, start, ds, {}, ["asymmetric_friction"], DELTA, set(), spans=spans)  # type: ignore[arg-type]
    got = fits["asymmetric_friction"].model.effects["asymmetric_friction"]
    truth = case.hidden["asymmetric_friction"]
    assert got["viscous_extra_pos"] == pytest.approx(truth["viscous_extra_pos"], rel=0.05)
    assert got["coulomb_extra_pos"] == pytest.approx(truth["coulomb_extra_pos"], rel=0.05)
    assert fits["asymmetric_friction"].rms_held_out_counts < 0.05
    block = {**ec._screen_defaults(ds, start, {})["asymmetric_friction"], "viscous_extra_pos": 0.0}  # type: ignore[arg-type]
    block.update(zip(ec.SPAN_KEYS, span, strict=True))
    ec._restore(prob, {})
    zero = fit_edges(prob, ec._with_effect(start, "asymmetric_friction", block, DELTA))
    assert zero.model.effects["asymmetric_friction"]["viscous_extra_pos"] == 0.0
    assert zero.rms_held_out_counts > 0.5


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
    """Step-and-hold that rests most of the time: the IDIM refuses it for its own
    hold-out (`TooLittleMotion`, fewer than `MIN_MOVING_SAMPLES` moving samples a side).
    On an encoder-only run the IDIM only starts the edge fit, which holds out windows of
    its own, so the run is calibrated from an IDIM with `ENCODER_START_MIN_MOVING_SAMPLES`
    and the report says so; the plant within the clean tolerances of issue 14. A run
    with a reference angle gets no such leave: it is refused as before."""
    from rosdrill.identify.calibration import (
        ENCODER_START_MIN_MOVING_SAMPLES,
        MIN_MOVING_SAMPLES,
        Calibrator,
        TooLittleMotion,
        calibrate,
    )

    # the twentieth encoder family's clean-3 (8 steps, each held 0.25 s; 44 moving samples
    # held out): refused outright before
    case = next(c for c in load_family("encoder_heldout20") if c.name == "clean-3")
    path = _blind_run(case, tmp_path, "rest")
    with pytest.raises(TooLittleMotion, match="not at rest each side"):
        Calibrator().fit(load_dataset(path))
    r = calibrate(path, simulate=False)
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


def test_the_best_span_is_the_contiguous_run_of_at_least_two_windows_with_most_gain() -> None:
    """`_best_span` against an exhaustive search: the most summed gain over contiguous
    windows, at least `SPAN_MIN_IN` (2) of them; a lone window's gain does not count."""
    from rosdrill.identify import encoder_calibration as ec

    assert ec._best_span(np.array([-1.0, 2.0, 3.0, -10.0, 4.0])) == (5.0, 1, 2)
    assert ec._best_span(np.array([1.0, 1.0, 1.0])) == (3.0, 0, 2)
    rng = np.random.default_rng(20270117)
    for _ in range(50):
        g = rng.normal(size=int(rng.integers(2, 12)))
        want = max((float(np.sum(g[i : j + 1])), i, j) for i in range(len(g)) for j in range(i + 1, len(g)))
        got = ec._best_span(g)
        assert got[0] == pytest.approx(want[0]) and got[1:] == want[1:], (g, got, want)


def test_the_grid_screen_at_the_start_places_a_bias_the_linear_screen_there_does_not_rank_first(
    tmp_path: Path,
) -> None:
    """A chirp under PD + feed-forward with a torque bias of -1.7 times the friction in
    0.88-1.84 s (the twenty-fourth encoder family's `torque_bias-1`, seen), from the
    start plant the IDIM gave there and the nominal fit it ended with (their values when
    written: the inertia at 0.16 times the truth, the Coulomb friction at 47 times). At
    the start, the linear screen does not rank the bias among its first `START_SCREEN`.
    The grid screen (each candidate's blocks simulated and costed window by window,
    `_grid_screen_picks`) ranks it first, with the sign of the truth and within a factor
    of two of its size, over a span whose ends are within the estimation windows'
    spacing of the truth's; fitted afresh from there, the bias ends within 0.01 counts
    on the held-out windows (0.0027 when written), the bias and the inertia within 1 %
    of the truth. The window costs sum to the mean cost `_least_cost` gives."""
    from rosdrill.identify import encoder_calibration as ec

    case = {c.name: c for c in load_family("encoder_heldout24")}["torque_bias-1"]
    truth = case.hidden["torque_bias"]["torque_bias"]
    lo, hi = case.windows_s["torque_bias"]
    prob, ds = _problem(_blind_run(case, tmp_path, "bias"))
    start = _idim_start(1.8663124514740302e-07, 0.0, 0.00019117731148763118, case)
    fitted = _idim_start(3.0673012683671066e-08, 1.2448096192618148e-07, 0.004816203175355157, case)
    pool = [
        "torque_bias",
        "torsional_stiffness",
        "stribeck_friction",
        "asymmetric_friction",
        "input_delay",
        "motor_inductance",
        "command_saturation",
    ]
    defaults = ec._screen_defaults(ds, start, {})  # type: ignore[arg-type]
    prob.states.clear()
    linear = ec.screen(prob, start, {n: defaults[n] for n in pool}, DELTA)
    assert "torque_bias" not in sorted(linear, key=lambda n: -linear[n].drop)[: ec.START_SCREEN]

    wins = sorted(w for w in prob.estimation if len(prob.window_targets(*w)))
    models = [start, ec._with_effect(start, "torque_bias", {"torque_bias": truth}, DELTA)]
    prob.states.clear()
    per_window = ec._window_costs(prob, models, wins)
    n = sum(len(prob.window_targets(*w)) for w in wins)
    assert np.sum(per_window, axis=0) / n == pytest.approx(ec._least_cost(prob, models), rel=1e-9)

    picks, full, spans = ec._grid_screen_picks(prob, start, ds, {}, pool, DELTA, fitted)  # type: ignore[arg-type]
    assert picks[0] == "torque_bias"
    assert 0.5 < full["torque_bias"]["torque_bias"] / truth < 2.0
    spacing = float(np.max(np.diff([prob.time_s[a] for a, _ in wins])))
    span = spans["torque_bias"]
    assert abs(span[0] - lo) < spacing and abs(span[1] - hi) < spacing, (span, (lo, hi), spacing)
    fit = ec._fresh_fits(prob, start, ds, {}, ["torque_bias"], DELTA, set(), spans=spans, full=full)[  # type: ignore[arg-type]
        "torque_bias"
    ]
    assert fit.rms_held_out_counts < 0.01
    assert fit.model.effects["torque_bias"]["torque_bias"] == pytest.approx(truth, rel=0.01)
    assert fit.model.overrides["inertia_kg_m2"] == pytest.approx(case.inertia_kg_m2, rel=0.01)

"""Encoder-only calibration (issue 14): the screens (a clip's level and a Stribeck
velocity scanned, the screen at the start, linear and by simulation on a grid, the best
span). Split from `test_encoder_only_afresh.py` (see there)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from rosdrill.identify.benchsim import run_case
from rosdrill.identify.edge_fit import fit_edges
from rosdrill.identify.families import load_family
from tests.test_encoder_only import (
    DELTA,
    _blind_run,
    _case,
    _problem,
    _shares_start,
    _truth_model,
)
from tests.test_encoder_only_lines import _idim_start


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


@pytest.mark.long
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


@pytest.mark.long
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


def test_the_edge_fit_takes_a_stribeck_curve_only_where_it_falls() -> None:
    """The IDIM's rule on the edge fit's models (`_falls`): the same Stribeck block
    passes beside a small viscous slope and fails where the slope takes its fall back
    (b vs / S above sqrt(2/e), where S exp(-(v/vs)^2) + b v never falls); other effects
    and a zero excess pass."""
    from rosdrill.identify.edge_fit import EdgeModel
    from rosdrill.identify.encoder_calibration import _falls

    s, vs = 4e-4, 1.5
    block = {"stribeck": s, "stribeck_velocity": vs}

    def model(viscous: float, effects: dict) -> EdgeModel:  # type: ignore[type-arg]
        return EdgeModel({"inertia_kg_m2": 2e-7, "viscous_Nm_s_per_rad": viscous}, effects, 1e-3)

    assert _falls("stribeck_friction", model(0.05 * s / vs, {"stribeck_friction": block}))
    assert not _falls("stribeck_friction", model(0.9 * s / vs, {"stribeck_friction": block}))
    assert not _falls("stribeck_friction", model(0.6 * s / vs, {"stribeck_friction": block}))
    assert _falls("stribeck_friction", model(0.9 * s / vs, {"stribeck_friction": {**block, "stribeck": 0.0}}))
    assert _falls("torque_bias", model(0.9 * s / vs, {"torque_bias": {"torque_bias": 1e-4}}))

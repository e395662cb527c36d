"""Encoder-only calibration (issue 14): candidates fitted afresh from the start plant,
and the nominal fit fitted again where it ends counts off. With
`test_encoder_only_screens.py` and `test_encoder_only_lines.py`, split from
`test_encoder_only.py` so that pytest-xdist's `--dist loadfile` (a file to a worker)
can spread them over the workers."""

from __future__ import annotations

from pathlib import Path

import pytest

from rosdrill.identify.benchsim import BenchCase
from rosdrill.identify.edge_fit import EdgeModel, fit_edges
from rosdrill.identify.families import load_family
from rosdrill.identify.signals import load_dataset
from tests.test_encoder_only import (
    DELTA,
    _assert_the_plant,
    _blind_run,
    _problem,
    _shares_start,
)

#: every test here calibrates a seen encoder-family run in part (the `long` tier)
pytestmark = pytest.mark.long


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


def test_a_bias_a_spring_stood_in_for_is_fitted_afresh_and_named(tmp_path: Path) -> None:
    """A 500 Hz ramped sine under the PID with a torque bias 1.3 times the Coulomb
    friction (the forty-first encoder family's `torque_bias-0`, seen). The nominal edge
    fit ends over a count off, and from there a spring to the zero angle passes the add
    rule (1.16 -> 0.76 counts held out): it stands in for the constant torque through
    the drill's mean angle, the inertia 41 % high taking up its part at 500 Hz (the code
    before added the spring alone). The bias the IDIM proposed, fitted afresh as the
    nominal was (`_spring_level_rivals`), beats it, and is the one effect added, at the
    true level."""
    from rosdrill.identify.calibration import calibrate

    case = next(c for c in load_family("encoder_heldout41") if c.name == "torque_bias-0")
    r = calibrate(_blind_run(case, tmp_path, "b"))
    e = r.encoder_only or {}
    assert "torque_bias" in e["proposed_by_idim"]
    assert r.effects_added == ["torque_bias"], e["steps"]
    first = e["steps"][1]
    assert first["effect"] == "torque_bias" and first.get("start") == "afresh"
    assert first["held_out_rms_counts_before"] > 1.0 > 0.1 > first["held_out_rms_counts"]
    bias = case.hidden["torque_bias"]["torque_bias"]
    assert r.parameters["torque_bias_Nm"] == pytest.approx(bias, rel=0.02)
    assert r.parameters["inertia_kg_m2"] == pytest.approx(case.inertia_kg_m2, rel=0.05)

"""Calibration on runs shaped like real benches (issue 12): rest phases, effects in part
of a run, honest report figures. The family-wide figures come from
``scripts/calibration_cases.py --family heldout`` (README); these are single cases."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from rosdrill.identify.benchsim import BenchCase, run_case
from rosdrill.identify.calibration import DITHER_CAUTION_SHARE, calibrate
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
def test_a_bias_present_in_part_of_the_run_is_found_with_its_window(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # every window's cost from the summed normal equations is checked against a direct
    # least-squares fit over the same samples (the reference `_window_cost`)
    import numpy as np

    from rosdrill.identify import calibration as cal

    fast = cal._segment_costs
    worst: list[float] = []

    def checked(prob, effects, nl, idx, t, edges, pairs):  # type: ignore[no-untyped-def]
        costs = fast(prob, effects, nl, idx, t, edges, pairs)
        direct = cal._window_cost(prob, effects, nl, idx, t)
        ref = np.array([direct(edges[i], edges[j]) for i, j in pairs])
        worst.append(float(np.max(np.abs(costs - ref) / ref)))
        return costs

    monkeypatch.setattr(cal, "_segment_costs", checked)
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
    assert worst and max(worst) < 1e-8  # measured 2e-9 on the bench cases
    assert "torque_bias" in r["effects_added"]
    p = r["parameters"]
    assert p["torque_bias_start_s"] == pytest.approx(0.55, abs=0.03)
    assert p["torque_bias_end_s"] == pytest.approx(1.35, abs=0.03)
    assert p["torque_bias_Nm"] == pytest.approx(2.5e-3, rel=0.05)
    assert p["inertia_kg_m2"] == pytest.approx(case.inertia_kg_m2, rel=0.05)
    # added in its window at the first step (`WINDOWED_OVER_WHOLE`; before 89f0f98 it
    # was added over the whole run and gated afterwards)
    first = r["steps"][0]
    assert first["action"] == "added" and "torque_bias_start_s" in first["parameters"]
    # 80 % of its samples in dither (measured), under the caution's share: none
    assert r["processing"]["dither_share"] < DITHER_CAUTION_SHARE and r["cautions"] == []
    md = _markdown(r)
    # every printed percentage is a measurement: none negative
    assert not re.search(r"-\d[\d.]*\s*%", md), md


def test_a_window_end_is_placed_on_the_sharp_minimum_not_on_a_plateau() -> None:
    """`_place_end` on the two shapes the estimation error takes as an end moves: a
    plateau beside a sharp minimum (a local search from the plateau stops there), and a
    flat stretch where the end moves over held-out samples only, placed by the
    held-out error."""
    from rosdrill.identify.calibration import _place_end

    true_end = 1.1338

    def sharp(x: float) -> tuple[float, float]:  # plateau on the left, a 5 ms wide minimum
        est = 7.6 if x < true_end - 0.01 else 3.0 + 400.0 * abs(x - true_end)
        return est, 3.8

    assert _place_end(sharp, 1.03, 1.23) == pytest.approx(true_end, abs=2e-4)

    def flat(x: float) -> tuple[float, float]:  # no estimation samples in [1.10, 1.15)
        est = 0.43 + (50.0 * (1.10 - x) if x < 1.10 else 0.0) + (50.0 * (x - 1.15) if x > 1.15 else 0.0)
        return est, 0.5 + 300.0 * abs(x - true_end)

    assert _place_end(flat, 1.03, 1.23) == pytest.approx(true_end, abs=2e-4)


@pytest.mark.slow
def test_a_windowed_disturbance_whose_start_falls_in_a_held_out_block_is_placed(tmp_path: Path) -> None:
    """Tuning-family case periodic_disturbance-2: the disturbance starts inside a
    held-out block, where the estimation error is flat over 50 ms. The previous search
    (a bounded local search on the estimation error) put its ends 27 and 17 ms off,
    and the held-out error after was 13 % against 0.8 % for the clean twin."""
    from rosdrill.identify.families import load_family

    case = next(c for c in load_family("tuning") if c.name == "periodic_disturbance-2")
    r = _calibrated(tmp_path, case)
    p = r["parameters"]
    t0, t1 = case.windows_s["periodic_disturbance"]
    assert p["periodic_disturbance_start_s"] == pytest.approx(t0, abs=1e-3)
    assert p["periodic_disturbance_end_s"] == pytest.approx(t1, abs=1e-3)
    assert r["error_after"] < 1.0


def test_a_line_located_from_the_residual_must_beat_the_larger_margin() -> None:
    """A cogging's period (a disturbance's frequency) is the residual's strongest line,
    chosen after seeing it: a 30 % drop adds a torque bias, not a cogging; 60 % adds
    either."""
    from types import SimpleNamespace

    from rosdrill.identify.calibration import LINE_MIN_RELATIVE_DROP, MIN_RELATIVE_DROP, _choose
    from rosdrill.identify.library import EFFECTS

    assert MIN_RELATIVE_DROP < 0.3 < LINE_MIN_RELATIVE_DROP < 0.6
    fit = SimpleNamespace(error_held=10.0, bic=0.0)

    def trial(err: float) -> SimpleNamespace:
        return SimpleNamespace(error_held=err, bic=-100.0, coef={"cog_a": 1.0, "bias": 1.0}, nonlinear={})

    lib = {n: EFFECTS[n]() for n in ("cogging_torque", "torque_bias", "periodic_disturbance")}
    for line in ("cogging_torque", "periodic_disturbance"):
        assert _choose(fit, {line: trial(7.0)}, lib) is None  # type: ignore[arg-type]
        assert _choose(fit, {line: trial(4.0)}, lib) == line  # type: ignore[arg-type]
    assert _choose(fit, {"torque_bias": trial(7.0)}, lib) == "torque_bias"  # type: ignore[arg-type]


def test_an_effect_whose_fit_gives_no_positive_inertia_is_not_added() -> None:
    """A model with a fitted inertia at or below zero is no drill (MuJoCo refuses to
    compile it): on `heldout12`'s step-and-hold `torque_bias-2` a clip at 0.9 V lowered
    the held-out error most, with the inertia at -0.26x the plant's, and calibrate then
    refused the run. The candidate is passed over; the next one that passes is added."""
    from types import SimpleNamespace

    from rosdrill.identify.calibration import _choose
    from rosdrill.identify.library import EFFECTS

    fit = SimpleNamespace(error_held=90.0, bic=0.0)

    def trial(err: float, inertia: float, name: str) -> SimpleNamespace:
        return SimpleNamespace(
            error_held=err, bic=-100.0, coef={"qdd": inertia, "bias": 5e-4}, nonlinear={name: 0.9}
        )

    lib = {n: EFFECTS[n]() for n in ("command_saturation", "torque_bias")}
    clip, bias = trial(60.0, -4.4e-8, "command_saturation"), trial(72.0, 1.6e-7, "torque_bias")
    assert _choose(fit, {"command_saturation": clip, "torque_bias": bias}, lib) == "torque_bias"  # type: ignore[arg-type]
    clip.coef["qdd"] = 1.6e-7  # the same clip with a positive inertia is added
    assert _choose(fit, {"command_saturation": clip, "torque_bias": bias}, lib) == "command_saturation"  # type: ignore[arg-type]
    clip.coef["qdd"] = 0.0
    assert _choose(fit, {"command_saturation": clip}, lib) is None  # type: ignore[arg-type]


@pytest.mark.slow
def test_an_effect_in_half_the_run_is_tried_in_a_window_though_it_ranks_low_over_the_run(
    tmp_path: Path,
) -> None:
    """Second held-out family case asymmetric_friction-2 (a chattering PID, the friction
    asymmetric in 0.69-1.66 s): over the whole run it lowers the held-out error less
    than five other candidates, so ranking the windowed tries by the whole-run error
    never tried it (held-out error 4.25 % after, 0.37 % for the clean twin)."""
    from rosdrill.identify.families import load_family

    case = next(c for c in load_family("heldout2") if c.name == "asymmetric_friction-2")
    r = _calibrated(tmp_path, case)
    assert r["effects_added"] == ["asymmetric_friction"]
    t0, t1 = case.windows_s["asymmetric_friction"]
    assert r["parameters"]["asymmetric_friction_start_s"] == pytest.approx(t0, abs=5e-3)
    assert r["parameters"]["asymmetric_friction_end_s"] == pytest.approx(t1, abs=5e-3)
    assert r["error_after"] < 0.6


@pytest.mark.slow
def test_a_windowed_lag_is_fitted_in_its_window_with_the_command_aligned_outside(tmp_path: Path) -> None:
    """Third held-out family case motor_inductance-2 (a lag in 0.12-0.93 s of a ramped
    500 Hz sine). A lag replaces the alignment of the held command to the sample
    instants with its own exact response; in a window, outside it the command must be
    aligned as without the lag. Until 2026-12-23 it was the held command there, half a
    sample off, so the windowed lag fitted worse than a delay and the report named the
    delay (with the lag as its look-alike, the pair fitted in the same window). Now the
    torque outside the window is the nominal one exactly, the lag is added in its
    window, and the report still names the delay beside it as its look-alike."""
    import numpy as np

    from rosdrill.identify.effects import Gated
    from rosdrill.identify.families import load_family
    from rosdrill.identify.library import library
    from rosdrill.identify.signals import Processed, load_dataset

    case = next(c for c in load_family("heldout3") if c.name == "motor_inductance-2")
    r = _calibrated(tmp_path, case)
    t0, t1 = case.windows_s["motor_inductance"]
    tau = case.hidden["motor_inductance"]["electrical_time_constant"]
    # outside the window the torque is the aligned command, to the last bit
    est = Processed(load_dataset(tmp_path / f"{case.name}.csv"))
    gated = Gated(library()["motor_inductance"], t0, t1)
    outside = (est.sig.t < t0) | (est.sig.t >= t1)
    sig = est.sig
    with_lag = est.torque([(gated, tau)])
    nominal = est.torque([])
    response = gated.inner.apply_input(sig.u, sig, tau)
    lag_full = est.dec(sig.torque_per_volt * np.where(outside, est._aligned(sig.u), response))
    assert np.array_equal(with_lag, lag_full)
    assert not np.array_equal(with_lag, nominal)
    assert "motor_inductance" in r["effects_added"]
    p = r["parameters"]
    assert p["motor_inductance_end_s"] == pytest.approx(t1, abs=5e-3)
    assert p["motor_inductance_start_s"] == pytest.approx(t0, abs=0.04)
    assert p["electrical_time_constant_s"] == pytest.approx(tau, rel=0.15)
    assert any("input_delay" in n and "motor_inductance" in n for n in r["look_alike"]), r["look_alike"]


@pytest.mark.slow
def test_two_effects_that_pass_only_together_are_added_as_a_pair(tmp_path: Path) -> None:
    """Fourth held-out family case torque_bias+periodic_disturbance (a multisine): alone,
    the disturbance lowers the held-out error by 48 % (under the line margin) and the
    bias by 14 % (under 15 %), each judged against a model that lacks the other, so
    nothing was added (32.8 % after, 0.75 % for the clean twin). Fitted together, each
    passes against the model with the other alone."""
    from rosdrill.identify.families import load_family

    case = next(c for c in load_family("heldout4") if c.name == "torque_bias+periodic_disturbance")
    r = _calibrated(tmp_path, case)
    assert set(r["effects_added"]) == {"torque_bias", "periodic_disturbance"}
    paired = [s for s in r["steps"] if "as_pair_with" in s]
    assert {s["effect"] for s in paired} == {"torque_bias", "periodic_disturbance"}
    assert r["error_after"] < 1.1  # 1.5x the clean twin's 0.75 %
    f = case.hidden["periodic_disturbance"]["disturbance_frequency"]
    assert r["parameters"]["disturbance_frequency_hz"] == pytest.approx(f, rel=1e-3)
    bias = case.hidden["torque_bias"]["torque_bias"]
    assert r["parameters"]["torque_bias_Nm"] == pytest.approx(bias, rel=0.05)


@pytest.mark.slow
def test_a_cogging_period_of_two_thirds_of_the_stroke_is_found(tmp_path: Path) -> None:
    """Tuning-family case cogging_torque-0 (a ramped 500 Hz sine): the period is 0.66 of
    the stroke. The search stopped at half the stroke, and the residual's strongest
    line lies at about half the period, so the fit came back with 0.0030 rad for
    0.0057 rad (held-out error 0.56 %), then with 0.0050 rad and a spurious clip once
    the bound was the stroke. Both are searched now: the peak and twice its period."""
    from rosdrill.identify.families import load_family

    case = next(c for c in load_family("tuning") if c.name == "cogging_torque-0")
    r = _calibrated(tmp_path, case)
    assert r["effects_added"] == ["cogging_torque"]
    truth = case.hidden["cogging_torque"]
    assert r["parameters"]["cogging_period_rad"] == pytest.approx(truth["cogging_period"], rel=0.01)
    assert r["parameters"]["cogging_Nm"] == pytest.approx(truth["cogging"], rel=0.05)


def test_a_line_in_a_window_at_rest_keeps_its_bounds() -> None:
    """A windowed cogging is located in its window; where the window holds rest only (a
    step-and-hold run, fourth held-out family stribeck_friction-2) the residual there
    is all zero, and the search keeps the plain bounds instead of failing."""
    import numpy as np

    from rosdrill.identify.library import EFFECTS

    cog = EFFECTS["cogging_torque"]()
    q = np.linspace(0.0, 0.01, 400)
    assert cog.refine_bounds(np.zeros(400), 5e-4, 1e-3, 5e-3, [], position=q) == (1e-3, 5e-3, True)
    # a residual with a line of period 2.5e-3 rad over a stroke of 0.01: located near it
    lo, hi, _ = cog.refine_bounds(np.sin(2 * np.pi * q / 2.5e-3), 5e-4, 1e-3, 5e-3, [], position=q)
    assert lo < 2.5e-3 < hi


def test_the_whiteness_test_takes_a_short_residual() -> None:
    """An encoder-only run's IDIM start may hold out 10 samples, 2 after the AR(8)
    prewhitening: with 20 lags the Ljung-Box sum divided by zero. Now at most n // 3
    lags; the test still tells a white residual from a correlated one."""
    import numpy as np

    from rosdrill.identify.residual import _ar_whiten, ljung_box

    rng = np.random.default_rng(3)
    white = rng.standard_normal(2000)
    ar = np.zeros(2000)
    for k in range(1, 2000):
        ar[k] = 0.9 * ar[k - 1] + white[k]
    assert ljung_box(white) > 0.01
    assert ljung_box(ar) < 1e-6
    for n in (2, 5, 10, 20):
        p = ljung_box(white[:n])
        assert 0.0 <= p <= 1.0
    short = _ar_whiten(white[:10], white[10:20])
    assert len(short) >= 1 and 0.0 <= ljung_box(short) <= 1.0


@pytest.mark.slow
def test_a_spring_added_for_a_cogging_longer_than_the_stroke_names_the_cogging(tmp_path: Path) -> None:
    """Fourteenth held-out family (seen) cogging_torque-2: a ramped 500 Hz sine under a
    cogging of period 2.1 strokes, beyond the cogging search (one stroke). A spring was
    added and the cogging went unnamed. A cogging of one to five strokes fitted in the
    spring's place now places its period inside that range and does as well (0.097 %
    against 0.099 % held out, measured), so the report names the two as look-alikes."""
    from rosdrill.identify.families import load_family

    case = next(c for c in load_family("heldout14") if c.name == "cogging_torque-2")
    r = _calibrated(tmp_path, case)
    assert r["effects_added"] == ["torsional_stiffness"]
    said = [s for s in r["look_alike"] if "torsional_stiffness" in s and "cogging_torque" in s]
    assert len(said) == 1
    period = float(re.search(r"period ([\d.e-]+) rad", said[0]).group(1))  # type: ignore[union-attr]
    # 0.01736 rad measured, for the plant's 0.01582
    assert period == pytest.approx(case.hidden["cogging_torque"]["cogging_period"], rel=0.15)


@pytest.mark.slow
def test_a_spring_is_not_named_a_cogging_where_the_long_period_runs_to_its_bound(tmp_path: Path) -> None:
    """Tuning-family torsional_stiffness-0 (a chirp): the cogging fitted in the spring's
    place runs to the end of its range (five strokes: the straighter, the better; its
    error 0.508 % against the spring's 0.507 %, measured): no period, no look-alike."""
    from rosdrill.identify.families import load_family

    case = next(c for c in load_family("tuning") if c.name == "torsional_stiffness-0")
    r = _calibrated(tmp_path, case)
    assert r["effects_added"] == ["torsional_stiffness"]
    assert not any("cogging_torque" in s for s in r["look_alike"])


@pytest.mark.slow
def test_a_bias_added_for_a_cogging_longer_than_the_stroke_names_the_cogging(tmp_path: Path) -> None:
    """Seventeenth held-out family (seen) cogging_torque-0: a ramped 500 Hz sine under a
    cogging of period 2.9 strokes came back as a torque bias, the cogging unnamed. A
    cogging of one to five strokes in the bias's place gives 0.125 % held out against
    0.156 % (measured), its period inside the range: the report names the two."""
    from rosdrill.identify.families import load_family

    case = next(c for c in load_family("heldout17") if c.name == "cogging_torque-0")
    r = _calibrated(tmp_path, case)
    assert r["effects_added"] == ["torque_bias"]
    said = [s for s in r["look_alike"] if "torque_bias" in s and "cogging_torque" in s and "longer" in s]
    assert len(said) == 1
    period = float(re.search(r"period ([\d.e-]+) rad", said[0]).group(1))  # type: ignore[union-attr]
    # 0.01738 rad measured, for the plant's 0.01531
    assert period == pytest.approx(case.hidden["cogging_torque"]["cogging_period"], rel=0.2)


@pytest.mark.slow
def test_a_hysteresis_no_wider_than_the_reference_noise_is_not_added(tmp_path: Path) -> None:
    """Seventeenth held-out family (seen) clean-9, a clean step-and-hold run under PD +
    feed-forward: the hysteresis fit ended at 0 rad, and its offset halved the held-out
    count mismatch (0.369 -> 0.050), so an encoder hysteresis of 0 was added. A band must
    now be wider than the reference noise's spread (HYSTERESIS_NOISE_SIGMAS standard
    deviations): nothing is added."""
    from rosdrill.identify.calibration import HYSTERESIS_NOISE_SIGMAS
    from rosdrill.identify.families import load_family

    case = next(c for c in load_family("heldout17") if c.name == "clean-9")
    r = _calibrated(tmp_path, case)
    assert r["encoder"]["hysteresis_rad"] < HYSTERESIS_NOISE_SIGMAS * case.noise_rad
    assert r["encoder"]["hyst_mismatch_held"] < 0.5 * r["encoder"]["mismatch_held"]  # it passed the old rule
    assert r["effects_added"] == []
    assert "encoder_hysteresis_rad" not in r["parameters"]


@pytest.mark.slow
def test_a_hysteresis_band_of_a_few_noise_deviations_is_not_added(tmp_path: Path) -> None:
    """Twenty-fifth held-out family (seen) clean-6, a clean step-and-hold run under the
    chattering PID: the fitted band was 8.3 standard deviations of the estimated
    reference noise, over the old bound (2 REST_NOISE_SIGMAS = 8), and its offset more
    than halved the held-out count mismatch, so a hysteresis was added to a clean run.
    Under HYSTERESIS_NOISE_SIGMAS it is not."""
    from rosdrill.identify.calibration import HYSTERESIS_NOISE_SIGMAS
    from rosdrill.identify.families import load_family
    from rosdrill.identify.signals import REST_NOISE_SIGMAS

    case = next(c for c in load_family("heldout25") if c.name == "clean-6")
    r = _calibrated(tmp_path, case)
    band = r["encoder"]["hysteresis_rad"]
    # wider than the old bound even against the declared noise, which is below the estimate
    assert band > 2 * REST_NOISE_SIGMAS * case.noise_rad
    assert r["encoder"]["hyst_mismatch_held"] < 0.5 * r["encoder"]["mismatch_held"]  # it passed the old rule
    assert band < HYSTERESIS_NOISE_SIGMAS * case.noise_rad
    assert r["effects_added"] == []
    assert "encoder_hysteresis_rad" not in r["parameters"]


@pytest.mark.slow
def test_a_bias_in_part_of_the_run_is_not_taken_by_a_clip_that_passes_over_the_whole_run(
    tmp_path: Path,
) -> None:
    """`heldout48`'s multisine torque_bias-2 (seen): a bias of 1.3 times the Coulomb
    level in 0.18-0.98 s under the PID. Over the whole run a clip passed first (46.4 %
    -> 28.7 %, the inertia -35 %, the twin's error 1.40 %) and nothing windowed was
    tried; the windowed candidates are now tried beside a passing one."""
    from rosdrill.identify.families import load_family

    case = next(c for c in load_family("heldout48") if c.name == "torque_bias-2")
    r = _calibrated(tmp_path, case)
    assert r["effects_added"] == ["torque_bias"]
    p = r["parameters"]
    t0, t1 = case.windows_s["torque_bias"]
    assert p["torque_bias_start_s"] == pytest.approx(t0, abs=2e-3)
    assert p["torque_bias_end_s"] == pytest.approx(t1, abs=2e-3)
    assert p["torque_bias_Nm"] == pytest.approx(case.hidden["torque_bias"]["torque_bias"], rel=0.02)
    assert p["inertia_kg_m2"] == pytest.approx(case.inertia_kg_m2, rel=0.05)
    assert r["error_after"] < 1.5 * 1.40  # the clean twin's error (scripts/calibration_cases.py)


def test_the_hold_out_over_the_moving_samples_spans_the_run_and_follows_the_nearest_one() -> None:
    """`moving_holdout`: the blocks of `holdout_blocks` over the sequence of samples not
    at rest; a rest sample takes the side of the moving sample nearest in time, so a
    boundary inside a rest phase guards only rest samples."""
    import numpy as np

    from rosdrill.identify.calibration import GUARD, holdout_blocks, moving_holdout

    rng = np.random.default_rng(3)
    n = 3980
    rest = np.ones(n, dtype=bool)
    starts = np.sort(rng.choice(np.arange(0, n - 20, 25), size=19, replace=False))
    for s0 in starts:  # 19 bursts of 8 to 19 samples, as a step-and-hold run's ramps
        rest[s0 : s0 + rng.integers(8, 20)] = False
    moving = np.flatnonzero(~rest)
    held, guard = moving_holdout(rest, 0.3)
    # on the moving samples, the same blocks and share as holdout_blocks over their sequence
    ref_held, _ = holdout_blocks(len(moving), 0.3)
    assert np.array_equal(held[moving], ref_held)
    assert 0.2 < held[moving].mean() < 0.4  # 3 blocks of 13 here: the blocks' granularity
    # every rest sample on the side of its nearest moving sample
    for i in np.flatnonzero(rest)[::37]:
        distance = np.abs(moving - i)
        j = moving[np.argmin(distance)]
        if np.sum(distance == distance.min()) == 1:  # a tie may go either way
            assert held[i] == held[j]
    # guard: GUARD samples each side of every boundary, nothing else
    change = np.flatnonzero(np.diff(held.astype(np.int8)) != 0)
    assert guard.sum() <= 2 * GUARD * len(change)
    assert all(guard[c] and guard[c + 1] for c in change)
    # the held-out blocks spread over the run: 3 of 13 here (blocks 3, 6 and 9), so
    # held-out moving samples in 3 of its 5 fifths and estimation samples in all 5
    fifths = np.array_split(moving, 5)
    assert sum(bool(held[part].any()) for part in fifths) >= 3
    assert all((~held[part]).any() for part in fifths)
    # the guards fall on rest samples wherever a boundary sits in a rest phase: of the
    # held-out moving samples, only those at a boundary inside a burst are lost
    inside = sum(1 for c in change if not rest[c] and not rest[c + 1])
    assert np.count_nonzero(held[moving] & ~guard[moving]) >= held[moving].sum() - 2 * GUARD * inside


@pytest.mark.slow
def test_a_run_that_sticks_in_its_holds_is_held_out_over_its_moving_samples(tmp_path: Path) -> None:
    """A step-and-hold run under PD + feed-forward that sticks in its 19 holds of 0.11 s
    (`heldout20`'s `cogging_torque-0`, measured once: refused there, then seen): 248 of
    its 3980 decimated samples move, and the interleaved blocks in time held out 38 of
    them, under the 50 a side the IDIM needs, so `rosdrill calibrate` refused the run.
    Held out over its moving samples it is calibrated: the cogging named alone, its
    period and amplitude within 2 %, the inertia within 5 %."""
    import numpy as np

    from rosdrill.identify.calibration import MIN_MOVING_SAMPLES, holdout_blocks
    from rosdrill.identify.families import load_family
    from rosdrill.identify.signals import Processed, load_dataset

    case = next(c for c in load_family("heldout20") if c.name == "cogging_torque-0")
    run_case(case).save(tmp_path / case.name)
    path = tmp_path / f"{case.name}.csv"
    est = Processed(load_dataset(path))
    rest = est.rest_mask()
    held, guard = holdout_blocks(len(rest), 0.3)
    assert np.count_nonzero(held & ~guard & ~rest) < MIN_MOVING_SAMPLES  # refused before
    r = public_report(calibrate(path, simulate=False))
    assert r["processing"]["holdout_over"] == "moving samples"
    assert min(r["processing"]["est_samples"], r["processing"]["held_samples"]) >= MIN_MOVING_SAMPLES
    assert "not at rest" in r["held_out"]
    assert r["effects_added"] == ["cogging_torque"]
    truth = case.hidden["cogging_torque"]
    p = r["parameters"]
    assert p["cogging_period_rad"] == pytest.approx(truth["cogging_period"], rel=0.02)
    assert p["cogging_Nm"] == pytest.approx(truth["cogging"], rel=0.02)
    assert p["inertia_kg_m2"] == pytest.approx(case.inertia_kg_m2, rel=0.05)
    assert r["error_after"] < 0.2 * r["error_before"]


def test_the_stribeck_fall_share_is_how_far_the_friction_curve_dips() -> None:
    """`stribeck_fall_share` against the closed form: the friction S exp(-(v/vs)^2) + b v
    has a local minimum where 2 x exp(-x^2) = beta (x = v/vs, beta = b vs / S) on
    x > 1/sqrt(2), found here by root bracketing; none where beta exceeds
    max 2 x exp(-x^2) = sqrt(2/e)."""
    import numpy as np
    from scipy.optimize import brentq

    from rosdrill.identify.library import stribeck_fall_share

    def reference(beta: float) -> float:
        if beta >= math.sqrt(2 / math.e):
            return 0.0
        x = brentq(lambda x: 2 * x * math.exp(-(x**2)) - beta, 1 / math.sqrt(2), 40.0)
        return max(0.0, 1.0 - (math.exp(-(x**2)) + beta * x))

    s, vs = 3e-4, 1.7
    for beta in [1e-6, 1e-3, 0.05, 0.14, 0.3, 0.52, 0.8, 0.85, 0.86, 2.0]:
        assert stribeck_fall_share(s, vs, beta * s / vs) == pytest.approx(reference(beta), abs=2e-4)
    assert stribeck_fall_share(s, vs, 0.0) == 1.0
    assert stribeck_fall_share(s, vs, -0.2 * s / vs) == pytest.approx(1.2)
    assert stribeck_fall_share(0.0, vs, 1e-6) == 0.0
    # the share falls as the viscous slope rises
    shares = [stribeck_fall_share(s, vs, b) for b in np.linspace(0.0, 1e-3, 50)]
    assert all(a >= b for a, b in zip(shares, shares[1:], strict=False))


@pytest.mark.slow
def test_a_quadratic_drag_is_not_named_a_stribeck_curve_whose_fall_the_viscous_slope_takes_back(
    tmp_path: Path,
) -> None:
    """`heldout23`'s quadratic_drag-1 (a drag c q'|q'|, outside the library, on a ramped
    500 Hz sine; measured once, then seen): it came back as a Stribeck curve with nothing
    unexplained (held-out 0.27 % -> 0.16 %), its viscous slope 23 times the plant's and
    its Coulomb level below zero, so that the fitted friction never falls with speed.
    Such a curve is not a Stribeck curve: the run reports structure no candidate explains
    and adds nothing."""
    from rosdrill.identify.families import load_family
    from rosdrill.identify.library import STRIBECK_MIN_FALL_SHARE, library, stribeck_fall_share

    case = next(c for c in load_family("heldout23") if c.name == "quadratic_drag-1")
    run_case(case).save(tmp_path / case.name)
    result = calibrate(tmp_path / f"{case.name}.csv", simulate=False)
    r = public_report(result)
    assert r["effects_added"] == []
    assert r["unexplained"] is not None
    # the Stribeck candidate of the first step: a curve that does not fall
    prob = result.problem
    lib = library()
    nominal = [lib[n] for n in result.nominal]
    trial = prob.fit(nominal + [lib["stribeck_friction"]], only="stribeck_friction")
    share = stribeck_fall_share(
        trial.coef["stribeck"], trial.nonlinear["stribeck_friction"], trial.coef["qd"]
    )
    assert share < STRIBECK_MIN_FALL_SHARE
    assert trial.error_held < 0.8 * r["error_before"]  # it would have passed the margins


@pytest.mark.slow
def test_a_delay_removed_after_a_windowed_lag_is_named_its_look_alike_in_the_lags_window(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The tuning family's input_delay-2 (a delay in 0.46-1.36 s of a multisine under the
    chattering PID), with the windowed first step of 89f0f98 off: the delay was added
    over the whole run, the lag then in the delay's window, and the backward pass
    removed the delay. The pair was never fitted in the same window, so the report
    named the lag alone. The delay fitted in the lag's place and window is now
    compared, and named where it explains the residual about as well."""
    from rosdrill.identify import calibration as cal
    from rosdrill.identify.calibration import LOOKALIKE_SHARE
    from rosdrill.identify.families import load_family

    monkeypatch.setattr(cal, "WINDOWED_OVER_WHOLE", 0.0)  # the path before 89f0f98
    case = next(c for c in load_family("tuning") if c.name == "input_delay-2")
    r = _calibrated(tmp_path, case)
    assert r["effects_added"] == ["motor_inductance"]
    assert "input_delay" in r["effects_removed"]
    t0, t1 = case.windows_s["input_delay"]
    assert r["parameters"]["motor_inductance_start_s"] == pytest.approx(t0, abs=0.02)
    assert r["parameters"]["motor_inductance_end_s"] == pytest.approx(t1, abs=0.02)
    [sentence] = [s for s in r["look_alike"] if "fitted in its place in its window" in s]
    assert sentence.startswith("motor_inductance and input_delay")
    with_other, with_kept, neither = (float(x) for x in re.findall(r"([0-9.]+) %", sentence))
    assert with_kept == pytest.approx(r["error_after"], abs=1e-3)
    assert neither - with_other > LOOKALIKE_SHARE * (neither - with_kept)


@pytest.mark.slow
def test_a_windowed_delay_is_added_in_its_window_at_the_first_step(tmp_path: Path) -> None:
    """The same run at the default: at the first step the delay in its window takes the
    whole-run delay's place (1.68 % held out against 5.29 %; `WINDOWED_OVER_WHOLE`),
    and the lag tried in the same window is named as its look-alike."""
    from rosdrill.identify.families import load_family

    case = next(c for c in load_family("tuning") if c.name == "input_delay-2")
    r = _calibrated(tmp_path, case)
    assert r["effects_added"] == ["input_delay"] and r["effects_removed"] == []
    t0, t1 = case.windows_s["input_delay"]
    p = r["parameters"]
    assert p["input_delay_start_s"] == pytest.approx(t0, abs=5e-3)
    assert p["input_delay_end_s"] == pytest.approx(t1, abs=5e-3)
    assert p["input_delay_s"] == pytest.approx(case.hidden["input_delay"]["delay"], rel=0.05)
    assert any(s.startswith("input_delay and motor_inductance") for s in r["look_alike"])


@pytest.mark.slow
def test_a_clip_in_part_of_a_ramped_sine_is_ranked_in_its_window_at_a_level_of_its_own(
    tmp_path: Path,
) -> None:
    """`heldout24`'s command_saturation-2 (measured once, then seen): a clip in
    0.30-1.05 s of a ramped 500 Hz sine under the chattering PID. Over the whole run the
    clip's best level (the search's lowest, 3 V) makes the fit worse than the nominal
    one, and at that level it ranked last of nine in a window, so it was never tried
    there: nothing added, 8.1 % held out against its twin's 0.06 %. Ranked in a window
    over a grid of levels too (`_window_rank_grid`), it is placed at its own."""
    import numpy as np

    from rosdrill.identify.calibration import _window_rank_grid
    from rosdrill.identify.families import load_family
    from rosdrill.identify.library import library
    from rosdrill.identify.signals import Processed, load_dataset

    case = next(c for c in load_family("heldout24") if c.name == "command_saturation-2")
    run_case(case).save(tmp_path / case.name)
    path = tmp_path / f"{case.name}.csv"
    result = calibrate(path, simulate=False)
    r = public_report(result)
    assert r["effects_added"] == ["command_saturation"]
    t0, t1 = case.windows_s["command_saturation"]
    p = r["parameters"]
    assert p["command_saturation_start_s"] == pytest.approx(t0, abs=5e-3)
    assert p["command_saturation_end_s"] == pytest.approx(t1, abs=5e-3)
    u = load_dataset(path).command_V
    level = case.saturation_share * float(np.max(np.abs(u)))  # the command clipped is the loop's own
    assert p["saturation_V"] == pytest.approx(level, rel=0.05)
    assert r["error_after"] < 0.02 * r["error_before"]
    # over the whole run, the clip makes the nominal fit worse: it is found in a window only
    assert r["candidates"]["command_saturation"][0] > r["error_before"]
    # the grid spans the clip's bounds, and holds nothing for a line
    lib = library()
    sig = Processed(load_dataset(path)).sig
    lo, hi, _ = lib["command_saturation"].bounds(sig)
    grid = _window_rank_grid(lib["command_saturation"], sig)
    assert grid[0] == pytest.approx(lo) and grid[-1] == pytest.approx(hi) and len(grid) > 2
    assert _window_rank_grid(lib["cogging_torque"], sig) == []
    assert _window_rank_grid(lib["torque_bias"], sig) == []


@pytest.mark.slow
@pytest.mark.parametrize("windowed_first_step", [False, True])
def test_a_clip_added_over_the_whole_run_is_gated_in_a_window_placed_at_a_level_of_its_own(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, windowed_first_step: bool
) -> None:
    """`heldout25`'s command_saturation-2 (measured once, then seen): a clip in
    0.32-1.30 s of a multisine under the chattering PID passed its margin over the whole
    run (33.5 % -> 27.0 % held out, the inertia -26.5 %), and the window tried for it
    afterwards was placed at that whole-run level, so gating it did not pass. Placed at
    the best level of `_window_rank_grid` too (`_window_value`), the window is the
    clip's own and gating passes. With the windowed first step of 89f0f98 (the
    default), the clip is added in that window at the first step, nothing gated after."""
    from rosdrill.identify import calibration as cal
    from rosdrill.identify.families import load_family

    case = next(c for c in load_family("heldout25") if c.name == "command_saturation-2")
    if not windowed_first_step:  # the path before 89f0f98
        monkeypatch.setattr(cal, "WINDOWED_OVER_WHOLE", 0.0)
    r = _calibrated(tmp_path, case)
    assert r["effects_added"] == ["command_saturation"]
    if windowed_first_step:
        assert [s["action"] for s in r["steps"]] == ["added"]
    else:
        assert [s["action"] for s in r["steps"]] == ["added", "gated"]
        whole_run = r["steps"][0]["held_out_error"]
        assert whole_run > 0.5 * r["error_before"]  # over the whole run the clip explains little
    t0, t1 = case.windows_s["command_saturation"]
    p = r["parameters"]
    assert p["command_saturation_start_s"] == pytest.approx(t0, abs=5e-3)
    assert p["command_saturation_end_s"] == pytest.approx(t1, abs=5e-3)
    assert p["inertia_kg_m2"] == pytest.approx(case.inertia_kg_m2, rel=0.01)
    assert r["error_after"] < 0.1 * r["error_before"]

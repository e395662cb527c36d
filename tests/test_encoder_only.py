"""Calibration from the encoder alone (issue 14): edge targets, the edge fit, identifiability,
bench-like runs from the CLI, the excitation design, bad input."""

from __future__ import annotations

import json
import logging
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import pytest

from rosdrill.identify.benchsim import BenchCase, run_case
from rosdrill.identify.edge_fit import EdgeFit, EdgeModel, EdgeProblem, fit_edges, residuals
from rosdrill.identify.encoder_targets import reconstruct, targets_from_counts, targets_from_edges
from rosdrill.identify.excite import condition_number, design
from rosdrill.identify.families import ENCODER_EDGE_RESOLUTION_S, draw_encoder_family, load_family
from rosdrill.identify.identifiability import identifiability
from rosdrill.identify.refine import _asset_spec
from rosdrill.identify.signals import load_dataset
from rosdrill.io.record import load_run
from tests.draws import assert_same_draw

ROOT = Path(__file__).resolve().parent.parent
DELTA = 2 * math.pi / 4000


def rosdrill(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rosdrill", *args], cwd=cwd, capture_output=True, text=True, timeout=600
    )


def _case(duration_s: float = 0.4, **kw: object) -> BenchCase:
    """A clean encoder-only bench run: a multisine under the default PID."""
    traj = {
        "kind": "multisine",
        "components": [[3e-3, 40.0], [1.5e-3, 170.0], [1e-3, 430.0]],
        "phases_rad": [0.3, 1.9, 4.1],
        "fade_s": 0.01,
    }
    base = BenchCase(
        "enc",
        11,
        traj,
        offset_over_resolution=0.31,
        duration_s=duration_s,
        sensor="none",
        edge_resolution_s=1e-6,
    )
    return replace(base, **kw)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def run_with_truth() -> tuple[BenchCase, object]:
    case = _case()
    return case, run_case(case, truth=True)


# -- the frozen family ------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("name", "seed"),
    [
        ("encoder_heldout", 20261215),
        ("encoder_heldout2", 20261216),
        ("encoder_heldout3", 20261217),
        ("encoder_heldout4", 20261218),
        ("encoder_heldout5", 20261219),
        ("encoder_heldout6", 20261224),
        ("encoder_heldout7", 20261226),
        ("encoder_heldout8", 20261227),
        ("encoder_heldout9", 20261228),
        ("encoder_heldout10", 20261229),
        ("encoder_heldout11", 20261230),
        ("encoder_heldout12", 20261231),
        ("encoder_heldout13", 20270101),
        ("encoder_heldout14", 20270102),
        ("encoder_heldout15", 20270103),
        ("encoder_heldout16", 20270104),
        ("encoder_heldout17", 20270105),
        ("encoder_heldout18", 20270106),
        ("encoder_heldout19", 20270107),
        ("encoder_heldout20", 20270108),
        ("encoder_heldout21", 20270109),
        ("encoder_heldout22", 20270110),
        ("encoder_heldout23", 20270111),
        ("encoder_heldout24", 20270114),
        ("encoder_heldout25", 20270116),
        ("encoder_heldout26", 20270117),
        ("encoder_heldout27", 20270119),
        ("encoder_heldout28", 20270121),
        ("encoder_heldout29", 20270123),
        ("encoder_heldout30", 20270125),
        ("encoder_heldout31", 20270129),
        ("encoder_heldout32", 20270134),
        ("encoder_heldout33", 20270137),
        ("encoder_heldout34", 20270140),
        ("encoder_heldout35", 20270142),
        ("encoder_heldout36", 20270145),
        ("encoder_heldout37", 20270147),
        ("encoder_heldout38", 20270149),
        ("encoder_heldout39", 20270150),
        ("encoder_heldout40", 20270152),
        ("encoder_heldout41", 20270155),
        ("encoder_heldout42", 20270156),
        ("encoder_heldout43", 20270158),
        ("encoder_heldout44", 20270161),
        ("encoder_heldout45", 20270163),
        ("encoder_heldout46", 20270165),
        ("encoder_heldout47", 20270166),
        ("encoder_heldout48", 20270168),
        ("encoder_heldout49", 20270170),
        ("encoder_heldout50", 20270172),
        ("encoder_heldout51", 20270174),
        ("encoder_heldout52", 20270176),
        ("encoder_heldout53", 20270178),
        ("encoder_heldout54", 20270180),
        ("encoder_heldout55", 20270182),
        ("encoder_heldout56", 20270184),
        ("encoder_heldout57", 20270186),
        ("encoder_heldout58", 20270188),
        ("encoder_heldout59", 20270190),
        ("encoder_heldout60", 20270192),
        ("encoder_heldout61", 20270194),
        ("encoder_heldout62", 20270196),
        ("encoder_heldout63", 20270198),
    ],
)
def test_the_encoder_heldout_families_are_the_frozen_draws(name: str, seed: int) -> None:
    frozen = json.loads((ROOT / "tests" / "families" / f"{name}.json").read_text())
    assert_same_draw([c.as_dict() for c in draw_encoder_family(seed)], frozen)
    cases = load_family(name)
    assert all(c.sensor == "none" and c.edge_resolution_s == ENCODER_EDGE_RESOLUTION_S for c in cases)


def test_an_encoder_only_bench_run_has_no_angle_and_edges_on_the_timer(run_with_truth) -> None:  # type: ignore[no-untyped-def]
    case, rec = run_with_truth
    assert rec.angle_ref_rad is None
    t = rec.edges.time_s
    ticks = (t - rec.time_s[np.clip(np.searchsorted(rec.time_s, t) - 1, 0, None)]) / 1e-6
    assert np.allclose(ticks, np.round(ticks), atol=1e-6)  # on the 1 us grid of each sample


# -- targets and reconstruction --------------------------------------------------------------
def test_at_each_edge_target_the_true_angle_is_k_delta_minus_a(run_with_truth) -> None:  # type: ignore[no-untyped-def]
    case, rec = run_with_truth
    a = case.offset_over_resolution * DELTA
    tg = targets_from_edges(rec.edges, 1e-6)
    # the truth between samples: cubic through the samples (its own error ~1e-3 count)
    from scipy.interpolate import CubicSpline

    truth = CubicSpline(rec.time_s, rec.angle_true_rad)(tg.time_s)
    err = (truth - (tg.boundary * DELTA - a)) / DELTA
    # the timer's half tick at the peak speed, plus the interpolation
    speed = float(np.max(np.abs(np.gradient(rec.angle_true_rad, rec.time_s))))
    assert np.max(np.abs(err)) < 0.5e-6 * speed / DELTA + 5e-3


def test_count_targets_are_the_edges_within_their_sample(run_with_truth) -> None:  # type: ignore[no-untyped-def]
    case, rec = run_with_truth
    te = targets_from_edges(rec.edges, 1e-6)
    tc = targets_from_counts(rec.time_s, rec.encoder_counts)
    assert tc.source == "counts" and tc.resolution_s == pytest.approx(5e-5)
    # an up-and-down inside one sample leaves no count change: the count targets are the
    # edges less those pairs
    assert len(tc) <= len(te) and len(te) - len(tc) <= 0.02 * len(te)
    a = case.offset_over_resolution * DELTA
    truth = np.interp(tc.time_s, rec.time_s, rec.angle_true_rad)
    speed = float(np.max(np.abs(np.gradient(rec.angle_true_rad, rec.time_s))))
    assert np.max(np.abs(truth - (tc.boundary * DELTA - a))) <= 0.5 * 5e-5 * speed + 1e-3 * DELTA


def test_the_reconstruction_stays_within_a_count_of_the_truth(run_with_truth) -> None:  # type: ignore[no-untyped-def]
    case, rec = run_with_truth
    a = case.offset_over_resolution * DELTA
    q = reconstruct(targets_from_edges(rec.edges, 1e-6), rec.time_s, DELTA, a)
    assert np.max(np.abs(q - rec.angle_true_rad)) < DELTA
    assert np.sqrt(np.mean((q - rec.angle_true_rad) ** 2)) < 0.3 * DELTA


# -- the edge fit ------------------------------------------------------------------------------
def _problem(path: Path) -> tuple[EdgeProblem, object]:
    ds = load_dataset(path)
    prob = EdgeProblem.build(
        _asset_spec("hinge", ds.torque_per_volt), ds.time_s, ds.command_V, ds.targets, DELTA, ds.position
    )
    return prob, ds


def _blind_run(case: BenchCase, root: Path, name: str) -> Path:
    """The case simulated and saved as an encoder-only run (no true angle in the file)."""
    run_case(case).save(root / name)
    blind = load_run(root / f"{name}.csv")
    blind.angle_true_rad = None
    blind.save(root / f"{name}b")
    return root / f"{name}b.csv"


def _truth_model(case: BenchCase, a: float | None = None) -> EdgeModel:
    return EdgeModel(
        {
            "inertia_kg_m2": case.inertia_kg_m2,
            "viscous_Nm_s_per_rad": case.viscous_Nm_s_per_rad,
            "coulomb_Nm": case.coulomb_Nm,
            "torque_per_volt_Nm_per_V": case.torque_per_volt_Nm_per_V,
        },
        {},
        case.offset_over_resolution * DELTA if a is None else a,
    )


def _shares_start(
    case: BenchCase, inertia_share: float, viscous_share: float, coulomb_share: float
) -> EdgeModel:
    """A start with the inertia and friction as the given shares of the truth, a = Delta / 2."""
    return EdgeModel(
        {
            "inertia_kg_m2": inertia_share * case.inertia_kg_m2,
            "viscous_Nm_s_per_rad": viscous_share * case.viscous_Nm_s_per_rad,
            "coulomb_Nm": coulomb_share * case.coulomb_Nm,
            "torque_per_volt_Nm_per_V": case.torque_per_volt_Nm_per_V,
        },
        {},
        0.5 * DELTA,
    )


def _assert_the_plant(fit: EdgeFit, case: BenchCase, offset_counts: float, rms_counts: float) -> None:
    """The fitted plant is the truth: inertia within 1 %, Coulomb friction within 5 %,
    viscous friction within 20 %, the offset angle and the held-out rms as given."""
    o = fit.model.overrides
    assert o["inertia_kg_m2"] == pytest.approx(case.inertia_kg_m2, rel=0.01)
    assert o["coulomb_Nm"] == pytest.approx(case.coulomb_Nm, rel=0.05)
    assert o["viscous_Nm_s_per_rad"] == pytest.approx(case.viscous_Nm_s_per_rad, rel=0.2)
    assert abs(fit.model.offset_angle_rad - case.offset_over_resolution * DELTA) < offset_counts * DELTA
    assert fit.rms_held_out_counts < rms_counts


@pytest.fixture(scope="module")
def saved(run_with_truth, tmp_path_factory: pytest.TempPathFactory) -> Path:  # type: ignore[no-untyped-def]
    case, rec = run_with_truth
    root = tmp_path_factory.mktemp("enc")
    rec.angle_true_rad = rec.angle_true_rad  # kept for the tests above; calibration never reads it
    rec.save(root / "enc")
    blind = load_run(root / "enc.csv")
    blind.angle_true_rad = None
    blind.save(root / "blind")
    return root / "blind.csv"


def test_the_true_model_reproduces_the_edges(run_with_truth, saved: Path) -> None:  # type: ignore[no-untyped-def]
    """The shooting is exact where the model is: the true model's residual at the edge
    targets is the timer's half tick and the interpolation, far below a count."""
    case, _ = run_with_truth
    prob, _ = _problem(saved)
    r = residuals(prob, [_truth_model(case)], [prob.anchor, *prob.estimation], passes=2)
    assert np.sqrt(np.mean(r**2)) < 0.01
    # and a wrong offset angle shows in the anchor window (it carries a): 0.2 count off
    wrong = _truth_model(case, a=(case.offset_over_resolution + 0.2) * DELTA)
    r_bad = residuals(prob, [wrong], [prob.anchor])
    assert np.sqrt(np.mean(r_bad**2)) > 0.15


def test_the_edge_fit_recovers_the_plant_and_the_offset_angle(run_with_truth, saved: Path) -> None:  # type: ignore[no-untyped-def]
    """From a start 40 % off in inertia, 50 % in damping and friction, and a at Delta / 2."""
    case, _ = run_with_truth
    prob, ds = _problem(saved)
    start = _shares_start(case, 1.4, 0.5, 0.5)
    _assert_the_plant(fit_edges(prob, start), case, offset_counts=0.01, rms_counts=0.02)


def test_the_screen_places_an_effect_acting_in_part_of_the_run(tmp_path: Path) -> None:
    """A torque bias of a third of the friction, on from 0.45 to 0.8 s of a 1 s run: the
    screen (score test, each window's change restricted to spans of windows) predicts a
    far larger drop for it in a span than over the whole run, and the span brackets the
    true window to within the spacing of the screened windows."""
    from rosdrill.identify.encoder_calibration import screen

    case = _case(1.0)
    bias = 0.33 * case.coulomb_Nm
    hidden = {"torque_bias": {"torque_bias": bias}}
    case = replace(case, hidden=hidden, windows_s={"torque_bias": (0.45, 0.8)})
    prob, _ = _problem(_blind_run(case, tmp_path, "w"))
    starts = [prob.time_s[a] for a, _ in prob.estimation]
    spacing = float(np.max(np.diff(starts)))
    got = screen(prob, _truth_model(case), {"torque_bias": {"torque_bias": 0.1 * case.coulomb_Nm}}, DELTA)
    s = got["torque_bias"]
    assert s.span_s is not None
    assert s.drop > s.drop_whole + 0.1
    assert abs(s.span_s[0] - 0.45) < spacing and abs(s.span_s[1] - 0.8) < spacing


def test_the_screen_places_no_effect_in_one_window_alone(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A torque bias of half the friction, on for the last three quarters of one screened
    window only (10 ms of a 1 s run): to the screen, a misfit confined to one window looks
    like any effect confined to it, and that window's initial state is fitted on its own.
    Every windowed span covers at least `SPAN_MIN_IN` (2) screened windows, and a
    candidate that also acts in the neighbouring window is charged for it there: the
    bias screens well below its one-window drop (0.23 against 0.48 when written), and a
    Stribeck excess at its default velocity scale (the scan of others left out: at ten
    times that scale it acts as the bias does over two windows) falls back to its
    whole-run drop."""
    from rosdrill.identify import encoder_calibration as ec

    monkeypatch.setattr(ec, "STRIBECK_SPEED_FACTORS", ())
    case = _case(1.0)
    clean, _ = _problem(_blind_run(case, tmp_path, "c"))
    a, b = clean.estimation[len(clean.estimation) // 2]
    t0 = float(clean.time_s[a] + 0.25 * (clean.time_s[b - 1] - clean.time_s[a]))
    t1 = float(clean.time_s[b - 1])
    pulse = replace(
        case,
        hidden={"torque_bias": {"torque_bias": 0.5 * case.coulomb_Nm}},
        windows_s={"torque_bias": (t0, t1)},
    )
    prob, ds = _problem(_blind_run(pulse, tmp_path, "p"))
    assert prob.estimation == clean.estimation  # the pulse lies in that one window
    model = _truth_model(case)
    candidates = ec._screen_defaults(ds, model, {})  # type: ignore[arg-type]
    got = ec.screen(prob, model, candidates, DELTA)
    starts = [float(prob.time_s[w[0]]) for w in prob.estimation]
    for name, s in got.items():
        if s.span_s is not None:
            inside = sum(s.span_s[0] <= t < s.span_s[1] for t in starts)
            assert inside >= ec.SPAN_MIN_IN == 2, (name, s.span_s)
    monkeypatch.setattr(ec, "SPAN_MIN_IN", 1)
    alone = ec.screen(prob, model, candidates, DELTA)
    one = alone["torque_bias"]
    assert one.span_s is not None and sum(one.span_s[0] <= t < one.span_s[1] for t in starts) == 1
    assert got["torque_bias"].drop < one.drop - 0.15, (got["torque_bias"].drop, one.drop)
    assert got["stribeck_friction"].span_s is None and alone["stribeck_friction"].span_s is not None


def test_the_screen_scores_a_one_sided_effect_only_in_its_physical_direction() -> None:
    """The score gain is the drop of the sum of squares at the least-squares step along
    the residual change m, (m r0)^2 / (m m), with the step c = -(m r0)/(m m); for a
    delay, a lag, a Stribeck excess, a stiffness, a clip or a hysteresis only c > 0 is
    physical, and the gain of a change that would need c < 0 is zero."""
    from rosdrill.identify.encoder_calibration import ONE_SIDED, _gain, _step

    rng = np.random.default_rng(5)
    m = rng.normal(size=50)
    r0 = -0.3 * m + 0.1 * rng.normal(size=50)  # fitted best by c = +0.3 (plus noise)
    c = -float(m @ r0) / float(m @ m)
    assert _step(m, r0) == pytest.approx(c) and c > 0
    # the gain is what the step removes from the sum of squares, exactly
    assert _gain(m, r0, True) == pytest.approx(float(r0 @ r0) - float((r0 + c * m) @ (r0 + c * m)))
    assert _gain(m, r0, False) == _gain(m, r0, True)
    # the opposite change: the same gain two-sided, none one-sided
    assert _gain(-m, r0, False) == pytest.approx(_gain(m, r0, False))
    assert _gain(-m, r0, True) == 0.0 and _step(-m, r0) < 0
    assert {"input_delay", "motor_inductance", "stribeck_friction"} <= ONE_SIDED
    assert not {"torque_bias", "asymmetric_friction", "cogging_torque"} & ONE_SIDED


def test_a_candidate_start_moves_from_the_neutral_block_by_the_screens_step() -> None:
    from rosdrill.identify.encoder_calibration import STEP_BOUNDS, _scaled

    lag = _scaled("motor_inductance", {"electrical_time_constant": 4e-5}, 0.025)
    assert lag is not None
    assert lag["electrical_time_constant"] == pytest.approx(1e-12 + 0.025 * (4e-5 - 1e-12), rel=1e-12)
    # the keys without a neutral value (a Stribeck velocity scale, a window) are kept
    st = _scaled("stribeck_friction", {"stribeck": 2e-4, "stribeck_velocity": 1.5, "start_s": 0.2}, 0.5)
    assert st == {"stribeck": 1e-4, "stribeck_velocity": 1.5, "start_s": 0.2}
    # no other start: a clip's level, the block itself, a step out of bounds
    assert _scaled("command_saturation", {"saturation": 8.0}, 0.5) is None
    assert _scaled("input_delay", {"delay": 1e-5}, 1.0) is None
    assert _scaled("input_delay", {"delay": 1e-5}, 0.5 * STEP_BOUNDS[0]) is None
    assert _scaled("input_delay", {"delay": 1e-5}, 2 * STEP_BOUNDS[1]) is None


def test_the_asymmetric_friction_started_from_a_bias_is_that_bias_while_the_drill_moves() -> None:
    """`_asymmetric_from_bias`: the excess 2|b| on the side of b over a Coulomb level |b|
    lower gives, at every speed but 0, the friction and torque of the Coulomb level with
    the bias b (the library's own terms, either sign of b); a bias in part of the run,
    or none, gives no start."""
    from rosdrill.identify.encoder_calibration import _asymmetric_from_bias
    from rosdrill.identify.library import AsymmetricFriction, TorqueBias

    fc = 1.2e-3
    start = EdgeModel(
        {
            "inertia_kg_m2": 3e-7,
            "viscous_Nm_s_per_rad": 5e-6,
            "coulomb_Nm": fc,
            "torque_per_volt_Nm_per_V": 5e-3,
        },
        {},
        0.5 * DELTA,
    )
    v = np.array([-20.0, -1.0, -1e-4, 1e-4, 1.0, 20.0])
    for b in (3e-4, -4.5e-4):
        eq = _asymmetric_from_bias(start, {"torque_bias": {"torque_bias": b}})
        assert eq is not None
        plant, block = eq
        assert plant.overrides["coulomb_Nm"] == pytest.approx(fc - abs(b), rel=1e-12)
        assert start.overrides["coulomb_Nm"] == fc  # the start itself is left as it was
        coulomb = {k: block[k] for k in ("coulomb_extra_pos", "coulomb_extra_neg")}
        level = plant.overrides["coulomb_Nm"] + AsymmetricFriction().friction_level(v, coulomb)
        with_asym = -level * np.sign(v)
        with_bias = -fc * np.sign(v) + TorqueBias().torque(0.0, v, 0.0, {"torque_bias": b})
        np.testing.assert_allclose(with_asym, with_bias, rtol=0, atol=1e-15)
        assert block["viscous_extra_pos"] > 0  # a parameter at 0 is not moved by the fit
    assert (
        _asymmetric_from_bias(start, {"torque_bias": {"torque_bias": 3e-4, "start_s": 0.5, "end_s": 1.0}})
        is None
    )
    assert _asymmetric_from_bias(start, {"input_delay": {"delay": 1e-5}}) is None


def test_a_kept_level_and_its_twin_are_one_torque_while_the_drill_moves() -> None:
    """`_level_twin_start`, what the final model's look-alike check fits from: a bias b
    over the whole run swapped for an asymmetric friction, and an asymmetric friction
    swapped for a bias, give at every speed but 0 the Coulomb torque and bias of the
    model they replace (the library's own terms; the twin's one-sided viscous start
    aside, which acts with the speed). Over a window the Coulomb level stays and the
    window does too; an asymmetric friction without a side's excess gives no bias."""
    from rosdrill.identify.encoder_calibration import _level_twin_start
    from rosdrill.identify.library import AsymmetricFriction, TorqueBias

    fc = 1.2e-3
    plant = {
        "inertia_kg_m2": 3e-7,
        "viscous_Nm_s_per_rad": 5e-6,
        "coulomb_Nm": fc,
        "torque_per_volt_Nm_per_V": 5e-3,
    }
    v = np.array([-20.0, -1.0, -1e-9, 1e-9, 1.0, 20.0])

    def torque(model: EdgeModel) -> np.ndarray:
        out = -model.overrides["coulomb_Nm"] * np.sign(v)
        asym = model.effects.get("asymmetric_friction")
        if asym is not None:
            out = out - AsymmetricFriction().friction_level(v, asym) * np.sign(v)
        bias = model.effects.get("torque_bias")
        if bias is not None:
            out = out + TorqueBias().torque(0.0, v, 0.0, bias)
        return out

    for b in (3e-4, -4.5e-4):
        model = EdgeModel(dict(plant), {"torque_bias": {"torque_bias": b}}, 0.5 * DELTA)
        twin = _level_twin_start(model, "torque_bias")
        assert twin is not None and "torque_bias" not in twin.effects
        assert twin.overrides["coulomb_Nm"] == pytest.approx(fc - abs(b), rel=1e-12)
        np.testing.assert_allclose(torque(twin), torque(model), rtol=0, atol=1e-15)
        assert model.effects == {"torque_bias": {"torque_bias": b}}  # the model is left as it was
        for pos, neg in ((4e-4, 0.0), (0.0, 6e-4), (5e-4, 2e-4)):
            asym = {"coulomb_extra_pos": pos, "coulomb_extra_neg": neg, "viscous_extra_pos": 0.0}
            model = EdgeModel(dict(plant), {"asymmetric_friction": asym}, 0.5 * DELTA)
            twin = _level_twin_start(model, "asymmetric_friction")
            assert twin is not None and set(twin.effects) == {"torque_bias"}
            np.testing.assert_allclose(torque(twin), torque(model), rtol=0, atol=1e-15)
    window = {"start_s": 0.5, "end_s": 1.0}
    model = EdgeModel(dict(plant), {"torque_bias": {"torque_bias": 3e-4, **window}}, 0.5 * DELTA)
    twin = _level_twin_start(model, "torque_bias")
    assert twin is not None and twin.overrides["coulomb_Nm"] == fc
    assert {k: twin.effects["asymmetric_friction"][k] for k in window} == window
    even = {"coulomb_extra_pos": 3e-4, "coulomb_extra_neg": 3e-4, "viscous_extra_pos": 0.0}
    model = EdgeModel(dict(plant), {"asymmetric_friction": even}, 0.0)
    assert _level_twin_start(model, "asymmetric_friction") is None


def test_a_lag_is_fitted_from_the_delay_that_stood_in_for_it(tmp_path: Path) -> None:
    """A motor lag of 40 us (w tau = 0.11 at the 430 Hz line): a transport delay of the
    same time lags each line by the same phase to first order, so it explains part of
    what the lag does at the edges (about half here: 0.074 counts rms against the
    nominal model's 0.157), and a calibration can add the delay first. `_pair_fit` then
    fits the lag from the delay's model (tau = d): it lands within 10 % of the true
    time constant and below the delay's residual."""
    from rosdrill.identify.encoder_calibration import _pair_fit

    tau = 40e-6
    case = replace(_case(0.4), hidden={"motor_inductance": {"electrical_time_constant": tau}})
    prob, _ = _problem(_blind_run(case, tmp_path, "lag"))
    windows = [prob.anchor, *prob.estimation]

    def rms(effects: dict[str, dict[str, float]]) -> float:
        model = _truth_model(case)
        model.effects = effects
        return float(np.sqrt(np.mean(residuals(prob, [model], windows, passes=2) ** 2)))

    nominal, as_delay = rms({}), rms({"input_delay": {"delay": tau}})
    assert as_delay < 0.6 * nominal  # the premise of the pair
    delayed = _truth_model(case)
    delayed.effects = {"input_delay": {"delay": tau}}
    got = _pair_fit(prob, delayed, "input_delay", ["motor_inductance"], set())
    assert got is not None and got[0] == "motor_inductance"
    fit = got[1]
    assert fit.model.effects["motor_inductance"]["electrical_time_constant"] == pytest.approx(tau, rel=0.1)
    assert "input_delay" not in fit.model.effects
    assert fit.rms_estimation_counts < as_delay


def test_the_backward_pass_takes_out_an_effect_the_final_fit_does_not_need(
    run_with_truth, saved: Path, tmp_path: Path
) -> None:  # type: ignore[no-untyped-def]
    """`_prune` reads the add rule backwards: on the clean run, a torque bias fitted
    beside the true plant (it goes to about nothing) is taken out, the plant refitted
    from the final values; on a run with a 40 us motor lag, the lag stays (without it
    the held-out residual rises by far more than `KEEP_EDGE_DROP` of its value)."""
    from rosdrill.identify.encoder_calibration import KEEP_EDGE_DROP, _prune

    case, _ = run_with_truth
    prob, _ = _problem(saved)
    spurious = _truth_model(case)
    spurious.effects = {"torque_bias": {"torque_bias": 0.05 * case.coulomb_Nm}}
    fit = fit_edges(prob, spurious, coarse=False, staged=False, max_nfev=8)
    added, steps = ["torque_bias"], []
    got, removed = _prune(prob, fit, added, [], set(), steps)
    assert removed == ["torque_bias"] and added == [] and "torque_bias" not in got.model.effects
    assert steps[-1]["action"] == "removed"
    assert got.rms_held_out_counts < 0.02  # the plant alone explains the clean run
    assert got.model.overrides["inertia_kg_m2"] == pytest.approx(case.inertia_kg_m2, rel=0.01)

    tau = 40e-6
    lag_case = replace(_case(0.4), hidden={"motor_inductance": {"electrical_time_constant": tau}})
    lag_prob, _ = _problem(_blind_run(lag_case, tmp_path, "lag"))
    lagged = _truth_model(lag_case)
    lagged.effects = {"motor_inductance": {"electrical_time_constant": tau}}
    lag_fit = fit_edges(lag_prob, lagged, coarse=False, staged=False, max_nfev=8)
    added, steps = ["motor_inductance"], []
    kept, removed = _prune(lag_prob, lag_fit, added, [], set(), steps)
    assert removed == [] and added == ["motor_inductance"] and steps == []
    assert kept is lag_fit
    without = fit_edges(lag_prob, _truth_model(lag_case), coarse=False, staged=False, max_nfev=8)
    drop = without.rms_held_out_counts - lag_fit.rms_held_out_counts
    assert drop > 2 * KEEP_EDGE_DROP * without.rms_held_out_counts  # kept by a margin, not by a hair


def test_a_run_that_rests_most_of_the_time_is_fitted_on_its_moving_windows(
    saved: Path, tmp_path: Path
) -> None:
    """Step-and-hold under the PID: most 10 ms windows hold a set-point, their edges
    flickering at one boundary. The windows chosen are the moving ones first (every
    window visiting 2 or more boundaries is used), the holds fill up; a multisine run
    (every window moving) keeps the uniform choice."""
    from rosdrill.identify.edge_fit import MOVING_BOUNDARIES

    traj = {"kind": "step-hold", "levels_rad": [0.0, 6e-3, -4e-3, 9e-3, 1e-3], "hold_s": 0.2, "ramp_s": 0.008}
    case = _case(1.0, trajectory=traj)
    prob, ds = _problem(_blind_run(case, tmp_path, "s"))

    def visits(w: tuple[int, int]) -> int:
        return len(np.unique(ds.targets.boundary[prob.window_targets(*w)]))

    chosen = prob.estimation + prob.held_out
    moving = [w for w in chosen if visits(w) >= MOVING_BOUNDARIES]
    assert len(moving) >= 4  # the ramps (4 steps of 3-8 counts)
    n = len(ds.time_s)
    w = prob.estimation[0][1] - prob.estimation[0][0]
    every = [(a, min(a + w, n)) for a in range(prob.anchor[1], n, w)]
    every = [x for x in every if len(prob.window_targets(*x)) >= 6]
    assert sum(visits(x) >= MOVING_BOUNDARIES for x in every) == len(moving)  # none left out
    assert len(moving) < len(every) / 3
    # the multisine run of the other tests: every window moves, the choice is uniform
    from rosdrill.identify.edge_fit import MAX_FIT_WINDOWS, MAX_HELD_OUT_WINDOWS, _spread

    pm, dm = _problem(saved)
    nm = len(dm.time_s)
    rest = [(a, min(a + w, nm)) for a in range(pm.anchor[1], nm, w) if min(a + w, nm) - a >= w // 2]
    rest = [x for x in rest if len(pm.window_targets(*x)) >= 6]
    assert pm.held_out == _spread(rest[0::3], MAX_HELD_OUT_WINDOWS)
    assert pm.estimation == _spread([x for i, x in enumerate(rest) if i % 3], MAX_FIT_WINDOWS)


def test_identifiability_names_collinear_columns() -> None:
    """J w^2 - k: columns that are multiples of each other are named together, with the
    excitation that separates them; independent columns are determined."""
    rng = np.random.default_rng(0)
    base = rng.normal(size=(400, 2))
    jac = np.column_stack([base[:, 0], base[:, 1], -2.0 * base[:, 0]])
    names = ["inertia_kg_m2", "coulomb_Nm", "torsional_stiffness.stiffness"]
    fit = EdgeFit(EdgeModel({}, {}, 0.0), 1e-3, 1e-3, 1e-3, names, jac, np.ones(3), np.ones(3), {}, 0, 0.0)
    rep = identifiability(fit, None)  # type: ignore[arg-type]
    assert len(rep["undetermined"]) == 1
    u = rep["undetermined"][0]
    assert set(u["parameters"]) == {"inertia_kg_m2", "torsional_stiffness.stiffness"} and u["collinear"]
    assert "frequencies" in u["separate_with"]
    fit.jacobian = base @ np.array([[1.0, 0.0, 0.3], [0.0, 1.0, 0.5]]) + np.column_stack(
        [np.zeros(400), np.zeros(400), rng.normal(size=400)]
    )
    assert identifiability(fit, None)["undetermined"] == []  # type: ignore[arg-type]


def test_identifiability_judges_a_parameter_as_a_share_of_its_fitted_value_where_smaller() -> None:
    """A parameter the fit moved to 1/40 of its start (the Jacobian per unit of the start)
    is judged as a share of its fitted value: 1.96 sigma / s goes from 0.2 % of the start
    to 7.8 % of the value, over `MAX_RELATIVE_HALF_WIDTH`, and the direction is named.
    One moved to 40 times its start is judged as a share of its start, as before; the
    offset angle keeps its own scale (shares of a count) whatever its value."""
    from rosdrill.identify.identifiability import MAX_RELATIVE_HALF_WIDTH

    q, _ = np.linalg.qr(np.random.default_rng(1).normal(size=(400, 3)))
    names = ["inertia_kg_m2", "viscous_Nm_s_per_rad", "offset_angle_rad"]
    start = np.array([1e-7, 1e-4, DELTA])

    def judged(values: list[float]) -> dict[str, object]:
        fit = EdgeFit(EdgeModel({}, {}, 0.0), 1e-3, 1e-3, 1e-3, names, q, np.array(values), start, {}, 0, 0.0)
        return identifiability(fit, None)  # type: ignore[arg-type]

    at_start = judged([1e-7, 1e-4, DELTA])
    assert at_start["undetermined"] == [] and 1.96e-3 < MAX_RELATIVE_HALF_WIDTH
    below = judged([1e-7, 1e-4 / 40, 0.01 * DELTA])
    assert [u["parameters"] for u in below["undetermined"]] == [["viscous_Nm_s_per_rad"]]  # type: ignore[index]
    assert below["undetermined"][0]["relative_half_width"] == pytest.approx(1.96e-3 * 40)  # type: ignore[index]
    # the per-parameter half-widths are shares of the fitted values either way
    assert below["relative_half_width"]["viscous_Nm_s_per_rad"] == pytest.approx(1.96e-3 * 40)  # type: ignore[index]
    assert judged([4e-6, 4e-3, DELTA])["undetermined"] == []


# -- the CLI: bench-like runs, calibrate, excite, bad input -----------------------------------
def test_simulate_writes_encoder_only_and_multisine_runs(tmp_path: Path) -> None:
    (tmp_path / "m.toml").write_text(
        '[reference]\nkind = "multisine"\ncomponents = [[0.4, 40.0], [0.1, 300.0]]\n'
        "phases_deg = [0.0, 90.0]\n[loop]\nduration_s = 0.05\n[run]\nseed = 2\n"
    )
    res = rosdrill(
        "simulate", "--config", "m.toml", "--out", "o", "--rerun", "none", "--sensor", "none",
        "--edge-resolution-s", "1e-6", cwd=tmp_path,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    rec = load_run(tmp_path / "o" / "run.csv")
    assert rec.angle_true_rad is None and rec.angle_ref_rad is None and len(rec.edges) > 10
    t = rec.time_s
    want = np.radians(0.4) * np.sin(2 * np.pi * 40 * t)
    want += np.radians(0.1) * np.sin(2 * np.pi * 300 * t + np.pi / 2)
    assert rec.reference_rad is not None and np.max(np.abs(rec.reference_rad - want)) < 1e-12


def test_reference_kinds_bad_input_exit_2(tmp_path: Path) -> None:
    cases = {
        'kind = "square"': "reference.kind",
        'kind = "chirp"\nstart_hz = 10.0': "reference.end_hz",
        'kind = "multisine"\ncomponents = [[0.1]]': "reference.components",
        'kind = "step-hold"\nlevels_deg = [0.0]\nhold_s = 0.01\nramp_s = 0.02': "reference.ramp_s",
        "start_hz = 10.0": "reference.start_hz",
    }
    for body, field in cases.items():
        (tmp_path / "c.toml").write_text(f"[reference]\n{body}\n")
        res = rosdrill("simulate", "--config", "c.toml", "--out", "o", "--rerun", "none", cwd=tmp_path)
        assert res.returncode == 2 and field in res.stderr and len(res.stderr.strip().splitlines()) == 1, body
        assert not (tmp_path / "o").exists()


def test_excite_designs_a_well_conditioned_multisine_within_the_limits(tmp_path: Path) -> None:
    res = rosdrill("excite", "--out", "t.csv", "--toml", "t.toml", "--duration-s", "0.5", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    data = np.loadtxt(tmp_path / "t.csv", delimiter=",", skiprows=1)
    assert data.shape[1] == 4 and np.max(np.abs(data[:, 3])) <= 10.0
    assert np.ptp(data[:, 1]) <= math.radians(2.0) * (1 + 1e-9)
    exc = design(1.2e-6, 2e-5, 1.5e-3, 0.012, duration_s=0.5)
    assert exc.condition < 50 and exc.single_sine_condition > 1e10
    t, q, qd, qdd = exc.trajectory()
    assert condition_number(q, qd, qdd) == pytest.approx(exc.condition)
    assert np.allclose(data[:, 1], q)
    # the written reference runs: simulate takes the TOML as it is
    res = rosdrill("simulate", "--config", "t.toml", "--out", "o", "--rerun", "none", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    for args, field in (
        (["--max-volts", "20"], "--max-volts"),
        (["--lines", "1"], "--lines"),
        (["--f-min", "500", "--f-max", "100"], "--f-max"),
        (["--stroke-deg", "0.1"], "--stroke-deg"),
    ):
        res = rosdrill("excite", "--out", "u.csv", *args, cwd=tmp_path)
        assert res.returncode == 2 and field in res.stderr and len(res.stderr.strip().splitlines()) == 1, args
        assert not (tmp_path / "u.csv").exists()


def test_encoder_only_bad_input_gets_one_line_exit_2(saved: Path, tmp_path: Path) -> None:
    side = json.loads(saved.with_suffix(".json").read_text())
    csv, edges = saved.read_text(), saved.with_name("blind.edges.csv").read_text()
    for key in ("counts_per_rev", "torque_per_volt_Nm_per_V"):
        bad = {k: v for k, v in side.items() if k != key}
        (tmp_path / f"no_{key}.json").write_text(json.dumps(bad))
        (tmp_path / f"no_{key}.csv").write_text(csv)
        (tmp_path / f"no_{key}.edges.csv").write_text(edges)
        res = rosdrill("calibrate", f"no_{key}.csv", "--report", "rep", cwd=tmp_path)
        assert res.returncode == 2 and key in res.stderr and len(res.stderr.strip().splitlines()) == 1
    # an edges file that disagrees with the counts: one edge dropped
    lines = edges.splitlines()
    (tmp_path / "bad.json").write_text(json.dumps(side).replace("blind.edges.csv", "bad.edges.csv"))
    (tmp_path / "bad.csv").write_text(csv)
    (tmp_path / "bad.edges.csv").write_text("\n".join(lines[:10] + lines[11:]) + "\n")
    res = rosdrill("calibrate", "bad.csv", "--report", "rep", cwd=tmp_path)
    assert res.returncode == 2 and "edges" in res.stderr and len(res.stderr.strip().splitlines()) == 1
    res = rosdrill("calibrate", str(saved), "--fix", "mass=1", "--report", "rep", cwd=tmp_path)
    assert res.returncode == 2 and "--fix" in res.stderr
    assert not (tmp_path / "rep").exists()


def test_calibrate_an_encoder_only_run_from_the_cli(run_with_truth, saved: Path, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """The whole loop on a clean run: the plant and the offset angle within the issue's
    tolerances, nothing added, the encoder terms before and after in the report."""
    case, _ = run_with_truth
    res = rosdrill("calibrate", str(saved), "--report", "rep", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "encoder-only" in res.stdout
    rep = json.loads((tmp_path / "rep" / "report.json").read_text())
    p, e = rep["parameters"], rep["encoder_only"]
    assert p["inertia_kg_m2"] == pytest.approx(case.inertia_kg_m2, rel=0.05)
    assert p["viscous_Nm_s_per_rad"] == pytest.approx(case.viscous_Nm_s_per_rad, rel=0.2)
    assert p["coulomb_Nm"] == pytest.approx(case.coulomb_Nm, rel=0.1)
    assert abs(p["offset_angle_rad"] - case.offset_over_resolution * DELTA) < 0.02 * DELTA
    assert rep["effects_added"] == []
    for side in ("before", "after"):
        assert e[side]["edge_residual_rms_counts"] < 0.05
        assert e[side]["counts_agreement"] > 0.95
    # nothing was added at any step: the final model is the nominal one, and its terms
    # are the same figures (from the same window states)
    assert [s["action"] for s in e["steps"]] in (
        ["fitted"],
        ["fitted", "rejected"],
        ["fitted", "screened out"],
    )
    assert e["after"] == e["before"]
    assert (tmp_path / "rep" / "calibrated.toml").exists()


def test_the_papers_operating_case_gives_the_inertia_where_friction_is_known(tmp_path: Path) -> None:
    """The 500 Hz, 0.2 deg sine under the dwell-amplitude controller, 0.5 s, encoder only:
    with the friction held at its known values, the inertia within 5 % and the offset
    angle within 0.02 of a count."""
    (tmp_path / "op.toml").write_text(
        "[run]\nseed = 3\n[reference]\namplitude_deg = 0.2\nfrequency_hz = 500.0\n"
        '[loop]\nduration_s = 0.5\n[controller]\nname = "dwell-amplitude"\n'
    )
    res = rosdrill(
        "simulate", "--config", "op.toml", "--out", "run", "--name", "op", "--rerun", "none",
        "--sensor", "none", "--edge-resolution-s", "1e-6", cwd=tmp_path,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    side = json.loads((tmp_path / "run" / "op.json").read_text())
    truth, a = side["model"], side["offset_angle_rad"]
    res = rosdrill(
        "calibrate", "run/op.csv", "--report", "rep", "--no-simulate",
        "--fix", f"viscous_Nm_s_per_rad={truth['viscous_Nm_s_per_rad']}",
        "--fix", f"coulomb_Nm={truth['coulomb_Nm']}", cwd=tmp_path,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    rep = json.loads((tmp_path / "rep" / "report.json").read_text())
    p = rep["parameters"]
    assert p["inertia_kg_m2"] == pytest.approx(truth["inertia_kg_m2"], rel=0.05)
    assert abs(p["offset_angle_rad"] - a) < 0.02 * DELTA
    assert p["viscous_Nm_s_per_rad"] == truth["viscous_Nm_s_per_rad"]  # held, not fitted
    assert rep["encoder_only"]["fixed"]["coulomb_Nm"] == truth["coulomb_Nm"]


def test_a_model_mujoco_cannot_integrate_does_not_move_the_models_batched_with_it(
    saved: Path, capfd: pytest.CaptureFixture[str], caplog: pytest.LogCaptureFixture
) -> None:
    """MuJoCo resets the whole mjData where one drill's state goes NaN or huge, and every
    drill batched with it then runs on from rest: the true model came out 1.7 counts rms
    off beside one with a millionth of its inertia, against 0.06 alone. `residuals` splits
    such a call in halves down to the models that go unstable alone: the others' residuals
    are their own bit for bit, the unstable one's `UNSTABLE_COUNTS`, and the window states
    are as a call of several models leaves them. MuJoCo's warning goes to the log at
    DEBUG, not to its own line on stderr, and its handler is back after the call."""
    from rosdrill.identify.edge_fit import UNSTABLE_COUNTS, _Shooter

    prob, _ = _problem(saved)
    windows = [prob.anchor, *prob.estimation]
    good = EdgeModel(
        {
            "inertia_kg_m2": 8e-7,
            "viscous_Nm_s_per_rad": 2e-5,
            "coulomb_Nm": 1.2e-3,
            "torque_per_volt_Nm_per_V": 0.012,
        },
        {},
        0.4 * DELTA,
    )
    bad = EdgeModel(dict(good.overrides, inertia_kg_m2=8e-13), {}, 0.4 * DELTA)
    prob.states.clear()
    alone = residuals(prob, [good], windows)
    prob.states.clear()
    sh = _Shooter(prob, [good, bad, good])
    try:
        raw = sh.residuals(windows)
        assert sh.unstable  # the premise: MuJoCo warned, and the good ones were moved
        assert np.max(np.abs(raw[:, 0] - alone[:, 0])) > 0.5
    finally:
        sh.close()
    prob.states.clear()
    assert "WARNING: Nan, Inf or huge value" in capfd.readouterr().err  # the direct call: MuJoCo's line
    with caplog.at_level(logging.DEBUG, logger="rosdrill.identify.edge_fit"):
        got = residuals(prob, [good, bad, good], windows)
    assert "WARNING" not in "".join(capfd.readouterr())
    assert any("MuJoCo: Nan, Inf or huge value" in r.getMessage() for r in caplog.records)
    assert mujoco.get_mju_user_warning() is None
    assert prob.states == {}
    assert np.array_equal(got[:, 0], alone[:, 0]) and np.array_equal(got[:, 2], alone[:, 0])
    assert np.all(got[:, 1] == UNSTABLE_COUNTS)


def test_windows_side_by_side_are_the_windows_shot_one_at_a_time(
    saved: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The edge fit simulates a call's windows side by side, as the drills of one batched
    model stepped by two threads, each under its own window's staged command. Each window
    is the same simulation as on its own through the loop's hook (`Batch.start` and
    `run_fine`: the command stages primed sample by sample), with command stages,
    state-dependent terms and terms in part of the run (per-drill times). The angles agree
    bit for bit; the speeds to 1e-15 of their scale: PGS stops on all the friction rows of
    a model together, so a stuck rotor's speed (its 1e-18 rad/s residual) depends on how
    many drills share the model."""
    from rosdrill.identify.edge_fit import _Shooter

    monkeypatch.setenv("ROSDRILL_THREADS", "2")
    prob, _ = _problem(saved)
    base = {
        "inertia_kg_m2": 8e-7,
        "viscous_Nm_s_per_rad": 2e-5,
        "coulomb_Nm": 1.2e-3,
        "torque_per_volt_Nm_per_V": 0.012,
    }
    effects = {
        "input_delay": {"delay": 3.3e-5},
        "motor_inductance": {"electrical_time_constant": 2e-5},
        "command_saturation": {"saturation": 2.0, "start_s": 0.1, "end_s": 0.3},
        "stribeck_friction": {"stribeck": 3e-4, "stribeck_velocity": 0.5},
        "periodic_disturbance": {
            "disturbance": 2e-4,
            "disturbance_frequency": 37.0,
            "disturbance_phase": 0.2,
            "start_s": 0.15,
            "end_s": 0.35,
        },
    }
    models = [EdgeModel(dict(base, inertia_kg_m2=j), effects, 0.4 * DELTA) for j in (8e-7, 7e-7, 9e-7)]
    sh = _Shooter(prob, models)
    try:
        side = sh._run(prob.estimation)
        assert sh._batch(3 * len(models) * len(prob.estimation)).plant._pool is not None  # two threads
        for (a, b, q, w), (q0, v0) in zip(side, sh._starts(prob.estimation), strict=True):
            q1, w1 = sh._simulate(a, b, q0, v0)
            assert np.array_equal(q, q1), (a, b)
            np.testing.assert_allclose(w, w1, rtol=0, atol=1e-15 * np.max(np.abs(w1)))
    finally:
        sh.close()


def test_the_screens_stiffness_is_sized_by_torque_not_by_the_loops_chatter(tmp_path: Path) -> None:
    """A 13-533 Hz chirp under a PID that chatters on the encoder, with a torsional
    stiffness (the tenth encoder family's `torsional_stiffness-0`, seen): the command's
    spectrum peaks at the chatter (4 kHz), and the old default (5 % of the inertia's
    stiffness there) was 145 times the truth, where the screen's linearisation says
    nothing: it predicted a 5 % drop, and the residual at its least-squares step came out
    worse than without. The default sized by torque (0.3 of the friction at the rms angle)
    is 1.27 times the truth here; at the screen's step it is within 10 % of the truth and
    takes over 90 % off the rms residual, as the screen's drop of over 20 % says it
    should be kept."""
    from rosdrill.identify import encoder_calibration as ec

    case = next(c for c in load_family("encoder_heldout10") if c.name == "torsional_stiffness-0")
    prob, ds = _problem(_blind_run(case, tmp_path, "k"))
    model = _truth_model(case)
    k_true = case.hidden["torsional_stiffness"]["stiffness"]
    windows = [prob.anchor, *prob.estimation]
    before = float(np.sqrt(np.mean(residuals(prob, [model], windows) ** 2)))

    def screened(k: float) -> tuple[float, float, float]:
        block = {"stiffness": k, "neutral": 0.0}
        s = ec.screen(prob, model, {"torsional_stiffness": block}, DELTA)["torsional_stiffness"]
        at = ec._with_effect(model, "torsional_stiffness", {**block, "stiffness": s.step * k}, DELTA)
        after = float(np.sqrt(np.mean(residuals(prob, [at], windows) ** 2)))
        return s.drop, s.step * k, 1.0 - after / before

    k_new = ec._screen_defaults(ds, model, {})["torsional_stiffness"]["stiffness"]  # type: ignore[arg-type]
    o = model.overrides
    assert k_new == pytest.approx(0.3 * o["coulomb_Nm"] / np.sqrt(np.mean(ds.position**2)), rel=1e-12)  # type: ignore[attr-defined]
    drop, k_step, actual = screened(k_new)
    assert drop > 0.2 and actual > 0.9, (drop, actual)
    assert k_step == pytest.approx(k_true, rel=0.1)
    # the old default, for comparison: sized at the command's main frequency, the chatter
    u = ds.command_V - np.mean(ds.command_V)  # type: ignore[attr-defined]
    freqs = np.fft.rfftfreq(len(u), ds.dt)  # type: ignore[attr-defined]
    f_main = float(freqs[1 + int(np.argmax(np.abs(np.fft.rfft(u))[1:]))])
    assert f_main > 2000.0
    k_old = 0.05 * o["inertia_kg_m2"] * (2 * math.pi * f_main) ** 2
    assert k_old > 50 * k_true
    drop_old, _, actual_old = screened(k_old)
    assert drop_old < 0.1 and actual_old < 0.0, (drop_old, actual_old)


def test_fits_afresh_side_by_side_are_the_fits_one_after_another(
    run_with_truth, saved: Path, monkeypatch: pytest.MonkeyPatch
) -> None:  # type: ignore[no-untyped-def]
    """The candidates fitted afresh run side by side in forked workers (`fan_out`), each
    from the reconstruction's window states: the fits, the window states each ended
    with and the problem's states after are those of the same fits one after another,
    bit for bit (a bias from its grid and its default, and a stiffness: three fits).
    Each fit is cut to 3 evaluations without the coarse grid: what is compared is where
    the same fits end, not how far they get (the six full fits took 52-62 s in all)."""
    from rosdrill.identify import encoder_calibration as ec
    from rosdrill.scale import workers

    def short_fit(prob, first, **kw):  # type: ignore[no-untyped-def]
        return fit_edges(prob, first, **{**kw, "coarse": False, "max_nfev": 3})

    monkeypatch.setattr(ec, "fit_edges", short_fit)

    case, _ = run_with_truth
    start = _shares_start(case, 0.8, 0.5, 1.2)
    names = ["torque_bias", "torsional_stiffness"]
    monkeypatch.setenv("ROSDRILL_THREADS", "2")
    assert workers.fan_out_workers(3) == 2
    runs = []
    for way in ("side by side", "one after another"):
        if way == "one after another":
            monkeypatch.setattr(ec, "fan_out", lambda tasks: [task() for task in tasks])
        prob, ds = _problem(saved)
        fits = ec._fresh_fits(prob, start, ds, {}, names, DELTA, set())  # type: ignore[arg-type]
        runs.append((fits, dict(prob.states)))
    (a, states_a), (b, states_b) = runs
    assert states_a == states_b and states_a
    for name in names:
        fa, fb = a[name], b[name]
        assert (fa.rms_estimation_counts, fa.rms_held_out_counts) == (
            fb.rms_estimation_counts,
            fb.rms_held_out_counts,
        )
        assert fa.model == fb.model and fa.states == fb.states
        assert np.array_equal(fa.values, fb.values)


def _spring_fit(
    case: BenchCase, tmp_path: Path, name: str, stiffness: float
) -> tuple[EdgeProblem, object, EdgeFit]:
    """The case's run fitted with the true plant and a torsional stiffness (from ``stiffness``)."""
    prob, ds = _problem(_blind_run(case, tmp_path, name))
    model = _truth_model(case)
    model.effects = {"torsional_stiffness": {"stiffness": stiffness, "neutral": 0.0}}
    return prob, ds, fit_edges(prob, model, coarse=False, staged=False, max_nfev=8)


def test_a_cogging_period_longer_than_the_stroke_is_fitted_where_it_is_also_fit(tmp_path: Path) -> None:
    """The edge fit holds a cogging's period (`edge_fit.FIXED`) unless ``also_fit`` names it.
    From the true cogging with its period 18 % long (0.0225 rad against 0.019, about 1.7
    strokes of this multisine): held, the period stays where it started; freed, the fit
    ends within 2 % of the true period and below the held fit's held-out rms."""
    from rosdrill.identify.encoder_calibration import LONG_COGGING_FREE

    period, amp = 0.019, 1.5 * _case().coulomb_Nm
    cog = replace(_case(0.25), hidden={"cogging_torque": {"cogging": amp, "cogging_period": period}})
    prob, _ = _problem(_blind_run(cog, tmp_path, "cog"))
    start = _truth_model(cog)
    start.effects = {
        "cogging_torque": {"cogging": amp, "cogging_period": 0.0225, "cogging_phase": 2 * math.pi}
    }
    fits = {}
    for way, also in (("held", frozenset()), ("free", LONG_COGGING_FREE)):
        states = dict(prob.states)
        fits[way] = fit_edges(prob, start, coarse=False, staged=False, max_nfev=12, also_fit=also)
        prob.states.clear()
        prob.states.update(states)
    assert fits["held"].model.effects["cogging_torque"]["cogging_period"] == 0.0225
    assert fits["free"].model.effects["cogging_torque"]["cogging_period"] == pytest.approx(period, rel=0.02)
    assert fits["free"].rms_held_out_counts < fits["held"].rms_held_out_counts


@pytest.mark.long
def test_a_cogging_longer_than_the_stroke_replaces_the_spring_that_stood_in(tmp_path: Path) -> None:
    """A cogging of period 0.019 rad (about 1.7 strokes of this multisine) and 1.5 times the
    friction, fitted as a spring of the same slope at 0: `_long_cogging` screens a cogging
    in the spring's place over periods of one to five strokes and fits the best with its
    period free. The cogging (the truth) passes the add rule against the spring and
    replaces it, with its period within 5 % of the true one. On a run with a true spring
    of the same slope, the spring stays and the best cogging does not pass the add rule
    against it."""
    from rosdrill.identify.encoder_calibration import _enters, _long_cogging

    period, amp = 0.019, 1.5 * _case().coulomb_Nm
    slope = amp * 2 * math.pi / period
    cog = replace(_case(0.25), hidden={"cogging_torque": {"cogging": amp, "cogging_period": period}})
    prob, ds, fit = _spring_fit(cog, tmp_path, "cog", slope)
    sentences, tried, replaced, _ = _long_cogging(prob, ds, fit, ["torsional_stiffness"], set(), DELTA)  # type: ignore[arg-type]
    assert replaced is not None, tried
    out, into, trial = replaced
    assert (out, into) == ("torsional_stiffness", "cogging_torque") and sentences == []
    assert trial.model.effects["cogging_torque"]["cogging_period"] == pytest.approx(period, rel=0.05)
    (entry,) = tried
    assert entry["replaced"] and trial.rms_held_out_counts == entry["held_out_rms_counts_cogging"]
    assert _enters(fit.rms_held_out_counts, trial.rms_held_out_counts)
    assert fit.rms_held_out_counts < entry["held_out_rms_counts_without"]

    spring = replace(_case(0.25), hidden={"torsional_stiffness": {"stiffness": slope, "neutral": 0.0}})
    prob, ds, fit = _spring_fit(spring, tmp_path, "spring", slope)
    sentences, tried, replaced, _ = _long_cogging(prob, ds, fit, ["torsional_stiffness"], set(), DELTA)  # type: ignore[arg-type]
    assert replaced is None, tried
    assert not _enters(fit.rms_held_out_counts, tried[0].get("held_out_rms_counts_cogging", math.inf))

"""The simulated bench of issue 12: references, the PD + feed-forward law, the families,
the interleaved hold-out and rest detection."""

from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path

import numpy as np
import pytest

from rosdrill.identify.benchsim import BenchCase, make_reference, run_case
from rosdrill.identify.calibration import holdout_blocks
from rosdrill.identify.families import (
    COMPOSITION,
    FAMILY_DIR,
    LIBRARY_EFFECTS,
    OUTSIDE,
    draw_family,
    load_family,
)
from rosdrill.identify.signals import Processed, load_dataset
from rosdrill.io.errors import InputError
from rosdrill.sim.control import LoopContext, make_controller
from rosdrill.sim.reference import (
    ChirpReference,
    MultisineReference,
    RampedSineReference,
    StepHoldReference,
)
from tests.draws import assert_same_draw, differences

HELDOUT_SEED = 20261213
HELDOUT2_SEED = 20261214
HELDOUT3_SEED = 20261220  # frozen 2026-12-14, before this session's changes
HELDOUT4_SEED = 20261221  # frozen 2026-12-14, after heldout3's final figures
HELDOUT5_SEED = 20261222  # frozen 2026-12-17, after heldout4's final figures
HELDOUT6_SEED = 20261223  # frozen 2026-12-17 (second session), after heldout5's final figures
HELDOUT7_SEED = 20261225  # frozen 2026-12-17 (fourth session), before anything of it was tuned
HELDOUT8_SEED = 20270112  # frozen 2026-12-21, after heldout7 was measured once and before any tuning on it
HELDOUT9_SEED = 20270113  # frozen 2026-12-21, before heldout8 was run
HELDOUT10_SEED = 20270115  # frozen 2026-12-21 (second session), before heldout9 was run or anything tuned
HELDOUT11_SEED = 20270118  # frozen 2026-12-21 (third session), before heldout10 was run
HELDOUT12_SEED = 20270120  # frozen 2026-12-22, before heldout11 was run
HELDOUT13_SEED = 20270122  # frozen 2026-12-22 (second session), before heldout12 was run
HELDOUT14_SEED = 20270124  # frozen 2026-12-22 (second session), after heldout13 was measured once
HELDOUT15_SEED = 20270126  # frozen 2026-12-22 (third session), before heldout14 was run
HELDOUT16_SEED = 20270127  # frozen 2026-12-22 (third session), before heldout15 was run
HELDOUT17_SEED = 20270128  # frozen 2026-12-22 (third session), before heldout16 was run
HELDOUT18_SEED = 20270130  # frozen 2026-12-22 (fourth session), before heldout17 was run
HELDOUT19_SEED = 20270131  # frozen 2026-12-22 (fourth session), before heldout18 was run
HELDOUT20_SEED = 20270132  # frozen 2026-12-22 (fourth session), before heldout19 was run
HELDOUT21_SEED = 20270133  # frozen 2026-12-23, before heldout20 was run
HELDOUT22_SEED = 20270135  # frozen 2026-12-23, before heldout21 was run
HELDOUT23_SEED = 20270136  # frozen 2026-12-23, before heldout22 was run
HELDOUT24_SEED = 20270138  # frozen 2026-12-23, before heldout23 was run
HELDOUT25_SEED = 20270139  # frozen 2026-12-23, before heldout24 was run
HELDOUT26_SEED = 20270141  # frozen 2026-12-23, before heldout25 was run
HELDOUT27_SEED = 20270143  # frozen 2026-12-23, before heldout26 was run
HELDOUT28_SEED = 20270144  # frozen 2026-12-23 (second session), before heldout27 was run
HELDOUT29_SEED = 20270146  # frozen 2026-12-23 (second session), before heldout28 was run
HELDOUT30_SEED = 20270148  # frozen 2026-12-23 (third session), before heldout29 was run
HELDOUT31_SEED = 20270151  # frozen 2026-12-23 (third session), before heldout30 was run
HELDOUT32_SEED = 20270153  # frozen 2026-12-23 (fourth session), before heldout31 was run
HELDOUT33_SEED = 20270154  # frozen 2026-12-24, before heldout31 was run
HELDOUT34_SEED = 20270157  # frozen 2026-12-24 (second session), before heldout33 was run
HELDOUT35_SEED = 20270159  # frozen 2026-12-24 (second session), before heldout34 was run
HELDOUT36_SEED = 20270160  # frozen 2026-12-24 (third session), before heldout35 was run
HELDOUT37_SEED = 20270162  # frozen 2026-12-24 (third session), before heldout36 was run
HELDOUT38_SEED = 20270164  # frozen 2026-12-24 (fourth session), before heldout37 was run
HELDOUT39_SEED = 20270167  # frozen 2026-12-24 (fifth session), before heldout38 was run
HELDOUT40_SEED = 20270169  # frozen 2026-12-24 (fifth session), before heldout39 was run
HELDOUT41_SEED = 20270171  # frozen 2026-12-24 (sixth session), before heldout40 was run
HELDOUT42_SEED = 20270173  # frozen 2026-12-24 (seventh session), before heldout41 was run
HELDOUT43_SEED = 20270175  # frozen 2026-12-24 (eighth session), before heldout42 was run
HELDOUT44_SEED = 20270177  # frozen 2026-12-24 (ninth session), before heldout43 was run
HELDOUT45_SEED = 20270181  # frozen 2026-12-25 (eleventh session), before heldout44 was run
HELDOUT46_SEED = 20270183  # frozen 2026-12-25 (twelfth session), before heldout45 was run
HELDOUT47_SEED = 20270185  # frozen 2026-12-25 (twelfth session), before heldout46 was run
HELDOUT48_SEED = 20270187  # frozen 2026-12-25 (thirteenth session), before heldout47 was run
HELDOUT49_SEED = 20270189  # frozen 2026-12-25 (thirteenth session), after heldout48 was run
HELDOUT50_SEED = 20270191  # frozen 2026-12-25 (thirteenth session), after heldout49 was run
HELDOUT51_SEED = 20270193  # frozen 2026-12-25 (fourteenth session), after heldout50 was run
HELDOUT52_SEED = 20270195  # frozen 2026-12-25 (fourteenth session), after heldout51 was run
HELDOUT53_SEED = 20270197  # frozen 2026-12-25 (fifteenth session), before heldout52 was run
HELDOUT54_SEED = 20270199  # frozen 2026-12-25 (fifteenth session), after heldout52 was run
HELDOUT55_SEED = 20270201  # frozen 2026-12-25 (fifteenth session), after heldout53 was run
HELDOUT56_SEED = 20270203  # frozen 2026-12-25 (fifteenth session), after heldout54 was run
TUNING_SEED = 7


def test_chirp_sweeps_its_instantaneous_frequency_logarithmically() -> None:
    ref = ChirpReference(1e-3, 10.0, 500.0, 2.0)
    for t in (0.0, 0.5, 1.0, 1.7):
        h = 1e-7
        f_inst = (ref.phase_rad(t + h) - ref.phase_rad(t - h if t > 0 else t)) / (
            2 * math.pi * (2 * h if t > 0 else h)
        )
        assert f_inst == pytest.approx(10.0 * 50.0 ** (t / 2.0), rel=1e-5)
    assert ref(0.0) == 0.0
    # after the sweep it stays at the end frequency
    f_after = (ref.phase_rad(2.5 + 1e-6) - ref.phase_rad(2.5)) / (2 * math.pi * 1e-6)
    assert f_after == pytest.approx(500.0, rel=1e-6)


def test_step_hold_holds_each_level_and_ramps_between_them() -> None:
    ref = StepHoldReference((0.0, 2e-3, -1e-3), 0.1, 0.01)
    assert ref(0.05) == 0.0
    assert ref(0.1) == pytest.approx(0.0)  # the ramp starts at the old level
    assert ref(0.105) == pytest.approx(1e-3)  # half-way: raised cosine
    assert ref(0.15) == 2e-3 and ref(0.5) == -1e-3
    with pytest.raises(InputError, match="ramp_s"):
        StepHoldReference((0.0, 1.0), 0.1, 0.2)


def test_ramped_sine_and_faded_multisine() -> None:
    ref = RampedSineReference(1e-3, 3e-3, 500.0, 1.0)
    t = 0.5 + 0.25 / 500.0  # a crest of the 500 Hz line, half-way up the ramp
    assert ref(t) == pytest.approx(2e-3 + 2e-3 * 0.25 / 500.0, rel=1e-9)
    ms = MultisineReference(((1e-3, 7.0), (5e-4, 130.0)), 0, (0.3, 1.1), 0.05)
    assert ms(0.0) == 0.0
    full = 1e-3 * math.sin(2 * math.pi * 7 * 0.2 + 0.3) + 5e-4 * math.sin(2 * math.pi * 130 * 0.2 + 1.1)
    assert ms(0.2) == pytest.approx(full, rel=1e-12)
    assert ms(0.025) == pytest.approx(
        0.5
        * (1e-3 * math.sin(2 * math.pi * 7 * 0.025 + 0.3) + 5e-4 * math.sin(2 * math.pi * 130 * 0.025 + 1.1))
    )
    assert make_reference(ms.describe()) == ms


def test_pd_feedforward_is_the_inverse_model_of_the_set_point() -> None:
    law = make_controller(
        "pd-feedforward",
        kp_V_per_rad=0.0,
        kd_V_s_per_rad=0.0,
        inertia_kg_m2=2e-6,
        viscous_Nm_s_per_rad=1e-5,
        coulomb_Nm=1e-3,
        torque_per_volt_Nm_per_V=0.01,
    )
    ts = 5e-5
    law.reset(LoopContext(ts, 1e-3, 10.0, 1e-3, 100.0))
    r = [1e-3 * math.sin(2 * math.pi * 100 * k * ts) for k in range(5)]
    out = [law.step(k * ts, 0.0, r[k], None) for k in range(5)]
    k = 4
    rate = (r[k] - r[k - 1]) / ts
    accel = (r[k] - 2 * r[k - 1] + r[k - 2]) / ts**2
    assert out[k] == pytest.approx((2e-6 * accel + 1e-5 * rate + 1e-3) / 0.01, rel=1e-12)


def test_the_frozen_draw_check_sees_a_changed_generator_and_not_an_ulp() -> None:
    frozen = json.loads((FAMILY_DIR / "heldout.json").read_text())
    # another seed is another family: caught in the first digits
    assert differences([c.as_dict() for c in draw_family(HELDOUT_SEED + 1)], frozen)

    # one ulp on every drawn float (another CPU's rounding) is the same family; a zero is
    # a constant of the generator, exact on any CPU
    def ulp_up(x: str) -> float:
        return math.nextafter(float(x), math.inf) if float(x) != 0.0 else 0.0

    nudged = json.loads(json.dumps(frozen), parse_float=ulp_up)
    assert nudged != frozen and not differences(nudged, frozen)
    # a renamed effect or a changed integer is caught exactly
    renamed = json.loads(json.dumps(frozen).replace('"torque_bias"', '"torque_bias_x"', 1))
    assert differences(renamed, frozen)


def test_heldout_family_is_frozen_and_has_the_composition_issue_12_asks() -> None:
    cases = load_family("heldout")
    frozen = json.loads((FAMILY_DIR / "heldout.json").read_text())
    # the generator still draws exactly the frozen file (a change to it shows here)
    assert_same_draw([c.as_dict() for c in draw_family(HELDOUT_SEED)], frozen)
    assert len(cases) >= 48
    clean = [c for c in cases if not c.hidden and c.outside is None]
    one = [c for c in cases if len(c.hidden) == 1]
    two = [c for c in cases if len(c.hidden) == 2]
    outside = [c for c in cases if c.outside is not None]
    assert len(clean) >= 8 and len(two) >= 6 and len(outside) >= 3
    for e in LIBRARY_EFFECTS:
        assert sum(1 for c in one if e in c.hidden) >= 3, e
    assert {c.outside for c in outside} == set(OUTSIDE)
    # the spans issue 12 names
    assert {c.trajectory["kind"] for c in cases} == {"chirp", "multisine", "step-hold", "ramped-sine"}
    assert {c.controller for c in cases} == {"pd-ff", "pid", "pid-chatter"}
    j = [c.inertia_kg_m2 for c in cases]
    kt = [c.torque_per_volt_Nm_per_V for c in cases]
    assert min(j) >= 1e-7 and max(j) <= 1e-6 and max(j) / min(j) > 5
    assert min(kt) >= 1e-3 and max(kt) <= 1.2e-2
    assert max(c.noise_rad for c in cases) <= 5e-6
    assert any(c.windows_s for c in cases)
    # the later held-out families are frozen too: the second before the first one's
    # changes, the third before the changes after the second's figures, and so on
    later = {
        "heldout2": HELDOUT2_SEED,
        "heldout3": HELDOUT3_SEED,
        "heldout4": HELDOUT4_SEED,
        "heldout5": HELDOUT5_SEED,
        "heldout6": HELDOUT6_SEED,
        "heldout7": HELDOUT7_SEED,
        "heldout8": HELDOUT8_SEED,
        "heldout9": HELDOUT9_SEED,
        "heldout10": HELDOUT10_SEED,
        "heldout11": HELDOUT11_SEED,
        "heldout12": HELDOUT12_SEED,
        "heldout13": HELDOUT13_SEED,
        "heldout14": HELDOUT14_SEED,
        "heldout15": HELDOUT15_SEED,
        "heldout16": HELDOUT16_SEED,
        "heldout17": HELDOUT17_SEED,
        "heldout18": HELDOUT18_SEED,
        "heldout19": HELDOUT19_SEED,
        "heldout20": HELDOUT20_SEED,
        "heldout21": HELDOUT21_SEED,
        "heldout22": HELDOUT22_SEED,
        "heldout23": HELDOUT23_SEED,
        "heldout24": HELDOUT24_SEED,
        "heldout25": HELDOUT25_SEED,
        "heldout26": HELDOUT26_SEED,
        "heldout27": HELDOUT27_SEED,
        "heldout28": HELDOUT28_SEED,
        "heldout29": HELDOUT29_SEED,
        "heldout30": HELDOUT30_SEED,
        "heldout31": HELDOUT31_SEED,
        "heldout32": HELDOUT32_SEED,
        "heldout33": HELDOUT33_SEED,
        "heldout34": HELDOUT34_SEED,
        "heldout35": HELDOUT35_SEED,
        "heldout36": HELDOUT36_SEED,
        "heldout37": HELDOUT37_SEED,
        "heldout38": HELDOUT38_SEED,
        "heldout39": HELDOUT39_SEED,
        "heldout40": HELDOUT40_SEED,
        "heldout41": HELDOUT41_SEED,
        "heldout42": HELDOUT42_SEED,
        "heldout43": HELDOUT43_SEED,
        "heldout44": HELDOUT44_SEED,
        "heldout45": HELDOUT45_SEED,
        "heldout46": HELDOUT46_SEED,
        "heldout47": HELDOUT47_SEED,
        "heldout48": HELDOUT48_SEED,
        "heldout49": HELDOUT49_SEED,
        "heldout50": HELDOUT50_SEED,
        "heldout51": HELDOUT51_SEED,
        "heldout52": HELDOUT52_SEED,
        "heldout53": HELDOUT53_SEED,
        "heldout54": HELDOUT54_SEED,
        "heldout55": HELDOUT55_SEED,
        "heldout56": HELDOUT56_SEED,
    }
    for name, seed in later.items():
        later_frozen = json.loads((FAMILY_DIR / f"{name}.json").read_text())
        assert_same_draw([c.as_dict() for c in draw_family(seed)], later_frozen, name)
    # the tuning family is another draw: no case in common
    tuning = {json.dumps(c.as_dict()["trajectory"], sort_keys=True) for c in load_family("tuning")}
    assert not tuning & {json.dumps(c.as_dict()["trajectory"], sort_keys=True) for c in cases}
    assert sum(COMPOSITION.values()) > 0


def test_holdout_blocks_span_the_whole_run() -> None:
    n = 3980
    held, guard = holdout_blocks(n, 0.3)
    assert held.mean() == pytest.approx(0.3, abs=0.01)
    # every fifth of the run holds out between 15 % and 45 % of its samples
    for part in np.array_split(held, 5):
        assert 0.15 <= part.mean() <= 0.45
    # the guard sits at the boundaries only
    boundaries = np.flatnonzero(np.diff(held.astype(int)) != 0)
    assert guard.sum() <= 4 * len(boundaries)
    assert all(guard[b] or guard[b + 1] for b in boundaries)


def test_a_step_hold_run_rests_where_the_set_point_holds() -> None:
    """Rest detection on a clean step-and-hold run: the holds are rest, the moves are not;
    on the 500 Hz sine nothing is rest (a turnaround is not a stop)."""

    step = BenchCase(
        "step",
        3,
        {"kind": "step-hold", "levels_rad": [0.0, 0.012, -0.006, 0.01], "hold_s": 0.12, "ramp_s": 0.006},
        controller="pid",
        duration_s=0.48,
    )
    sine = BenchCase(
        "sine",
        3,
        {
            "kind": "ramped-sine",
            "start_amplitude_rad": 1e-3,
            "end_amplitude_rad": 3.5e-3,
            "frequency_hz": 500.0,
            "duration_s": 0.48,
        },
        duration_s=0.48,
    )
    shares = {}
    for case in (step, sine):
        rec = run_case(case, truth=True)
        with tempfile.TemporaryDirectory() as d:
            rec.save(Path(d) / case.name)
            p = Processed(load_dataset(Path(d) / f"{case.name}.csv"))
        assert rec.angle_true_rad is not None
        # truly stuck: the simulated rotor's speed below 1e-3 rad/s (its friction creep)
        stuck = p.dec((np.abs(np.gradient(rec.angle_true_rad, rec.time_s)) < 1e-3).astype(float))
        rest = p.rest_mask()
        shares[case.name] = rest.mean()
        # what is stuck in truth is marked (rest, or a sign too unsure to use)
        assert stuck[~rest].mean() < 0.02
        if case.name == "step":
            assert stuck[rest].mean() > 0.5  # and most of what is marked is stuck
    assert shares["step"] > 0.2
    assert shares["sine"] < 0.02


def test_the_chains_decimation_is_scipys_with_the_filter_designed_once() -> None:
    from types import SimpleNamespace

    from scipy import signal

    x = np.random.default_rng(3).standard_normal(4000)
    chain = SimpleNamespace(decimation=10, trim=7)
    ours = Processed.dec(chain, x)  # type: ignore[arg-type]
    assert np.array_equal(ours, signal.decimate(x, 10, ftype="iir", zero_phase=True)[7:-7])


def test_a_bench_run_on_the_assets_own_physics_variant_is_the_same_run() -> None:
    """`run_case(model=...)`: the asset as a `physics_variant` at its own step gives the
    run of the asset bit for bit; a finer step gives another run; a case with a second
    mode, which edits the asset itself, refuses a model of its own by name."""
    from rosdrill.sim.plant import physics_variant

    case = BenchCase(
        "v",
        5,
        {
            "kind": "ramped-sine",
            "start_amplitude_rad": 1e-3,
            "end_amplitude_rad": 3e-3,
            "frequency_hz": 500.0,
            "duration_s": 0.05,
        },
        duration_s=0.05,
    )
    plain = run_case(case)
    same = run_case(case, model=physics_variant(2.5e-5))
    np.testing.assert_array_equal(same.command_V, plain.command_V)
    np.testing.assert_array_equal(same.angle_ref_rad, plain.angle_ref_rad)
    fine = run_case(case, model=physics_variant(5e-6))
    assert not np.array_equal(fine.command_V, plain.command_V)
    with pytest.raises(InputError, match="^model"):
        run_case(
            BenchCase("m", 5, case.trajectory, outside="second_mode", duration_s=0.05),
            model=physics_variant(2.5e-5),
        )
    # physics_step_s: the same physics_variant, by its step; a second mode takes it too
    by_step = run_case(case, physics_step_s=5e-6)
    np.testing.assert_array_equal(by_step.command_V, fine.command_V)
    assert by_step.metadata["physics_step_s"] == 5e-6 and "physics_step_s" not in plain.metadata
    mode = BenchCase("m", 5, case.trajectory, outside="second_mode", duration_s=0.05)
    assert not np.array_equal(run_case(mode, physics_step_s=5e-6).command_V, run_case(mode).command_V)
    for bad in (0.0, -1e-6, 1e-4, math.nan, "fast", True):
        with pytest.raises(InputError, match=r"^physics_step_s: .*\(0, 5e-05\]"):
            run_case(case, physics_step_s=bad)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="^physics_step_s: .*left out where a model is given"):
        run_case(case, model=physics_variant(5e-6), physics_step_s=5e-6)


@pytest.mark.parametrize("controller, seeds", [("pid", (1,)), ("pd-ff", (1, 2, 3, 4, 5))])
def test_a_finer_bench_step_follows_the_exact_coulomb_plant_closer(
    controller: str, seeds: tuple[int, ...]
) -> None:
    """MuJoCo's friction reverses about one physics step early (the asset's README), and
    over 20 cycles of the 500 Hz ramped sine the early reversals add up: replayed on the
    exact held-input solution of J q'' + b q' + Fc sgn(q') = kt u with true stick
    (`zoh_coulomb_response`, closed form per interval, for the run's own command), the
    bench run at the asset's 2.5e-5 s is 5-19 % of the angle's rms off (measured on these
    seeds), at 5e-6 s (`physics_step_s`) 1.3-4.7 %: at least 2 times closer on each."""
    from tests.reference_models import zoh_coulomb_response

    for seed in seeds:
        case = BenchCase(
            "lead",
            seed,
            {
                "kind": "ramped-sine",
                "start_amplitude_rad": 1e-3,
                "end_amplitude_rad": 3e-3,
                "frequency_hz": 500.0,
                "duration_s": 0.04,
            },
            duration_s=0.04,
            noise_rad=0.0,
            controller=controller,
        )
        off = []
        for step in (None, 5e-6):
            rec = run_case(case, truth=True, physics_step_s=step)
            assert rec.angle_true_rad is not None
            exact = zoh_coulomb_response(
                rec.command_V,
                rec.sample_period_s,
                case.inertia_kg_m2,
                case.viscous_Nm_s_per_rad,
                case.coulomb_Nm,
                case.torque_per_volt_Nm_per_V,
            )[:-1]
            off.append(float(np.sqrt(np.mean((rec.angle_true_rad - exact) ** 2) / np.mean(exact**2))))
        assert off[1] < 0.06, (seed, off)
        assert off[0] > 2 * off[1], (seed, off)


def test_the_summary_leaves_out_a_torque_ratio_it_did_not_measure() -> None:
    """Without clean twins (``--no-twins``) no row has a torque ratio, and the summary
    does not print a 0 of N for it; among rows with ratios, one without counts as a
    miss (its twin refused)."""
    from rosdrill.identify.scoring import summarise

    def row(ratio: float) -> dict[str, object]:
        return {
            "group": "one",
            "added": ["torque_bias"],
            "all_named": True,
            "spurious": [],
            "unexplained": False,
            "inertia_error_pct": 1.0,
            "error_ratio": ratio,
        }

    labels = [t[0] for t in summarise([row(math.nan), row(math.nan)])]
    assert "torque error <= 1.5 x clean twin" not in labels and "inertia within 5 %" in labels
    ratio = {t[0]: t[1:3] for t in summarise([row(1.2), row(math.nan), row(2.0)])}
    assert ratio["torque error <= 1.5 x clean twin"] == (1, 3)

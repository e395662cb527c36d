"""The adaptive controllers: convergence on the nominal plant, no chatter, Monte Carlo CLI."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from controllers.adaptive import AdaptiveSteps
from controllers.dwell import DwellAmplitude
from controllers.turnarounds import TurnaroundTracker
from rosdrill.analysis.descriptors import describe
from rosdrill.analysis.outcome import judge
from rosdrill.io.errors import InputError
from rosdrill.io.record import EdgeEvents
from rosdrill.scale.montecarlo import MonteCarloSettings, run_trial
from rosdrill.sim.control import LoopContext, make_controller
from rosdrill.sim.encoder import Encoder
from rosdrill.sim.loop import SinusoidReference, run_closed_loop
from rosdrill.sim.plant import MujocoPlant, physics_variant

DELTA = 2 * math.pi / 4000
AMP = math.radians(0.2)
CTX = LoopContext(5e-5, DELTA, 10.0, AMP, 500.0)


class WithDisturbance:
    """Adds a torque disturbance (as a command offset) during [t_on, t_off)."""

    def __init__(self, inner, t_on: float, t_off: float, extra_V: float) -> None:  # type: ignore[no-untyped-def]
        self.inner, self.t_on, self.t_off, self.extra_V = inner, t_on, t_off, extra_V

    def reset(self, context: LoopContext) -> None:
        self.inner.reset(context)

    def step(
        self, time_s: float, measured_angle_rad: float, reference_rad: float, edges: EdgeEvents
    ) -> float:
        u = self.inner.step(time_s, measured_angle_rad, reference_rad, edges)
        return u + (self.extra_V if self.t_on <= time_s < self.t_off else 0.0)


def run(controller, a_frac: float, duration_s: float = 0.2):  # type: ignore[no-untyped-def]
    rec = run_closed_loop(
        MujocoPlant(),
        Encoder(4000, a_frac * DELTA),
        controller,
        SinusoidReference(AMP, 500.0),
        duration_s=duration_s,
    )
    return rec, describe(rec, 500.0).cycles


def test_turnaround_tracker_reads_dwell_times() -> None:
    tr = TurnaroundTracker()
    # up 0->1 at 1, 1->2 at 2, down 2->1 at 4 (top dwell 2), 1->0, 0->-1 at 7, -1->-2 at 8,
    # up at 11 (bottom dwell 3)
    ev = EdgeEvents(
        np.array([1.0, 2, 4, 6, 7, 8, 11, 12]),
        np.array([1, 2, 1, 0, -1, -2, -1, 0]),
        np.array([1, 1, -1, -1, -1, -1, 1, 1]),
    )
    (cyc,) = tr.update(ev)
    assert (cyc.counts_top, cyc.counts_bottom, cyc.w1_s, cyc.w2_s) == (2, -2, 1.0, 1.5)


@pytest.mark.parametrize("a_frac", [0.15, 0.5, 0.85])
def test_adaptive_steps_converges_to_a_symmetric_four_step_reading(a_frac: float) -> None:
    ctl = AdaptiveSteps()
    rec, cycles = run(ctl, a_frac)
    assert ctl.locked
    last = cycles[-20:]
    assert all(c.values["counts_max"] == 2 and c.values["counts_min"] == -2 for c in last)
    a12 = np.mean([c.values["a12_true_rad"] for c in last])
    assert 3 * DELTA < a12 < 5 * DELTA  # eq. (6): all the reading guarantees
    assert rec.metadata["mujoco_warnings"] == {}


@pytest.mark.parametrize("a_frac", [0.15, 0.5, 0.85])
def test_dwell_amplitude_reaches_the_desired_stroke_and_zero_bias_error(a_frac: float) -> None:
    ctl = DwellAmplitude()
    _, cycles = run(ctl, a_frac)
    last = cycles[-20:]
    a12 = np.mean([c.values["a12_true_rad"] for c in last])
    eb = np.mean([c.values["bias_error_true_rad"] for c in last])
    assert abs(a12 - 2 * AMP) / (2 * AMP) < 0.02
    assert abs(eb) < 0.1 * DELTA
    # The reconstruction it regulates reads the stroke within its stated bias (< 2 %).
    a12_hat = np.mean([c.values["a12_reconstructed_rad"] for c in last])
    assert a12_hat == pytest.approx(2 * AMP, rel=0.01)


def test_adaptive_steps_holds_its_gain_through_a_lost_step() -> None:
    """A one-cycle disturbance makes the reading lose a step; the locked gain stays."""
    inner = AdaptiveSteps()
    ctl = WithDisturbance(inner, 0.150, 0.152, -1.5)
    _, cycles = run(ctl, 0.5, duration_s=0.2)
    hist = inner.history
    before = [h for h in hist if h[0] < 0.150]
    assert before[-1][4], "locked before the disturbance"
    disturbed = [c for c in cycles if 0.150 <= c.t_start_s < 0.156]
    assert any(
        c.values["counts_max"] - c.values["counts_min"] != 4 or not c.values["symmetric"] for c in disturbed
    )
    assert inner.locked
    assert {h[3] for h in hist if h[0] >= 0.150} == {before[-1][3]}


def test_adaptive_steps_decision_rule_is_bisection_without_windup() -> None:
    ctl = AdaptiveSteps(initial_gain=1.0, initial_step=0.2, min_step=0.05, settle_cycles=1, k_max=1.5)
    ctl.reset(CTX)
    gains = []
    for cmax, cmin in [(1, -1)] * 6 + [(3, -3), (1, -1), (3, -3)]:  # too small, then straddling
        ctl._cmax, ctl._cmin = cmax, cmin
        ctl._judge(0.0)
        gains.append(ctl.gain)
    assert max(gains) <= 1.5  # clamped: no wind-up past k_max
    steps = np.abs(np.diff(np.log([g for g in gains if g])))
    assert steps[steps > 0][-1] < 0.2  # reversals halved the step


def test_dwell_amplitude_update_is_bounded_when_a_step_is_lost() -> None:
    """A cycle reading 3 counts instead of 4 gives a valid A12 estimate: the gain moves
    by at most gamma * 0.2 in log, and not at all if that cycle's stroke is right."""
    ctl = DwellAmplitude()
    ctl.reset(CTX)
    omega = 2 * math.pi * 500.0
    # A stroke of exactly 2 A_d read as 3 counts (top 2, bottom 0): w from eq. (4) with m = 3.
    a12 = 2 * AMP
    c = 2 * DELTA / a12  # cos w1 + cos w2 = 2 (m - 1) delta / A12
    w = math.acos(c / 2) / omega
    t0 = 0.05
    ev = EdgeEvents(
        np.array([t0, t0 + 2 * w, t0 + 1e-3, t0 + 1e-3 + 2 * w]),
        np.array([2, 1, 0, 1]),
        np.array([1, -1, -1, 1]),
    )
    ctl._adapt(ev, t0 + 2e-3)
    assert ctl.gain == pytest.approx(1.0, abs=1e-9)
    # A wildly wrong estimate moves the log-gain by at most gamma * 0.2.
    ctl._adapt(
        EdgeEvents(
            np.array([0.1, 0.1001, 0.101, 0.1011]), np.array([2, 1, -2, -1]), np.array([1, -1, -1, 1])
        ),
        0.102,
    )
    assert abs(math.log(ctl.gain)) <= ctl.gamma_amplitude * 0.2 + 1e-12


def test_controllers_are_registered_by_name() -> None:
    assert isinstance(make_controller("adaptive-steps", n_steps=3), AdaptiveSteps)
    assert isinstance(make_controller("dwell-amplitude"), DwellAmplitude)


def test_montecarlo_trial_is_seeded_and_independent_of_order() -> None:
    s = MonteCarloSettings("pid", duration_s=0.04, judge_cycles=5)
    a = run_trial(s, 7, 3)
    b = run_trial(s, 7, 3)
    c = run_trial(s, 7, 4)
    for key in ("offset_angle_rad", "a12_rad", "bias_rad", "stroke_error"):
        assert a[key] == b[key]
    assert a["offset_angle_rad"] != c["offset_angle_rad"]
    assert 0.8 <= a["inertia_kg_m2_factor"] <= 1.2


def test_a_montecarlo_trial_at_another_physics_step_is_the_physics_variant(tmp_path: Path) -> None:
    """``physics_step_s``: the trial's drill, rebuilt from its reported offset and factors
    on `physics_variant` at that step, gives the same stroke; a step that does not divide
    the control period is refused by the settings and by the CLI, which writes nothing."""
    s = MonteCarloSettings("pid", duration_s=0.04, judge_cycles=5, physics_step_s=5e-6)
    trial = run_trial(s, 7, 3)
    coarse = run_trial(MonteCarloSettings("pid", duration_s=0.04, judge_cycles=5), 7, 3)
    assert trial["physics_step_s"] == 5e-6 and coarse["physics_step_s"] == 2.5e-5
    assert trial["offset_angle_rad"] == coarse["offset_angle_rad"] and trial["a12_rad"] != coarse["a12_rad"]
    nominal = MujocoPlant().parameters
    keys = ("inertia_kg_m2", "viscous_Nm_s_per_rad", "coulomb_Nm", "torque_per_volt_Nm_per_V")
    plant = MujocoPlant(
        physics_variant(5e-6), overrides={k: getattr(nominal, k) * trial[f"{k}_factor"] for k in keys}
    )
    rec = run_closed_loop(
        plant,
        Encoder(4000, trial["offset_angle_rad"]),
        make_controller("pid"),
        SinusoidReference(AMP, 500.0),
        duration_s=0.04,
    )
    assert judge(rec, 500.0, 5).a12_rad == pytest.approx(trial["a12_rad"], rel=1e-12)
    with pytest.raises(InputError, match=r"^physics_step_s: must be .*divides the control period"):
        MonteCarloSettings("pid", physics_step_s=7e-6)
    out = tmp_path / "mc.json"
    for bad in ("7e-6", "0", "1e-4", "x"):
        res = subprocess.run(
            [
                sys.executable,
                "-m",
                "rosdrill",
                "montecarlo",
                "--trials",
                "1",
                "--physics-step-s",
                bad,
                "--json",
                str(out),
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
        lines = res.stderr.strip().splitlines()
        assert res.returncode == 2 and len(lines) == 1, res.stderr
        assert lines[0].startswith("rosdrill: error: --physics-step-s: must be"), res.stderr
        assert not out.exists()


def test_montecarlo_cli_writes_the_documented_keys(tmp_path: Path) -> None:
    out = tmp_path / "mc.json"
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "rosdrill",
            "montecarlo",
            "--controller",
            "pid",
            "--trials",
            "3",
            "--duration-s",
            "0.04",
            "--workers",
            "1",
            "--json",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    data = json.loads(out.read_text())
    for key in (
        "stroke_error_p50",
        "stroke_error_p95",
        "stroke_error_max",
        "bias_p95_rad",
        "symmetric_fraction",
        "settling_time_s",
        "wall_time_s",
        "trials",
    ):
        assert key in data, key
    assert data["trials"] == 3 and len(data["runs"]) == 3
    errs = sorted(r["stroke_error"] for r in data["runs"])
    assert data["stroke_error_max"] == errs[-1]
    bad = subprocess.run(
        [sys.executable, "-m", "rosdrill", "montecarlo", "--controller", "nope", "--trials", "2"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode == 2 and "controller.name" in bad.stderr and "Traceback" not in bad.stderr

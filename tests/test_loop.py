"""The sampled closed loop: timing, edges through MuJoCo, determinism, PID, default case."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.pid import PID
from rosdrill.analysis.outcome import judge
from rosdrill.config import ExperimentConfig
from rosdrill.experiment import Experiment
from rosdrill.io.errors import InputError
from rosdrill.io.record import EdgeEvents
from rosdrill.sim.control import LoopContext, make_controller
from rosdrill.sim.encoder import Encoder
from rosdrill.sim.loop import SinusoidReference, control_substeps, run_closed_loop
from rosdrill.sim.plant import MujocoPlant
from tests.reference_models import zoh_edge_times, zoh_rotor_response

DELTA = 2 * math.pi / 4000


class OpenLoop:
    """A controller that ignores the measurement: u_k = U sin(omega t_k)."""

    def __init__(self, amplitude_V: float, frequency_hz: float) -> None:
        self.amplitude_V = amplitude_V
        self.omega = 2 * math.pi * frequency_hz
        self.edges_seen: list[EdgeEvents] = []

    def reset(self, context: LoopContext) -> None:
        self.edges_seen = []

    def step(
        self, time_s: float, measured_angle_rad: float, reference_rad: float, edges: EdgeEvents
    ) -> float:
        self.edges_seen.append(edges)
        return self.amplitude_V * math.sin(self.omega * time_s)


def test_control_period_must_be_a_multiple_of_the_timestep() -> None:
    assert control_substeps(20_000.0, 1e-5) == 5
    assert control_substeps(100_000.0, 1e-5) == 1
    with pytest.raises(InputError, match="control_rate_hz"):
        control_substeps(30_000.0, 1e-5)
    with pytest.raises(InputError, match="control_rate_hz"):
        control_substeps(200_000.0, 1e-5)
    with pytest.raises(InputError, match="control_rate_hz"):
        control_substeps(0.0, 1e-5)


def test_loop_edges_match_exact_crossings_of_the_held_input_response() -> None:
    """Through MuJoCo and the loop: edge times vs the exact ZOH solution, friction off."""
    plant = MujocoPlant(overrides={"coulomb_Nm": 0.0})
    p = plant.parameters
    enc = Encoder(4000, 0.41 * DELTA)
    ctl = OpenLoop(3.5, 500.0)
    rec = run_closed_loop(plant, enc, ctl, SinusoidReference(0.0, 500.0), duration_s=0.03)
    period = rec.sample_period_s
    u = rec.command_V
    th, om = zoh_rotor_response(
        u, period, p.inertia_kg_m2, p.viscous_Nm_s_per_rad, p.torque_per_volt_Nm_per_V
    )
    # Sampled angles agree with the exact solution.
    np.testing.assert_allclose(rec.angle_true_rad, th[:-1], atol=1e-12)
    # Exact crossing times: roots of the exact in-interval solution.
    exact_times = zoh_edge_times(
        u,
        period,
        enc.offset_angle_rad,
        DELTA,
        p.inertia_kg_m2,
        p.viscous_Nm_s_per_rad,
        p.torque_per_volt_Nm_per_V,
    )
    assert rec.edges is not None
    assert len(rec.edges) == len(exact_times) > 50
    err = np.abs(rec.edges.time_s - exact_times)
    assert err.max() < 1e-6
    # Each edge reaches the controller at the first sample after it.
    seen = EdgeEvents.concatenate(ctl.edges_seen)
    np.testing.assert_array_equal(seen.time_s, rec.edges.time_s[: len(seen)])


def test_same_seed_gives_the_same_run_to_the_last_bit() -> None:
    cfg = ExperimentConfig(duration_s=0.03)
    r1 = Experiment(cfg, seed=11).run()
    r2 = Experiment(cfg, seed=11).run()
    r3 = Experiment(cfg, seed=12).run()
    assert r1.offset_angle_rad == r2.offset_angle_rad != r3.offset_angle_rad
    for name, value in r1.channels().items():
        np.testing.assert_array_equal(value, r2.channels()[name], err_msg=name)
    assert r1.edges is not None and r2.edges is not None
    np.testing.assert_array_equal(r1.edges.time_s, r2.edges.time_s)


def test_pid_law_matches_hand_computation() -> None:
    ts = 1e-3
    pid = PID(
        kp_V_per_rad=2.0,
        ki_V_per_rad_s=10.0,
        kd_V_s_per_rad=0.5,
        derivative_filter_s=4e-3,
        command_limit_V=100.0,
    )
    pid.reset(LoopContext(ts, DELTA, 10.0, 0.0, 1.0))
    errors = [0.1, 0.3, -0.2, 0.05]
    integ, deriv, prev, out = 0.0, 0.0, errors[0], []
    for e in errors:
        integ += 10.0 * ts * e
        deriv = (4e-3 * deriv + 0.5 * (e - prev)) / (4e-3 + ts)
        prev = e
        out.append(2.0 * e + integ + deriv)
    got = [pid.step(k * ts, -e, 0.0, EdgeEvents()) for k, e in enumerate(errors)]
    np.testing.assert_allclose(got, out, rtol=1e-14)


def test_pid_limits_command_and_does_not_wind_up() -> None:
    ts = 1e-3
    pid = PID(kp_V_per_rad=1.0, ki_V_per_rad_s=100.0, kd_V_s_per_rad=0.0, derivative_filter_s=0.0)
    pid.reset(LoopContext(ts, DELTA, 5.0, 0.0, 1.0))  # limit from the loop: 5 V
    for k in range(1000):  # a large error for a long time
        assert pid.step(k * ts, 0.0, 10.0, EdgeEvents()) == 5.0
    # Integral stopped near where the output saturated, so reversing the error
    # releases the output within one step rather than after a long unwinding.
    u = pid.step(1.0, 0.0, -1.0, EdgeEvents())
    assert u < 0.0


def test_registry_builds_pid_and_refuses_unknown_names_and_params() -> None:
    assert isinstance(make_controller("pid", kp_V_per_rad=100.0), PID)
    with pytest.raises(InputError, match="controller.name"):
        make_controller("no-such-law")
    with pytest.raises(InputError, match="controller.params.kq"):
        make_controller("pid", kq=1.0)


@pytest.mark.parametrize("a_frac", [0.1, 0.5, 0.9])
def test_default_case_reads_two_steps_each_way(a_frac: float) -> None:
    """The Ros-Drill case under the default PID: A_enc = 4 Delta, symmetric, and
    A12 within eq. (6)'s (3 Delta, 5 Delta); the bias inside Proposition 1's interval."""
    cfg = ExperimentConfig(offset_angle_deg=math.degrees(a_frac * DELTA), duration_s=0.1)
    exp = Experiment(cfg, seed=0)
    rec = exp.run()
    ss = judge(rec, 500.0, cycles=10)
    assert (ss.counts_min, ss.counts_max) == (-2, 2)
    assert 3 * DELTA < ss.a12_rad < 5 * DELTA
    a = exp.encoder.offset_angle_rad
    ideal = (DELTA - 2 * a) / 2
    eps = min(abs(ss.a12_rad - 3 * DELTA), abs(5 * DELTA - ss.a12_rad))
    assert abs(ss.bias_rad - ideal) < eps / 2
    assert rec.metadata["mujoco_warnings"] == {}
    assert np.max(np.abs(rec.command_V)) < 10.0

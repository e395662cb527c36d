"""The same closed loop in Drake, timed beside rosdrill's (a peer row for the README).

    pip install drake            # not a dependency of rosdrill; this script only
    python scripts/peer_drake.py [--json OUT]

The loop, built from Drake's own blocks where it has them:

- the rotor: a continuous LeafSystem, J w' = kt u - b w - F_c tanh(w / 1e-3 rad/s)
  (Drake's MultibodyPlant has no joint dry friction; this is the regularised Coulomb
  law a user writes, the same as rosdrill bench's scipy loop), inertia, damping,
  friction and motor constant read from rosdrill's model;
- the encoder: `pydrake.systems.sensors.RotaryEncoders` (4000 ticks/rev), with the
  offset angle as its calibration offset (-a), so its output is delta floor((theta + a)/delta);
- the controller: a discrete PID at 20 kHz (a periodic discrete update, rosdrill's
  default gains and law, anti-windup and +-10 V limit), whose state is the held command:
  a zero-order hold by construction;
- Drake's default error-controlled integrator (RK3), accuracy 1e-8.

Before timing, the loop passes the accuracy check of `rosdrill bench` (a 3.6 V, 500 Hz
command held per control period, against the exact solution with Coulomb stick; 0.5 %
and 0.5 deg). Printed: Drake's simulated seconds per wall second, and rosdrill's scalar
and batched figures measured in the same run, side by side.

Where Drake is not installed, the script says so in one line and exits with status 0.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

try:
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder, LeafSystem
    from pydrake.systems.primitives import LogVectorOutput
    from pydrake.systems.sensors import RotaryEncoders
except ImportError:
    print("peer_drake: Drake is not installed here (pip install drake); nothing to compare")
    sys.exit(0)

from controllers.pid import DEFAULT_GAINS  # noqa: E402
from rosdrill import case  # noqa: E402
from rosdrill.scale import throughput  # noqa: E402
from rosdrill.sim.plant import MujocoPlant  # noqa: E402

PERIOD_S = 1.0 / case.CONTROL_RATE_HZ
DELTA = case.RESOLUTION_RAD


class Rotor(LeafSystem):  # type: ignore[misc]
    """theta'' = (kt u - b w - F_c tanh(w / eps)) / J; input u (V), output theta (rad)."""

    def __init__(self, j: float, b: float, fc: float, kt: float, eps: float = 1e-3) -> None:
        super().__init__()
        self.p = (j, b, fc, kt, eps)
        self.DeclareContinuousState(1, 1, 0)  # q, v
        self.u = self.DeclareVectorInputPort("command_V", 1)
        self.DeclareVectorOutputPort("theta", 1, self._theta)

    def _theta(self, context, out) -> None:  # noqa: ANN001
        out.SetFromVector(context.get_continuous_state().get_generalized_position().CopyToVector())

    def DoCalcTimeDerivatives(self, context, derivatives) -> None:  # noqa: ANN001, N802
        j, b, fc, kt, eps = self.p
        x = context.get_continuous_state_vector().CopyToVector()
        u = self.u.Eval(context)[0]
        w = x[1]
        derivatives.get_mutable_vector().SetFromVector([w, (kt * u - b * w - fc * math.tanh(w / eps)) / j])


class DiscretePid(LeafSystem):  # type: ignore[misc]
    """rosdrill's PID law at 20 kHz on the encoder reading; the state is the held command.

    ``open_loop``: the accuracy check's command U sin(omega t_k) instead of the PID.
    """

    def __init__(self, open_loop: bool = False) -> None:
        super().__init__()
        g = DEFAULT_GAINS
        self.kp, self.ki, self.kd, self.tf = (
            g["kp_V_per_rad"],
            g["ki_V_per_rad_s"],
            g["kd_V_s_per_rad"],
            g["derivative_filter_s"],
        )
        self.open_loop = open_loop
        self.measured = self.DeclareVectorInputPort("measured_rad", 1)
        self.u_index = self.DeclareDiscreteState(1)  # the held command
        self.x_index = self.DeclareDiscreteState(4)  # integral, derivative, previous error, started
        self.DeclarePeriodicDiscreteUpdateEvent(PERIOD_S, 0.0, self._update)
        self.DeclareStateOutputPort("command_V", self.u_index)

    def _update(self, context, state) -> None:  # noqa: ANN001
        t = context.get_time()
        x = context.get_discrete_state(self.x_index).CopyToVector()
        if self.open_loop:
            u = throughput.CHECK_AMPLITUDE_V * math.sin(2 * math.pi * throughput.CHECK_FREQUENCY_HZ * t)
            state.get_mutable_vector(self.u_index).SetFromVector([u])
            return
        integral, deriv, prev, started = x
        error = (
            case.AMPLITUDE_RAD * math.sin(2 * math.pi * case.FREQUENCY_HZ * t)
            - self.measured.Eval(context)[0]
        )
        prev = error if started == 0 else prev
        deriv = (self.tf * deriv + self.kd * (error - prev)) / (self.tf + PERIOD_S)
        p = self.kp * error
        candidate = integral + self.ki * PERIOD_S * error
        unsat = p + candidate + deriv
        limit = case.COMMAND_LIMIT_V
        if not ((unsat > limit and error > 0) or (unsat < -limit and error < 0)):
            integral = candidate
        u = min(max(p + integral + deriv, -limit), limit)
        state.get_mutable_vector(self.u_index).SetFromVector([u])
        state.get_mutable_vector(self.x_index).SetFromVector([integral, deriv, error, 1])


def build(open_loop: bool, offset_rad: float):  # noqa: ANN201
    p = MujocoPlant().parameters
    b = DiagramBuilder()
    rotor = b.AddSystem(
        Rotor(p.inertia_kg_m2, p.viscous_Nm_s_per_rad, p.coulomb_Nm, p.torque_per_volt_Nm_per_V)
    )
    encoder = b.AddSystem(RotaryEncoders([case.COUNTS_PER_REV]))
    pid = b.AddSystem(DiscretePid(open_loop))
    b.Connect(rotor.get_output_port(0), encoder.get_input_port(0))
    b.Connect(encoder.get_output_port(0), pid.get_input_port(0))
    b.Connect(pid.get_output_port(0), rotor.get_input_port(0))
    logger = LogVectorOutput(rotor.get_output_port(0), b, PERIOD_S)
    diagram = b.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    encoder.set_calibration_offsets(encoder.GetMyMutableContextFromRoot(ctx), np.array([-offset_rad]))
    integ = sim.get_mutable_integrator()
    integ.set_target_accuracy(1e-8)
    sim.Initialize()
    return sim, diagram, rotor, logger


def check_accuracy() -> dict[str, float]:
    sim, diagram, rotor, _ = build(open_loop=True, offset_rad=0.3 * DELTA)
    ctx = sim.get_mutable_context()
    n = round(throughput.CHECK_DURATION_S / PERIOD_S)
    out = np.empty(n + 1)
    rc = rotor.GetMyContextFromRoot(ctx)
    out[0] = 0.0
    for k in range(n):
        sim.AdvanceTo((k + 1) * PERIOD_S)
        out[k + 1] = rc.get_continuous_state_vector().CopyToVector()[0]
    return throughput._accuracy(out[:, None])


def time_loop(duration_s: float) -> tuple[float, float]:
    """Drake's closed loop: simulated s per wall s, and the stroke of its last 10 cycles."""
    sim, _, _, logger = build(open_loop=False, offset_rad=0.3 * DELTA)
    t0 = time.perf_counter()
    sim.AdvanceTo(duration_s)
    rate = duration_s / (time.perf_counter() - t0)
    log = logger.FindLog(sim.get_context())
    return rate, _stroke(log.sample_times(), log.data()[0])


def _stroke(t: np.ndarray, theta: np.ndarray) -> float:
    """Mean peak-to-peak of the last 10 cycles (rad)."""
    period = 1.0 / case.FREQUENCY_HZ
    end = t[-1]
    spans = [(end - (i + 1) * period, end - i * period) for i in range(10)]
    return float(np.mean([np.ptp(theta[(t >= lo) & (t < hi)]) for lo, hi in spans]))


def rosdrill_stroke(duration_s: float) -> float:
    from rosdrill.sim.control import make_controller
    from rosdrill.sim.encoder import Encoder
    from rosdrill.sim.loop import run_closed_loop
    from rosdrill.sim.reference import SinusoidReference

    rec = run_closed_loop(
        MujocoPlant(),
        Encoder(case.COUNTS_PER_REV, 0.3 * DELTA),
        make_controller("pid"),
        SinusoidReference(case.AMPLITUDE_RAD, case.FREQUENCY_HZ),
        duration_s=duration_s,
    )
    assert rec.angle_true_rad is not None
    return _stroke(rec.time_s, rec.angle_true_rad)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", type=Path)
    ap.add_argument("--duration-s", type=float, default=0.02)
    args = ap.parse_args(argv)
    from importlib.metadata import version

    acc = check_accuracy()
    ok = throughput._passes(acc)
    runs = [time_loop(args.duration_s) for _ in range(3)] if ok else []
    drake = [r for r, _ in runs]
    rosdrill = throughput.run_bench(n=1000, threads=2, repeats=3)
    result = {
        "unit": "simulated drill-seconds per wall second",
        "drake_version": version("drake"),
        "drake_accuracy": {**acc, "passes": ok},
        "drake_sim_s_per_s": float(np.median(drake)) if drake else None,
        "drake_spread": [min(drake), max(drake)] if drake else None,
        "drake_stroke_last_10_cycles_deg": math.degrees(runs[0][1]) if runs else None,
        "rosdrill_stroke_last_10_cycles_deg": math.degrees(rosdrill_stroke(args.duration_s)),
        "duration_s": args.duration_s,
        "rosdrill_scalar_sim_s_per_s": rosdrill["scalar_sim_s_per_s"],
        "rosdrill_batched_sim_s_per_s": rosdrill["batched_sim_s_per_s"],
        "rosdrill_scipy_sim_s_per_s": rosdrill["scipy_sim_s_per_s"],
    }
    if drake:
        result["rosdrill_scalar_over_drake"] = rosdrill["scalar_sim_s_per_s"] / result["drake_sim_s_per_s"]
        result["rosdrill_batched_over_drake"] = rosdrill["batched_sim_s_per_s"] / result["drake_sim_s_per_s"]
    print(json.dumps(result, indent=2))
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

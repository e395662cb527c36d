"""Choose the physics timestep (and integrator) of the Ros-Drill model by measurement.

    python scripts/timestep_study.py                 # the table in assets/rosdrill/README.md
    python scripts/timestep_study.py --json timestep.json

Each variant is the shipped asset edited with MjSpec: ``option.timestep = h``, the
integrator, and the friction solref time constant 2 h (the least MuJoCo allows). Every
check compares MuJoCo with an exact reference that does not use MuJoCo
(``tests/reference_models.py``), through the closed loop's own timing: the command is
held over each 20 kHz control period.

- creep: displacement over a 0.24 s run under half the Coulomb torque, in encoder
  steps Δ (requirement ≤ 1e-3 Δ);
- 50 Hz stick-slip peak under a torque of 2 Fc, against the exact Coulomb-with-stick
  integrator (requirement within 2 %);
- 500 Hz forced response, friction off, against the matrix exponential (requirement
  0.5 % in amplitude, 0.5° in phase);
- 500 Hz forced response with Coulomb friction, against the exact held-input solution
  with stick (closed form per interval): the error of the steady-state stroke as a
  fraction and in Δ, and of the phase (the same requirement as friction off);
- edge times of the loop, friction off, against the exact crossings of the held-input
  solution (requirement ≤ 1 µs);
- cost: wall seconds per simulated second, one drill through `run_closed_loop`
  (encoder with edge capture, PID), the median of 3.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rosdrill import case  # noqa: E402
from rosdrill.analysis.exact import held_response_error, zoh_coulomb_response, zoh_rotor_response  # noqa: E402
from rosdrill.sim.control import make_controller  # noqa: E402
from rosdrill.sim.encoder import Encoder  # noqa: E402
from rosdrill.sim.loop import run_closed_loop  # noqa: E402
from rosdrill.sim.plant import MujocoPlant, physics_variant  # noqa: E402
from rosdrill.sim.reference import SinusoidReference  # noqa: E402
from tests.reference_models import coulomb_stick_peak, zoh_edge_times  # noqa: E402

DELTA = case.RESOLUTION_RAD
RATE_HZ = case.CONTROL_RATE_HZ
INTEGRATORS = {"RK4": mujoco.mjtIntegrator.mjINT_RK4, "Euler": mujoco.mjtIntegrator.mjINT_EULER}


def variant(timestep_s: float, integrator: str) -> mujoco.MjSpec:
    """The asset with another timestep and integrator, friction solref 2 h (MjSpec)."""
    return physics_variant(timestep_s, INTEGRATORS[integrator])


def plant_of(timestep_s: float, integrator: str, **overrides: float) -> MujocoPlant:
    return MujocoPlant(variant(timestep_s, integrator), overrides=overrides or None)


def held_run(plant: MujocoPlant, commands_V: np.ndarray, substeps: int) -> np.ndarray:
    """Angle at each control instant, command u_k held over each control period."""
    plant.reset()
    out = np.empty(len(commands_V) + 1)
    out[0] = plant.angle_rad[0]
    for k, u in enumerate(commands_V):
        plant.set_command(float(u))
        for _ in range(substeps):
            plant.step()
        out[k + 1] = plant.angle_rad[0]
    return out


def creep_delta(h: float, integ: str, duration_s: float = 0.24) -> float:
    plant = plant_of(h, integ)
    p = plant.parameters
    n_sub = round(1 / (RATE_HZ * h))
    n = round(duration_s * RATE_HZ)
    theta = held_run(plant, np.full(n, 0.5 * p.coulomb_Nm / p.torque_per_volt_Nm_per_V), n_sub)
    return float(np.max(np.abs(theta)) / DELTA)


def stick_slip_error(h: float, integ: str) -> float:
    """50 Hz, torque 2 Fc, held at its mid-period value over each control period."""
    plant = plant_of(h, integ)
    p = plant.parameters
    period = 1 / RATE_HZ
    n_sub = round(period / h)
    amp, w = 2 * p.coulomb_Nm, 2 * math.pi * 50.0
    n = round(0.1 / period)
    u = amp * np.sin(w * (np.arange(n) + 0.5) * period) / p.torque_per_volt_Nm_per_V
    peak = float(np.max(np.abs(held_run(plant, u, n_sub))))
    exact = zoh_coulomb_response(
        u, period, p.inertia_kg_m2, p.viscous_Nm_s_per_rad, p.coulomb_Nm, p.torque_per_volt_Nm_per_V
    )
    ref_smooth, _, _ = coulomb_stick_peak(
        lambda t: amp * math.sin(w * t), p.inertia_kg_m2, p.viscous_Nm_s_per_rad, p.coulomb_Nm, 0.1
    )
    ref = float(np.max(np.abs(exact)))
    assert abs(ref - ref_smooth) / ref_smooth < 1e-3  # the two references agree
    return (peak - ref) / ref


def forced_500(h: float, integ: str, coulomb: bool) -> tuple[float, float, float]:
    """(relative stroke error, stroke error in Δ, phase error in deg), last 10 cycles."""
    plant = plant_of(h, integ) if coulomb else plant_of(h, integ, coulomb_Nm=0.0)
    p = plant.parameters
    period = 1 / RATE_HZ
    n_sub = round(period / h)
    w = 2 * math.pi * 500.0
    n = round(0.12 / period)
    u = 3.6 * np.sin(w * np.arange(n) * period)
    theta = held_run(plant, u, n_sub)
    rel, dphi = held_response_error(theta, u, period, p, 500.0, coulomb=coulomb)
    exact = (
        zoh_coulomb_response(
            u, period, p.inertia_kg_m2, p.viscous_Nm_s_per_rad, p.coulomb_Nm, p.torque_per_volt_Nm_per_V
        )
        if coulomb
        else zoh_rotor_response(
            u, period, p.inertia_kg_m2, p.viscous_Nm_s_per_rad, p.torque_per_volt_Nm_per_V
        )[0]
    )
    tt = np.arange(n + 1) * period
    win = tt > tt[-1] - 10 / 500.0

    def stroke(x: np.ndarray) -> float:  # peak to peak about the quadratic drift
        return float(np.ptp(x[win] - np.polyval(np.polyfit(tt[win], x[win], 2), tt[win])))

    return rel, (stroke(theta) - stroke(exact)) / DELTA, dphi


def edge_error_s(h: float, integ: str) -> float:
    plant = plant_of(h, integ, coulomb_Nm=0.0)
    p = plant.parameters
    enc = Encoder(case.COUNTS_PER_REV, 0.41 * DELTA)

    class OpenLoop:
        def reset(self, context: object) -> None:
            pass

        def step(self, t: float, measured: float, ref: float, edges: object) -> float:
            return 3.5 * math.sin(2 * math.pi * 500.0 * t)

    rec = run_closed_loop(plant, enc, OpenLoop(), SinusoidReference(0.0, 500.0), duration_s=0.03)
    period, u = rec.sample_period_s, rec.command_V
    exact = zoh_edge_times(
        u,
        period,
        enc.offset_angle_rad,
        DELTA,
        p.inertia_kg_m2,
        p.viscous_Nm_s_per_rad,
        p.torque_per_volt_Nm_per_V,
    )
    assert rec.edges is not None
    if len(rec.edges) != len(exact):
        return math.inf
    return float(np.max(np.abs(rec.edges.time_s - np.array(exact))))


def wall_per_sim_s(h: float, integ: str, repeats: int = 3) -> float:
    ref = SinusoidReference(case.AMPLITUDE_RAD, case.FREQUENCY_HZ)
    walls = []
    for _ in range(repeats):
        plant = plant_of(h, integ)
        t0 = time.perf_counter()
        run_closed_loop(plant, Encoder(case.COUNTS_PER_REV, 0.3 * DELTA), make_controller("pid"), ref)
        walls.append((time.perf_counter() - t0) / 0.2)
    return float(np.median(walls))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    variants = [(1e-5, "RK4"), (2.5e-5, "RK4"), (5e-5, "RK4"), (1e-5, "Euler"), (5e-5, "Euler")]
    rows = []
    for h, integ in variants:
        rel_off, _, ph_off = forced_500(h, integ, coulomb=False)
        rel_fc, stroke_fc, ph_fc = forced_500(h, integ, coulomb=True)
        row = {
            "timestep_s": h,
            "integrator": integ,
            "creep_delta": creep_delta(h, integ),
            "stick_slip_error": stick_slip_error(h, integ),
            "forced500_amplitude_error": rel_off,
            "forced500_phase_error_deg": ph_off,
            "forced500_coulomb_amplitude_error": rel_fc,
            "forced500_coulomb_stroke_error_delta": stroke_fc,
            "forced500_coulomb_phase_error_deg": ph_fc,
            "edge_time_error_s": edge_error_s(h, integ),
            "wall_s_per_sim_s": wall_per_sim_s(h, integ),
        }
        row["passes"] = bool(
            row["creep_delta"] <= 1e-3
            and abs(row["stick_slip_error"]) <= 0.02
            and abs(rel_off) <= 5e-3
            and abs(ph_off) <= 0.5
            and abs(rel_fc) <= 5e-3
            and abs(ph_fc) <= 0.5
            and row["edge_time_error_s"] <= 1e-6
        )
        rows.append(row)
        print(json.dumps(row), flush=True)
    print()
    print(
        "| integrator, timestep | creep over 0.24 s | 50 Hz stick-slip | 500 Hz, no friction: amplitude / "
        "phase | 500 Hz, Coulomb: amplitude / stroke / phase | edge times | wall s per sim s | passes |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['integrator']}, {r['timestep_s']:g} s | {r['creep_delta']:.1e} Δ | "
            f"{100 * r['stick_slip_error']:+.3f} % | {r['forced500_amplitude_error']:+.1e} / "
            f"{r['forced500_phase_error_deg']:+.1e}° | "
            f"{100 * r['forced500_coulomb_amplitude_error']:+.3f} % / "
            f"{r['forced500_coulomb_stroke_error_delta']:+.4f} Δ / "
            f"{r['forced500_coulomb_phase_error_deg']:+.3f}° | "
            f"{r['edge_time_error_s']:.1e} s | {r['wall_s_per_sim_s']:.3f} | "
            f"{'yes' if r['passes'] else 'no'} |"
        )
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""How the default PID gains were chosen: loop shape with ZOH, then the closed loop.

Prints crossover, phase margin and the closed-loop gain at 500 Hz of the linear loop
(plant J s^2 + b s, ZOH at the control rate, backward-Euler PID), then runs the
encoder-in-the-loop simulation for a few offsets to show the reading it reaches.
Usage: python scripts/tune_pid.py [--kp 300 --ki 3e4 --kd 0.25 --tf 5e-5]
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from controllers.pid import PID
from rosdrill.analysis.outcome import judge
from rosdrill.sim.control import controller_defaults
from rosdrill.sim.encoder import Encoder
from rosdrill.sim.loop import SinusoidReference, run_closed_loop
from rosdrill.sim.plant import MujocoPlant


def loop_gain(
    w: np.ndarray,
    kp: float,
    ki: float,
    kd: float,
    tf: float,
    ts: float,
    inertia: float,
    viscous: float,
    kt: float,
) -> np.ndarray:
    s = 1j * w
    sd = (1 - np.exp(-s * ts)) / ts  # backward difference
    c = kp + ki / sd + kd * sd / (1 + tf * sd)
    p = kt / (inertia * s**2 + viscous * s) * (1 - np.exp(-s * ts)) / (s * ts)  # with ZOH
    return c * p


def main() -> None:
    ap = argparse.ArgumentParser()
    gains = controller_defaults("pid")  # the one source of the default gains (controllers/pid.py)
    ap.add_argument("--kp", type=float, default=gains["kp_V_per_rad"])
    ap.add_argument("--ki", type=float, default=gains["ki_V_per_rad_s"])
    ap.add_argument("--kd", type=float, default=gains["kd_V_s_per_rad"])
    ap.add_argument("--tf", type=float, default=gains["derivative_filter_s"])
    ap.add_argument("--rate-hz", type=float, default=20_000.0)
    a = ap.parse_args()
    par = MujocoPlant().parameters
    ts = 1 / a.rate_hz
    w = np.logspace(1, 5.3, 40_000)

    def gain_at(w_rad_s: np.ndarray) -> np.ndarray:
        return loop_gain(
            w_rad_s,
            a.kp,
            a.ki,
            a.kd,
            a.tf,
            ts,
            par.inertia_kg_m2,
            par.viscous_Nm_s_per_rad,
            par.torque_per_volt_Nm_per_V,
        )

    lw = gain_at(w)
    i = int(np.argmin(np.abs(np.abs(lw) - 1)))
    l500 = gain_at(np.array([2 * math.pi * 500]))[0]
    t500 = l500 / (1 + l500)
    print(
        f"crossover {w[i] / 2 / math.pi:.0f} Hz, phase margin {180 + math.degrees(np.angle(lw[i])):.1f} deg"
    )
    print(f"closed loop at 500 Hz: gain {abs(t500):.3f}, phase {math.degrees(np.angle(t500)):.1f} deg")
    delta = 2 * math.pi / 4000
    for frac in (0.1, 0.3, 0.5, 0.7, 0.9):
        rec = run_closed_loop(
            MujocoPlant(),
            Encoder(4000, frac * delta),
            PID(a.kp, a.ki, a.kd, a.tf),
            SinusoidReference(math.radians(0.2), 500.0),
            control_rate_hz=a.rate_hz,
            duration_s=0.2,
        )
        ss = judge(rec, 500.0)
        print(
            f"a = {frac:.1f} delta: reading {ss.counts_min:+d}..{ss.counts_max:+d}, A12 = "
            f"{math.degrees(ss.a12_rad):.4f} deg, "
            f"bias {math.degrees(ss.bias_rad):+.4f} deg (ideal "
            f"{math.degrees((delta - 2 * frac * delta) / 2):+.4f}), "
            f"peak command {np.abs(rec.command_V).max():.2f} V"
        )


if __name__ == "__main__":
    main()

"""Exact references the MuJoCo plant is checked against (independent of MuJoCo)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from rosdrill.analysis.exact import fit_sinusoid, zoh_coulomb_response, zoh_rotor_response

__all__ = [
    "coulomb_stick_peak",
    "fit_sinusoid",
    "zoh_coulomb_response",
    "zoh_edge_times",
    "zoh_rotor_angle_at",
    "zoh_rotor_response",
]


def coulomb_stick_peak(
    torque: Callable[[float], float],
    inertia: float,
    viscous: float,
    coulomb: float,
    t_end: float,
    n_dense: int = 4000,
) -> tuple[float, np.ndarray, np.ndarray]:
    """Rotor with exact Coulomb friction and true stick, from rest at 0.

    J w' = tau(t) - b w - Fc sign(w) while slipping; while w = 0 it sticks as long as
    |tau(t)| <= Fc. Slip phases are integrated with DOP853 at rtol 1e-12 and end on the
    event w = 0; stick phases end where |tau| first exceeds Fc (brentq to 1e-15 s).
    Returns the peak |theta| and a dense (t, theta) trace.
    """
    t, theta = 0.0, 0.0
    ts: list[np.ndarray] = [np.array([0.0])]
    ths: list[np.ndarray] = [np.array([0.0])]
    sticking = True
    sign = 0.0
    while t < t_end:
        if sticking:
            grid = np.linspace(t, t_end, 200_001)
            over = np.nonzero(np.abs([torque(x) for x in grid]) > coulomb)[0]
            if len(over) == 0:
                break
            i = over[0]
            t = t if i == 0 else brentq(lambda x: abs(torque(x)) - coulomb, grid[i - 1], grid[i], xtol=1e-15)
            t += 1e-14
            sign = math.copysign(1.0, torque(t))
            sticking = False
        else:
            s = sign

            def rhs(x: float, y: np.ndarray, s: float = s) -> list[float]:
                return [y[1], (torque(x) - viscous * y[1] - coulomb * s) / inertia]

            def stop(x: float, y: np.ndarray) -> float:
                return y[1]

            stop.terminal = True  # type: ignore[attr-defined]
            stop.direction = -s  # type: ignore[attr-defined]
            sol = solve_ivp(
                rhs,
                (t, t_end),
                [theta, 0.0],
                method="DOP853",
                rtol=1e-12,
                atol=1e-16,
                events=stop,
                dense_output=True,
            )
            tt = np.linspace(t, sol.t[-1], n_dense)
            ts.append(tt)
            ths.append(sol.sol(tt)[0])
            theta, t = float(sol.y[0, -1]), float(sol.t[-1])
            if sol.status == 1:
                if abs(torque(t)) <= coulomb:
                    sticking = True
                else:
                    sign = math.copysign(1.0, torque(t))
    t_all = np.concatenate(ts)
    th_all = np.concatenate(ths)
    return float(np.max(np.abs(th_all))), t_all, th_all


def zoh_rotor_angle_at(
    t: float, x0: np.ndarray, t0: float, u: float, inertia: float, viscous: float, torque_per_volt: float
) -> float:
    """Exact angle at t inside a hold interval starting at t0 from state x0."""
    c = viscous / inertia
    g = torque_per_volt * u / inertia
    tau = t - t0
    w0 = x0[1]
    # w(t) = g/c + (w0 - g/c) e^{-c tau};  th = th0 + g/c tau + (w0 - g/c)(1 - e^{-c tau})/c
    return float(x0[0] + g / c * tau + (w0 - g / c) * (-math.expm1(-c * tau)) / c)


def zoh_edge_times(
    commands_V: np.ndarray,
    period_s: float,
    offset_angle_rad: float,
    resolution_rad: float,
    inertia: float,
    viscous: float,
    torque_per_volt: float,
) -> np.ndarray:
    """Exact edge times of the held-input rotor (friction off), from rest at 0.

    Each crossing of a level k delta - a inside a hold interval is the root of the
    interval's exact solution (brentq to 1e-15 s). Assumes the motion is monotone
    within each interval around a crossing (true for a 500 Hz stroke at 20 kHz).
    """
    th, om = zoh_rotor_response(commands_V, period_s, inertia, viscous, torque_per_volt)
    out = []
    for k in range(len(commands_V)):
        c0 = math.floor((th[k] + offset_angle_rad) / resolution_rad)
        c1 = math.floor((th[k + 1] + offset_angle_rad) / resolution_rad)
        x0 = np.array([th[k], om[k]])
        for kk in range(min(c0, c1) + 1, max(c0, c1) + 1):
            level = kk * resolution_rad - offset_angle_rad

            def f(t: float, k: int = k, x0: np.ndarray = x0, level: float = level) -> float:
                u = float(commands_V[k])
                return zoh_rotor_angle_at(t, x0, k * period_s, u, inertia, viscous, torque_per_volt) - level

            out.append(brentq(f, k * period_s, (k + 1) * period_s, xtol=1e-15))
    return np.array(out)

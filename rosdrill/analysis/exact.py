"""Exact solutions of the held-input rotor, independent of MuJoCo.

The loop holds each command over a control period (zero-order hold), so the drill's
motion between samples has a closed form: the matrix exponential without dry friction,
and piecewise exponentials with exact stick and slip with Coulomb friction. The
physics checks (`tests/test_plant_physics.py`), the timestep study
(`scripts/timestep_study.py`) and the accuracy gate of `rosdrill bench` compare MuJoCo
with these.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.linalg import expm

__all__ = ["fit_sinusoid", "held_response_error", "zoh_coulomb_response", "zoh_rotor_response"]


def zoh_rotor_response(
    commands_V: np.ndarray,
    period_s: float,
    inertia: float,
    viscous: float,
    torque_per_volt: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Exact angle and speed at the sample instants of J th'' + b th' = kt u, u held.

    Exact discretisation x_{k+1} = Phi x_k + Gamma u_k with [Phi Gamma] from the
    matrix exponential of the augmented system; from rest.
    """
    a = np.array([[0.0, 1.0, 0.0], [0.0, -viscous / inertia, torque_per_volt / inertia], [0.0, 0.0, 0.0]])
    e = expm(a * period_s)
    phi, gamma = e[:2, :2], e[:2, 2]
    x = np.zeros(2)
    th = np.empty(len(commands_V) + 1)
    om = np.empty(len(commands_V) + 1)
    th[0], om[0] = 0.0, 0.0
    for k, u in enumerate(commands_V):
        x = phi @ x + gamma * u
        th[k + 1], om[k + 1] = x
    return th, om


def zoh_coulomb_response(
    commands_V: np.ndarray,
    period_s: float,
    inertia: float,
    viscous: float,
    coulomb: float,
    torque_per_volt: float,
) -> np.ndarray:
    """Exact angle at the sample instants of J th'' + b th' + Fc sgn(th') = kt u, u held.

    Coulomb friction with true stick, in closed form: while slipping with sign s the
    speed is w(tau) = g/c + (w0 - g/c) e^{-c tau} (c = b/J, g = (kt u - Fc s)/J); the
    instant it reaches zero is solved exactly, and there the rotor sticks if
    |kt u| <= Fc, else slips the other way. From rest at 0; needs b > 0.
    """
    c = viscous / inertia
    theta, w = 0.0, 0.0
    out = np.empty(len(commands_V) + 1)
    out[0] = 0.0
    for k, u in enumerate(commands_V):
        drive = torque_per_volt * float(u)
        left = period_s
        while left > 0.0:
            if w == 0.0:  # at rest: stick, or break away in the direction of the drive
                if abs(drive) <= coulomb:
                    break
                s = math.copysign(1.0, drive)
            else:
                s = math.copysign(1.0, w)
            w_inf = (drive - coulomb * s) / inertia / c  # the speed the slip tends to
            tau = left
            if w != 0.0 and w_inf * s < 0.0:  # decelerating through zero: when?
                tau = min(left, math.log1p(-w / w_inf) / c)  # e^{-c tau} = w_inf / (w_inf - w)
            e = -math.expm1(-c * tau)  # 1 - e^{-c tau}
            theta += w_inf * tau + (w - w_inf) * e / c
            w = 0.0 if tau < left else w_inf + (w - w_inf) * (1.0 - e)
            left -= tau
        out[k + 1] = theta
    return out


def fit_sinusoid(t: np.ndarray, y: np.ndarray, omega: float) -> tuple[float, float]:
    """Amplitude and phase (rad) of y ~ A sin(omega t + phi) + polynomial drift (deg 2)."""
    tc = t - t.mean()
    basis = np.column_stack([np.sin(omega * t), np.cos(omega * t), np.ones_like(t), tc, tc**2])
    coef, *_ = np.linalg.lstsq(basis, y, rcond=None)
    return float(math.hypot(coef[0], coef[1])), float(math.atan2(coef[1], coef[0]))


def held_response_error(
    theta_rad: np.ndarray,
    commands_V: np.ndarray,
    period_s: float,
    plant: Any,
    frequency_hz: float,
    coulomb: bool = True,
    cycles: int = 10,
) -> tuple[float, float]:
    """Amplitude (relative) and phase (deg) error of a simulated held-input response.

    ``theta_rad``: the simulated angle at the sample instants, one more than
    ``commands_V`` (the start); ``plant``: its parameters (inertia_kg_m2,
    viscous_Nm_s_per_rad, coulomb_Nm, torque_per_volt_Nm_per_V). The reference is the
    exact solution for the same held commands, with Coulomb stick (``coulomb``) or
    without friction; both are fitted over the last ``cycles`` cycles of
    ``frequency_hz`` (sinusoid plus a quadratic drift).
    """
    j, b, kt = plant.inertia_kg_m2, plant.viscous_Nm_s_per_rad, plant.torque_per_volt_Nm_per_V
    if coulomb:
        exact = zoh_coulomb_response(commands_V, period_s, j, b, plant.coulomb_Nm, kt)
    else:
        exact, _ = zoh_rotor_response(commands_V, period_s, j, b, kt)
    t = np.arange(len(commands_V) + 1) * period_s
    window = t > t[-1] - cycles / frequency_hz
    w = 2 * math.pi * frequency_hz
    a_sim, ph_sim = fit_sinusoid(t[window], theta_rad[window], w)
    a_ex, ph_ex = fit_sinusoid(t[window], exact[window], w)
    return (a_sim - a_ex) / a_ex, math.degrees(math.remainder(ph_sim - ph_ex, 2 * math.pi))

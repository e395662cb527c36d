"""Discrete PID with filtered derivative, anti-windup and command limit."""

from __future__ import annotations

from typing import Any

import numpy as np

from rosdrill.io.errors import InputError
from rosdrill.io.record import EdgeEvents
from rosdrill.sim.control import LoopContext

__all__ = ["DEFAULT_GAINS", "PID"]

#: The default PID of the Ros-Drill model (design: scripts/tune_pid.py); the adaptive
#: laws, the batched PID and the sweeps start from these.
DEFAULT_GAINS: dict[str, float] = {
    "kp_V_per_rad": 300.0,
    "ki_V_per_rad_s": 3.0e4,
    "kd_V_s_per_rad": 0.25,
    "derivative_filter_s": 5.0e-5,
}


class PID:
    r"""Discrete PID on the tracking error e_k = r_k - y_k, sampled every T_s.

    Control law (parallel form, backward-Euler discretisation)::

        P_k = Kp e_k
        I_k = I_{k-1} + Ki T_s e_k                     (frozen while saturated, see below)
        D_k = Tf/(Tf + T_s) D_{k-1} + Kd/(Tf + T_s) (e_k - e_{k-1})
        v_k = P_k + I_k + D_k
        u_k = clip(v_k, -u_max, u_max)

    i.e. C(s) = Kp + Ki/s + Kd s / (1 + Tf s) mapped with s -> (1 - z^-1)/T_s.

    Anti-windup is conditional integration: the integrator does not move on a step
    where the unsaturated output is beyond the limit and the error would push it
    further out. The derivative acts on the error (the reference is a known sinusoid,
    so its derivative is feed-forward for free); ``derivative_on_measurement`` moves it
    to -y to avoid set-point kicks.

    Update rate: once per control period. Assumptions: the measurement is the encoder
    reading (rad); the output is the amplifier command (V).

    One law for one drill or N (``vectorised``): gains may be (n,) arrays and the
    measurement an (n,) array; the same operations run in the same order on floats
    and on arrays, so N drills under one PID equal N one-drill runs bit for bit.

    Parameters
    ----------
    kp_V_per_rad, ki_V_per_rad_s, kd_V_s_per_rad : gains.
    derivative_filter_s : Tf, time constant of the derivative's first-order filter.
    command_limit_V : u_max; ``None`` takes the amplifier range from the loop.

    Defaults are tuned for the default Ros-Drill model (J = 1.2e-6 kg m^2,
    0.012 N m/V, 20 kHz): crossover 450 Hz, phase margin 53 deg (ZOH included),
    closed-loop gain 1.05 at 500 Hz; with the encoder in the loop the reading settles
    at two steps up and two down (``scripts/tune_pid.py`` shows the design).
    """

    vectorised = True

    def __init__(
        self,
        kp_V_per_rad: Any = DEFAULT_GAINS["kp_V_per_rad"],
        ki_V_per_rad_s: Any = DEFAULT_GAINS["ki_V_per_rad_s"],
        kd_V_s_per_rad: Any = DEFAULT_GAINS["kd_V_s_per_rad"],
        derivative_filter_s: Any = DEFAULT_GAINS["derivative_filter_s"],
        command_limit_V: Any = None,
        derivative_on_measurement: bool = False,
    ) -> None:
        self.kp_V_per_rad = _gain("kp_V_per_rad", kp_V_per_rad)
        self.ki_V_per_rad_s = _gain("ki_V_per_rad_s", ki_V_per_rad_s)
        self.kd_V_s_per_rad = _gain("kd_V_s_per_rad", kd_V_s_per_rad)
        self.derivative_filter_s = _gain("derivative_filter_s", derivative_filter_s)
        if command_limit_V is not None:
            command_limit_V = _gain("command_limit_V", command_limit_V, positive=True)
        if not isinstance(derivative_on_measurement, bool):
            raise InputError(
                "controller.params.derivative_on_measurement", "true or false", derivative_on_measurement
            )
        self.command_limit_V = command_limit_V
        self.derivative_on_measurement = derivative_on_measurement
        self._ts = 0.0
        self._limit: Any = np.inf
        self._integral: Any = 0.0
        self._derivative: Any = 0.0
        self._previous: Any = None

    def reset(self, context: LoopContext) -> None:
        self._ts = context.control_period_s
        self._limit = self.command_limit_V if self.command_limit_V is not None else context.command_limit_V
        self._integral = 0.0
        self._derivative = 0.0
        self._previous = None

    def step(self, time_s: float, measured_angle_rad: Any, reference_rad: Any, edges: EdgeEvents) -> Any:
        error = reference_rad - measured_angle_rad
        signal = -measured_angle_rad if self.derivative_on_measurement else error
        previous = signal if self._previous is None else self._previous
        self._previous = signal
        tf_plus_ts = self.derivative_filter_s + self._ts
        self._derivative = (
            self.derivative_filter_s * self._derivative + self.kd_V_s_per_rad * (signal - previous)
        ) / tf_plus_ts
        proportional = self.kp_V_per_rad * error
        candidate = self._integral + self.ki_V_per_rad_s * self._ts * error
        unsaturated = proportional + candidate + self._derivative
        winding_out = ((unsaturated > self._limit) & (error > 0)) | (
            (unsaturated < -self._limit) & (error < 0)
        )
        self._integral = _where(winding_out, self._integral, candidate)
        command = proportional + self._integral + self._derivative
        return _clip(command, self._limit)


def _gain(name: str, value: Any, positive: bool = False) -> Any:
    """A gain: a finite number >= 0 (> 0 where ``positive``), or an array of them."""
    allowed = f"a finite number {'>' if positive else '>='} 0"
    if isinstance(value, (bool, str, bytes)):
        raise InputError(f"controller.params.{name}", allowed, value)
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"controller.params.{name}", allowed, value) from None
    ok = np.isfinite(arr) & ((arr > 0) if positive else (arr >= 0))
    if arr.ndim > 1 or not np.all(ok):
        raise InputError(f"controller.params.{name}", allowed, value)
    return float(arr) if arr.ndim == 0 else arr


def _where(condition: Any, if_true: Any, if_false: Any) -> Any:
    """np.where for arrays, a plain choice for floats (the same values either way)."""
    if isinstance(condition, np.ndarray):
        return np.where(condition, if_true, if_false)
    return if_true if condition else if_false


def _clip(value: Any, limit: Any) -> Any:
    """value clipped to [-limit, limit], for floats and arrays alike."""
    if isinstance(value, np.ndarray) or isinstance(limit, np.ndarray):
        return np.minimum(np.maximum(value, -limit), limit)
    return min(max(value, -limit), limit)

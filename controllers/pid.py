"""Discrete PID with filtered derivative, anti-windup and command limit."""

from __future__ import annotations

import math

from controllers.base import LoopContext
from rosdrill.encoder import EdgeEvents
from rosdrill.errors import InputError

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

    def __init__(
        self,
        kp_V_per_rad: float = DEFAULT_GAINS["kp_V_per_rad"],
        ki_V_per_rad_s: float = DEFAULT_GAINS["ki_V_per_rad_s"],
        kd_V_s_per_rad: float = DEFAULT_GAINS["kd_V_s_per_rad"],
        derivative_filter_s: float = DEFAULT_GAINS["derivative_filter_s"],
        command_limit_V: float | None = None,
        derivative_on_measurement: bool = False,
    ) -> None:
        for name, value in (
            ("kp_V_per_rad", kp_V_per_rad),
            ("ki_V_per_rad_s", ki_V_per_rad_s),
            ("kd_V_s_per_rad", kd_V_s_per_rad),
            ("derivative_filter_s", derivative_filter_s),
        ):
            if not (math.isfinite(value) and value >= 0):
                raise InputError(f"controller.params.{name}", "a finite number >= 0", value)
        if command_limit_V is not None and not command_limit_V > 0:
            raise InputError("controller.params.command_limit_V", "> 0", command_limit_V)
        self.kp_V_per_rad = float(kp_V_per_rad)
        self.ki_V_per_rad_s = float(ki_V_per_rad_s)
        self.kd_V_s_per_rad = float(kd_V_s_per_rad)
        self.derivative_filter_s = float(derivative_filter_s)
        self.command_limit_V = command_limit_V
        self.derivative_on_measurement = bool(derivative_on_measurement)
        self._ts = 0.0
        self._limit = math.inf
        self._integral = 0.0
        self._derivative = 0.0
        self._previous: float | None = None

    def reset(self, context: LoopContext) -> None:
        self._ts = context.control_period_s
        self._limit = self.command_limit_V if self.command_limit_V is not None else context.command_limit_V
        self._integral = 0.0
        self._derivative = 0.0
        self._previous = None

    def step(
        self, time_s: float, measured_angle_rad: float, reference_rad: float, edges: EdgeEvents
    ) -> float:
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
        winding_out = (unsaturated > self._limit and error > 0) or (unsaturated < -self._limit and error < 0)
        if not winding_out:
            self._integral = candidate
        command = proportional + self._integral + self._derivative
        return min(max(command, -self._limit), self._limit)

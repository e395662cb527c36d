"""PD on the encoder plus model-based feed-forward from the set-point."""

from __future__ import annotations

from typing import Any

from controllers.pid import _clip, _gain
from rosdrill.io.record import EdgeEvents
from rosdrill.sim.control import LoopContext

__all__ = ["PDFeedForward"]


class PDFeedForward:
    r"""PD feedback on the tracking error plus the inverse model of the set-point.

    Control law, every T_s::

        e_k  = r_k - y_k
        D_k  = Tf/(Tf + T_s) D_{k-1} + Kd/(Tf + T_s) (e_k - e_{k-1})
        r'_k = (r_k - r_{k-1}) / T_s,   r''_k = (r_k - 2 r_{k-1} + r_{k-2}) / T_s^2
        u_k  = clip(Kp e_k + D_k + (J r''_k + b r'_k + Fc sign(r'_k)) / k_t, +-u_max)

    The feed-forward uses the controller's own model (J, b, Fc, k_t), which need not be
    the plant's; with backward differences it runs one to two samples late, so the
    feedback still does part of the work. No integral: a constant torque leaves a
    steady error, as it does on a real PD + feed-forward bench.

    Parameters
    ----------
    kp_V_per_rad, kd_V_s_per_rad, derivative_filter_s : the PD feedback.
    inertia_kg_m2, viscous_Nm_s_per_rad, coulomb_Nm, torque_per_volt_Nm_per_V : the
        feed-forward model (defaults: the Ros-Drill model's nominal values).
    command_limit_V : u_max; ``None`` takes the amplifier range from the loop.
    """

    def __init__(
        self,
        kp_V_per_rad: Any = 300.0,
        kd_V_s_per_rad: Any = 0.25,
        derivative_filter_s: Any = 5.0e-5,
        inertia_kg_m2: Any = 1.2e-6,
        viscous_Nm_s_per_rad: Any = 2.0e-5,
        coulomb_Nm: Any = 1.5e-3,
        torque_per_volt_Nm_per_V: Any = 0.012,
        command_limit_V: Any = None,
    ) -> None:
        self.kp_V_per_rad = _gain("kp_V_per_rad", kp_V_per_rad)
        self.kd_V_s_per_rad = _gain("kd_V_s_per_rad", kd_V_s_per_rad)
        self.derivative_filter_s = _gain("derivative_filter_s", derivative_filter_s)
        self.inertia_kg_m2 = _gain("inertia_kg_m2", inertia_kg_m2)
        self.viscous_Nm_s_per_rad = _gain("viscous_Nm_s_per_rad", viscous_Nm_s_per_rad)
        self.coulomb_Nm = _gain("coulomb_Nm", coulomb_Nm)
        self.torque_per_volt_Nm_per_V = _gain(
            "torque_per_volt_Nm_per_V", torque_per_volt_Nm_per_V, positive=True
        )
        self.command_limit_V = (
            None if command_limit_V is None else _gain("command_limit_V", command_limit_V, positive=True)
        )
        self._ts = 0.0
        self._limit: Any = float("inf")
        self._reset_state()

    def _reset_state(self) -> None:
        self._derivative = 0.0
        self._previous_error: float | None = None
        self._r1: float | None = None
        self._r2: float | None = None

    def reset(self, context: LoopContext) -> None:
        self._ts = context.control_period_s
        self._limit = self.command_limit_V if self.command_limit_V is not None else context.command_limit_V
        self._reset_state()

    def step(self, time_s: float, measured_angle_rad: Any, reference_rad: float, edges: EdgeEvents) -> Any:
        error = reference_rad - float(measured_angle_rad)
        previous = error if self._previous_error is None else self._previous_error
        self._previous_error = error
        tf_plus_ts = self.derivative_filter_s + self._ts
        self._derivative = (
            self.derivative_filter_s * self._derivative + self.kd_V_s_per_rad * (error - previous)
        ) / tf_plus_ts
        r1 = reference_rad if self._r1 is None else self._r1
        r2 = r1 if self._r2 is None else self._r2
        self._r2, self._r1 = r1, reference_rad
        rate = (reference_rad - r1) / self._ts
        accel = (reference_rad - 2.0 * r1 + r2) / (self._ts * self._ts)
        sign = (rate > 0) - (rate < 0)
        torque = self.inertia_kg_m2 * accel + self.viscous_Nm_s_per_rad * rate + self.coulomb_Nm * sign
        command = self.kp_V_per_rad * error + self._derivative + torque / self.torque_per_volt_Nm_per_V
        return _clip(command, self._limit)

"""A P position loop around a velocity loop (the EMPS benchmark's published controller)."""

from __future__ import annotations

from typing import Any

from controllers.pid import _clip, _gain
from rosdrill.io.record import EdgeEvents
from rosdrill.sim.control import LoopContext

__all__ = ["Cascade"]


class Cascade:
    r"""Position P loop, velocity P loop, saturated command.

    Control law, every T_s::

        v_k = (y_k - y_{k-1}) / T_s                      (backward difference; v_0 = 0)
        u_k = clip(kv (kp (r_k - y_k) - v_k), +-u_max)

    The EMPS benchmark (Janot, Gautier, Brunot 2019) runs this law at 1 kHz with
    kp = 160.18 1/s, kv = 243.45 V/(m/s) and a 10 V limit (``assets/emps/emps.toml``).
    The position unit is the joint's (m for a slide, rad for a hinge).

    Parameters
    ----------
    kp_per_s : position-loop gain (1/s).
    kv_V_s_per_unit : velocity-loop gain (V per unit/s).
    command_limit_V : u_max; ``None`` takes the amplifier range from the loop.
    """

    def __init__(
        self, kp_per_s: Any = 160.18, kv_V_s_per_unit: Any = 243.45, command_limit_V: Any = None
    ) -> None:
        self.kp_per_s = _gain("kp_per_s", kp_per_s)
        self.kv_V_s_per_unit = _gain("kv_V_s_per_unit", kv_V_s_per_unit)
        self.command_limit_V = (
            None if command_limit_V is None else _gain("command_limit_V", command_limit_V, positive=True)
        )
        self._ts = 1.0
        self._limit: Any = float("inf")
        self._previous: float | None = None

    def reset(self, context: LoopContext) -> None:
        self._ts = context.control_period_s
        self._limit = self.command_limit_V if self.command_limit_V is not None else context.command_limit_V
        self._previous = None

    def step(self, time_s: float, measured_angle_rad: Any, reference_rad: float, edges: EdgeEvents) -> Any:
        y = float(measured_angle_rad)
        rate = 0.0 if self._previous is None else (y - self._previous) / self._ts
        self._previous = y
        command = self.kv_V_s_per_unit * (self.kp_per_s * (reference_rad - y) - rate)
        return _clip(command, self._limit)

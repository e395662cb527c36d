"""Dwell-time amplitude control: regulate the stroke reconstructed from edge timestamps."""

from __future__ import annotations

import math

from controllers.pid import DEFAULT_GAINS, PID
from controllers.turnarounds import TurnaroundTracker
from rosdrill.analysis import closed_forms as analysis
from rosdrill.io.errors import InputError
from rosdrill.io.record import EdgeEvents
from rosdrill.sim.control import LoopContext

__all__ = ["DwellAmplitude"]


class DwellAmplitude:
    r"""Stroke and bias-error regulation from capture-timer dwell times (eq. (4) generalised).

    Inner law (every control period T_s): a PID (the `pid` law at ``pid_gain_scale``
    of its default gains) tracks the shaped reference, plus the nominal inverse-model
    feed-forward of that reference::

        r(t)  = g A_d sin(omega t) + r_dc
        u     = PID(r - theta_enc) + (J0 r'' + b0 r' + Fc0 sign(r')) / kt0

    Outer law (once per completed oscillation cycle, i.e. at 500 Hz for the Ros-Drill):
    the turnarounds of the reading give the top and bottom counts and the half dwell
    times w1, w2 (`controllers.turnarounds`); with m = c_top - c_bot,

        A12_hat = 2 (m - 1) Delta / (cos omega w1 + cos omega w2)
        E_b_hat = A12_hat (cos omega w2 - cos omega w1) / 4 + (c_top + c_bot) Delta / 2
        ln g   <- ln g + gamma_a clip(ln(2 A_d / A12_hat), +-0.2)
        r_dc   <- r_dc - gamma_b clip(E_b_hat, +-Delta/4)

    so the reconstructed stroke goes to the desired 2 A_d and E_b to 0 (w1 = w2).
    If a cycle shows m < 2 (no stroke to reconstruct) g grows by 20 %.

    Why it converges and does not chatter. Near the goal A12 is proportional to g
    (the loop is linear in the reference amplitude apart from friction and the
    encoder), so the log update is a first-order contraction with factor 1 - gamma_a
    per cycle (0.25 by default: within 1 % in about 16 cycles, 32 ms; a larger gain
    settles faster but passes more of the cycle-to-cycle noise of A12_hat into the
    stroke). The reconstruction holds
    for any m >= 2, so a cycle in which the reading loses or gains a step gives a
    valid, not an outlying, A12_hat: nothing switches and nothing winds up. The
    updates are clipped, g is kept in [g_min, g_max] and r_dc in +-Delta, so a
    burst of bad cycles (a disturbance) moves them a bounded amount. E_b settles
    because r_dc moves the mean of the motion one-for-one through the PID's integral
    action, and E_b_hat has the sign of the bias error (Prop. 2); gamma_b = 0.3 keeps
    that loop well inside the slower, PID-set DC dynamics. The feed-forward keeps the
    command near a sinusoid, which matters: eq. (4) assumes a sinusoidal motion, and
    the harmonics of a high-gain PID acting on a 4-step reading bias A12_hat by about
    3 % (see the README).

    Assumptions: edge events are available (a capture timer); the reference
    frequency and amplitude are known (from the loop context); J0, b0, Fc0, kt0 are
    nominal values only (the plant may differ by tens of percent: the adaptation
    absorbs it).
    """

    def __init__(
        self,
        pid_gain_scale: float = 0.4,
        gamma_amplitude: float = 0.25,
        gamma_bias: float = 0.3,
        nominal_inertia_kg_m2: float = 1.2e-6,
        nominal_viscous_Nm_s_per_rad: float = 2e-5,
        nominal_coulomb_Nm: float = 1.5e-3,
        nominal_torque_per_volt_Nm_per_V: float = 0.012,
        ramp_cycles: float = 5.0,
        gain_min: float = 0.25,
        gain_max: float = 4.0,
    ) -> None:
        checks = {
            "pid_gain_scale": (pid_gain_scale, 0.0, 10.0),
            "gamma_amplitude": (gamma_amplitude, 0.0, 1.0),
            "gamma_bias": (gamma_bias, 0.0, 1.0),
            "ramp_cycles": (ramp_cycles, 0.0, 1e3),
        }
        for name, (value, lo, hi) in checks.items():
            if not (lo <= value <= hi):
                raise InputError(f"controller.params.{name}", f"in [{lo:g}, {hi:g}]", value)
        for name, value in (
            ("nominal_inertia_kg_m2", nominal_inertia_kg_m2),
            ("nominal_torque_per_volt_Nm_per_V", nominal_torque_per_volt_Nm_per_V),
        ):
            if not value > 0:
                raise InputError(f"controller.params.{name}", "> 0", value)
        if not 0 < gain_min < 1 < gain_max:
            raise InputError("controller.params.gain_min/gain_max", "0 < gain_min < 1 < gain_max")
        self.pid_gain_scale = pid_gain_scale
        self.gamma_amplitude = gamma_amplitude
        self.gamma_bias = gamma_bias
        self.j0 = nominal_inertia_kg_m2
        self.b0 = nominal_viscous_Nm_s_per_rad
        self.fc0 = nominal_coulomb_Nm
        self.kt0 = nominal_torque_per_volt_Nm_per_V
        self.ramp_cycles = ramp_cycles
        self.gain_min, self.gain_max = gain_min, gain_max
        g = pid_gain_scale
        d = DEFAULT_GAINS
        self._pid = PID(
            d["kp_V_per_rad"] * g, d["ki_V_per_rad_s"] * g, d["kd_V_s_per_rad"] * g, d["derivative_filter_s"]
        )
        self._tracker = TurnaroundTracker()
        self.gain = 1.0
        self.offset_rad = 0.0
        self.history: list[tuple[float, float, float, float, float]] = []

    def reset(self, context: LoopContext) -> None:
        self._ctx = context
        self._pid.reset(context)
        self._tracker.reset()
        self._omega = 2 * math.pi * context.reference_frequency_hz
        self._amp = context.reference_amplitude_rad
        self._delta = context.resolution_rad
        self._limit = context.command_limit_V
        self._target = 2.0 * self._amp
        self.gain = 1.0
        self.offset_rad = 0.0
        self.history = []  # (time, A12_hat, E_b_hat, gain, offset) per cycle

    def _adapt(self, edges: EdgeEvents, time_s: float) -> None:
        ramp_end = self.ramp_cycles / self._ctx.reference_frequency_hz
        for cyc in self._tracker.update(edges):
            if cyc.time_s < ramp_end:
                continue
            m = cyc.a_enc_counts
            if m < 2:
                self.gain = min(self.gain * 1.2, self.gain_max)
                self.history.append((cyc.time_s, math.nan, math.nan, self.gain, self.offset_rad))
                continue
            a12 = float(
                analysis.reconstruct_a12(cyc.w1_s, cyc.w2_s, self._ctx.reference_frequency_hz, m, self._delta)
            )
            if not (math.isfinite(a12) and a12 > 0):
                continue
            eb = float(
                analysis.reconstruct_bias_error(
                    cyc.w1_s,
                    cyc.w2_s,
                    self._ctx.reference_frequency_hz,
                    a12,
                    cyc.counts_top + cyc.counts_bottom,
                    self._delta,
                )
            )
            step = max(-0.2, min(0.2, math.log(self._target / a12)))
            self.gain = min(
                max(self.gain * math.exp(self.gamma_amplitude * step), self.gain_min), self.gain_max
            )
            eb_step = max(-self._delta / 4, min(self._delta / 4, eb))
            self.offset_rad = max(-self._delta, min(self._delta, self.offset_rad - self.gamma_bias * eb_step))
            self.history.append((cyc.time_s, a12, eb, self.gain, self.offset_rad))

    def step(
        self, time_s: float, measured_angle_rad: float, reference_rad: float, edges: EdgeEvents
    ) -> float:
        if len(edges):
            self._adapt(edges, time_s)
        w = self._omega
        ramp = 1.0
        if self.ramp_cycles > 0:
            ramp = min(1.0, time_s * self._ctx.reference_frequency_hz / self.ramp_cycles)
        amp = ramp * self.gain * self._amp
        r = amp * math.sin(w * time_s) + self.offset_rad
        # Feed-forward at the middle of the hold interval (the ZOH delays by T_s / 2).
        t_mid = time_s + 0.5 * self._ctx.control_period_s
        r_dot = amp * w * math.cos(w * t_mid)
        r_ddot = -amp * w * w * math.sin(w * t_mid)
        friction = self.fc0 * math.copysign(1.0, r_dot) if r_dot != 0 else 0.0
        ff = (self.j0 * r_ddot + self.b0 * r_dot + friction) / self.kt0
        u = self._pid.step(time_s, measured_angle_rad, r, edges) + ff
        return min(max(u, -self._limit), self._limit)

"""Adaptive gain scheduling to a symmetric 2n-step reading (after Zhang & Olgac [10])."""

from __future__ import annotations

import math

from controllers.pid import DEFAULT_GAINS, PID
from rosdrill.io.errors import InputError
from rosdrill.io.record import EdgeEvents
from rosdrill.sim.control import LoopContext

__all__ = ["AdaptiveSteps"]


class AdaptiveSteps:
    r"""PID whose loop gain K is scheduled, cycle by cycle, to a 2n-step symmetric reading.

    Inner law (every control period): the `pid` law with all three gains scaled by K,
    ``u = K (Kp e + Ki sum e T_s + Kd de/dt filtered)``, tracking theta_d.

    Outer law (once per reference period T = 1/f_d, on the sampled reading only):
    over each period the reading's extremes c_max, c_min give A_enc = c_max - c_min.
    After every change of K the next ``settle_cycles`` periods are not judged (the loop
    settles). Then, per judged period:

    - A_enc < 2n: K <- K (1 + s); A_enc > 2n: K <- K / (1 + s);
    - the step s halves at every reversal of direction (bisection in ln K), from
      ``initial_step`` down to ``min_step``;
    - A_enc = 2n and c_max = -c_min for ``lock_cycles`` judged periods in a row: K is
      held (locked). A locked K is released only after ``unlock_cycles`` consecutive
      periods off the target; it then resumes with step ``4 min_step``.

    Why it converges: the stroke of the loop grows monotonically with K over the range
    used (closed-loop gain at f_d from about 0.5 at K = 0.5 to 1.2 at K = 2 for the
    default model), and the set of K giving A_enc = 2n is an interval whose width is the
    2 Delta band of eq. (6) mapped through that gain. Bisection in ln K reaches any
    interval wider than min_step in a number of judged periods logarithmic in
    initial_step / min_step. Symmetry is not scheduled: with A_enc = 2n the PID's
    integral and the restoring effect of Prop. 2 pull the bias to the ideal bias, which
    makes the reading symmetric (Prop. 1).

    Why it neither winds up nor chatters: K is clamped to [k_min, k_max]; a judged period
    moves K by at most one step; once locked, a single period that loses a step (noise,
    a disturbance) changes nothing, and only ``unlock_cycles`` bad periods in a row
    re-open the search, with a small step.

    What it cannot do: the reading does not determine the stroke. A 2n-step symmetric
    reading leaves the true stroke anywhere in ((2n-1) Delta, (2n+1) Delta), i.e. 0 to
    32.5 % error for the Ros-Drill case, depending on the offset angle (Sec. III-A).
    """

    def __init__(
        self,
        n_steps: int = 2,
        initial_gain: float = 0.6,
        initial_step: float = 0.25,
        min_step: float = 0.01,
        settle_cycles: int = 4,
        lock_cycles: int = 3,
        unlock_cycles: int = 8,
        k_min: float = 0.1,
        k_max: float = 3.0,
        kp_V_per_rad: float = DEFAULT_GAINS["kp_V_per_rad"],
        ki_V_per_rad_s: float = DEFAULT_GAINS["ki_V_per_rad_s"],
        kd_V_s_per_rad: float = DEFAULT_GAINS["kd_V_s_per_rad"],
        derivative_filter_s: float = DEFAULT_GAINS["derivative_filter_s"],
    ) -> None:
        if not isinstance(n_steps, int) or n_steps < 1:
            raise InputError("controller.params.n_steps", "an integer >= 1", n_steps)
        if not 0 < k_min <= initial_gain <= k_max:
            raise InputError(
                "controller.params.initial_gain", f"in [k_min, k_max] = [{k_min}, {k_max}]", initial_gain
            )
        if not 0 < min_step <= initial_step < 1:
            raise InputError("controller.params.initial_step", "with 0 < min_step <= initial_step < 1")
        for name, value in (
            ("settle_cycles", settle_cycles),
            ("lock_cycles", lock_cycles),
            ("unlock_cycles", unlock_cycles),
        ):
            if not isinstance(value, int) or value < 1:
                raise InputError(f"controller.params.{name}", "an integer >= 1", value)
        self.n_steps = n_steps
        self.initial_gain = initial_gain
        self.initial_step = initial_step
        self.min_step = min_step
        self.settle_cycles = settle_cycles
        self.lock_cycles = lock_cycles
        self.unlock_cycles = unlock_cycles
        self.k_min, self.k_max = k_min, k_max
        self._base = (kp_V_per_rad, ki_V_per_rad_s, kd_V_s_per_rad, derivative_filter_s)
        self._pid = PID(*self._base)
        self.gain = initial_gain
        self.locked = False
        self.history: list[tuple[float, int, int, float, bool]] = []

    def reset(self, context: LoopContext) -> None:
        self._ctx = context
        self._pid.reset(context)
        self._period = 1.0 / context.reference_frequency_hz
        self._delta = context.resolution_rad
        self.gain = self.initial_gain
        self._step = self.initial_step
        self._last_dir = 0
        self._cycle = 0
        self._cmax = -(2**62)
        self._cmin = 2**62
        self._wait = self.settle_cycles
        self._good = 0
        self._bad = 0
        self.locked = False
        self.history = []  # (time, c_max, c_min, gain, locked) per period

    def _judge(self, time_s: float) -> None:
        cmax, cmin = self._cmax, self._cmin
        a_enc = cmax - cmin
        target = 2 * self.n_steps
        on_target = a_enc == target and cmax == -cmin
        self.history.append((time_s, cmax, cmin, self.gain, self.locked))
        if self._wait > 0:
            self._wait -= 1
            return
        if self.locked:
            self._bad = 0 if on_target else self._bad + 1
            if self._bad >= self.unlock_cycles:
                self.locked = False
                self._step = 4 * self.min_step
                self._good = 0
            else:
                return
        if on_target:
            self._good += 1
            if self._good >= self.lock_cycles:
                self.locked = True
                self._bad = 0
            return
        self._good = 0
        if a_enc == target:
            return  # right size, not yet symmetric: the bias dynamics (Prop. 2) act
        direction = 1 if a_enc < target else -1
        if self._last_dir and direction != self._last_dir:
            self._step = max(self._step / 2, self.min_step)
        self._last_dir = direction
        new = self.gain * (1 + self._step) ** direction
        self.gain = min(max(new, self.k_min), self.k_max)
        self._wait = self.settle_cycles

    def step(
        self, time_s: float, measured_angle_rad: float, reference_rad: float, edges: EdgeEvents
    ) -> float:
        cycle = int(math.floor(time_s / self._period + 1e-9))
        if cycle != self._cycle:
            if self._cmax > -(2**62):
                self._judge(time_s)
            self._cycle = cycle
            self._cmax, self._cmin = -(2**62), 2**62
        count = int(round(measured_angle_rad / self._delta))
        self._cmax = max(self._cmax, count)
        self._cmin = min(self._cmin, count)
        k = self.gain
        kp, ki, kd, tf = self._base
        pid = self._pid
        pid.kp_V_per_rad, pid.ki_V_per_rad_s, pid.kd_V_s_per_rad = k * kp, k * ki, k * kd
        return pid.step(time_s, measured_angle_rad, reference_rad, edges)

"""Effect blocks on the loop: what acts at every physics step besides the motor.

Two kinds of block, each vectorised over drills (parameters scalar or one per drill):

- a *command stage* transforms the held command before it reaches the amplifier
  (a transport delay, a clip, a first-order lag): ``reset(n, timestep_s)``, then
  ``apply(command_V, sl) -> command_V`` once per physics step for drills ``sl``;
- a *joint term* acts on the joint: ``torque(angle, velocity, time_s, sl)`` (a bias, a
  spring, cogging, a disturbance) and ``friction_level(velocity, sl)``, dry friction
  added to the joint's Coulomb level (MuJoCo's friction constraint then does the
  switching, as for the Coulomb friction itself).

`EffectHook` runs them in the loop (`rosdrill.sim.loop.run_closed_loop`, ``hook=``).
The blocks themselves live with the effects they simulate
(`rosdrill.identify.effects`), beside each effect's regression signature.
"""

from __future__ import annotations

import math
from typing import Any, Protocol

import mujoco
import numpy as np
from numpy.typing import NDArray

__all__ = [
    "ClipStage",
    "CommandStage",
    "DelayStage",
    "EffectHook",
    "JointTerm",
    "LagStage",
    "WindowedStage",
    "WindowedTerm",
]

F64 = NDArray[np.float64]


class CommandStage(Protocol):
    def reset(self, n: int, timestep_s: float) -> None: ...

    def apply(self, command_V: F64, sl: slice) -> F64: ...


class JointTerm(Protocol):
    def torque(self, angle_rad: F64, velocity_rad_s: F64, time_s: float, sl: slice) -> Any: ...

    def friction_level(self, velocity_rad_s: F64, sl: slice) -> Any: ...


class EffectHook:
    """Command stages (in the given order) and joint terms, before every physics step."""

    def __init__(
        self, stages: list[CommandStage] | None = None, terms: list[JointTerm] | None = None
    ) -> None:
        self.stages = list(stages or [])
        self.terms = list(terms or [])
        self._coulomb: dict[int, F64] = {}
        self._plant: Any = None

    def reset(self, plant: Any) -> None:
        """Before a run: fresh stage states, and the joints' own Coulomb levels (those of
        an earlier run on the same plant are put back first: the terms move them)."""
        h = float(plant.model.opt.timestep)
        for stage in self.stages:
            stage.reset(plant.n, h)
        chunks = list(zip(plant.models, plant.slices, plant.drives, strict=True))
        if self._plant is plant:
            for m, sl, drv in chunks:
                m.dof_frictionloss[drv.dof] = self._coulomb[sl.start]
        self._plant = plant
        self._coulomb = {sl.start: m.dof_frictionloss[drv.dof].copy() for m, sl, drv in chunks}

    def before_step(
        self, m: mujoco.MjModel, d: mujoco.MjData, sl: slice, drive: Any, time_s: float, command_V: F64
    ) -> None:
        applied = command_V
        for stage in self.stages:
            applied = stage.apply(applied, sl)
        d.ctrl[drive.actuator] = applied
        if not self.terms:
            return
        q, qd = d.qpos[drive.qpos], d.qvel[drive.dof]
        if sl.stop - sl.start == 1:  # one drill: floats (the same arithmetic, cheaper)
            q, qd = float(q[0]), float(qd[0])
        torque: Any = 0
        level: Any = 0
        for term in self.terms:
            torque = torque + term.torque(q, qd, time_s, sl)
        for term in self.terms:
            level = level + term.friction_level(qd, sl)
        d.qfrc_applied[drive.dof] = torque
        m.dof_frictionloss[drive.dof] = self._coulomb[sl.start] + level


def _per_drill(value: Any, n: int) -> NDArray[np.float64]:
    return np.array(np.broadcast_to(np.asarray(value, dtype=np.float64), (n,)))


class DelayStage:
    """u(t - tau), for any tau >= 0 (a ring buffer of physics-step commands per drill).

    A physics step holds one command. Where tau = (k + f) h is not a whole number of
    steps, the delayed command switches inside a step; that step gets the mean of the
    two values over it, (1 - f) u[n - k] + f u[n - k - 1], which keeps the impulse
    each step delivers exact.
    """

    def __init__(self, delay_s: Any) -> None:
        self.delay_s = delay_s

    def reset(self, n: int, timestep_s: float) -> None:
        steps = _per_drill(self.delay_s, n) / timestep_s
        whole = np.floor(steps + 1e-9)  # 1e-9: a whole number of steps stays whole
        self.steps = whole.astype(np.int64)
        self.fraction = np.clip(steps - whole, 0.0, 1.0)
        self.buffer = np.zeros((n, int(self.steps.max()) + 2))
        self.position: dict[int, int] = {}

    def apply(self, command_V: Any, sl: slice) -> Any:
        length = self.buffer.shape[1]
        p = self.position.get(sl.start, 0)
        self.position[sl.start] = (p + 1) % length
        if sl.stop - sl.start == 1:  # one drill: scalar indexing (the same arithmetic, cheaper)
            i = sl.start
            row = self.buffer[i]
            row[p] = command_V[0] if isinstance(command_V, np.ndarray) else command_V
            ki = int(self.steps[i])
            newer = row[(p - ki) % length]
            older = row[(p - ki - 1) % length]
            return np.array([newer + float(self.fraction[i]) * (older - newer)])
        self.buffer[sl, p] = command_V
        rows = np.arange(sl.start, sl.stop)
        k, f = self.steps[sl], self.fraction[sl]
        newer = self.buffer[rows, (p - k) % length]
        older = self.buffer[rows, (p - k - 1) % length]
        return newer + f * (older - newer)


class ClipStage:
    """The amplifier's clip at +-level."""

    def __init__(self, level_V: Any) -> None:
        self.level_V = level_V

    def reset(self, n: int, timestep_s: float) -> None:
        self.level = _per_drill(self.level_V, n)

    def apply(self, command_V: Any, sl: slice) -> Any:
        level = self.level[sl]
        return np.minimum(np.maximum(command_V, -level), level)


class LagStage:
    """First-order lag tau x' + x = u, exact over each held physics step.

    The amplifier sees the lag's mean over the step (what a held control must be), and
    the state moves to the lag's end value.
    """

    def __init__(self, time_constant_s: Any) -> None:
        self.time_constant_s = time_constant_s

    def reset(self, n: int, timestep_s: float) -> None:
        self.tau = _per_drill(self.time_constant_s, n)
        self.h = timestep_s
        self.decay = np.array([math.exp(-timestep_s / x) for x in self.tau])
        self.state = np.zeros(n)

    def apply(self, command_V: Any, sl: slice) -> Any:
        state, decay, tau = self.state[sl], self.decay[sl], self.tau[sl]
        mean = command_V + (state - command_V) * tau / self.h * (1.0 - decay)
        self.state[sl] = command_V + (state - command_V) * decay
        return mean


class WindowedTerm:
    """A joint term that acts only for start <= t < end (a load put on part way through)."""

    def __init__(self, term: Any, start_s: float, end_s: float) -> None:
        self.term, self.start_s, self.end_s = term, start_s, end_s
        self._on = False

    def torque(self, q: Any, qd: Any, t: float, sl: slice) -> Any:
        self._on = self.start_s <= t < self.end_s
        return self.term.torque(q, qd, t, sl) if self._on else 0.0

    def friction_level(self, qd: Any, sl: slice) -> Any:
        return self.term.friction_level(qd, sl) if self._on else 0.0


class WindowedStage:
    """A command stage that acts only for start <= t < end (the loop calls it once per
    physics step, so it counts the steps from ``reset``, or from `start_at`; before and
    after the window the command passes, and a stateful stage keeps its state)."""

    def __init__(self, stage: Any, start_s: float, end_s: float) -> None:
        self.stage, self.start_s, self.end_s = stage, start_s, end_s
        self.h, self.k = 0.0, 0

    def reset(self, n: int, timestep_s: float) -> None:
        self.stage.reset(n, timestep_s)
        self.h, self.k = timestep_s, 0

    def start_at(self, step: int) -> None:
        """The next call is physics step ``step`` of the run (a replay window's start)."""
        self.k = int(step)

    def apply(self, command_V: Any, sl: slice) -> Any:
        t = self.k * self.h
        self.k += 1
        out = self.stage.apply(command_V, sl)
        return out if self.start_s <= t < self.end_s else command_V

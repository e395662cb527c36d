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
    "command_sequence",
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
        if self.terms:
            self.joint_step(m, d, sl, drive, time_s)

    def joint_step(self, m: mujoco.MjModel, d: mujoco.MjData, sl: slice, drive: Any, time_s: Any) -> None:
        """The joint terms before a physics step: their torque and friction level at the
        drills' state. ``time_s`` is the step's time, or one time per drill of the chunk
        (windows of a run simulated side by side: `rosdrill.identify.shooting.Batch`)."""
        q, qd = d.qpos[drive.qpos], d.qvel[drive.dof]
        if sl.stop - sl.start == 1 and not (isinstance(time_s, np.ndarray) and time_s.ndim):
            q, qd = float(q[0]), float(qd[0])  # one drill: floats (cheaper)
        torque: Any = 0
        level: Any = 0
        for term in self.terms:  # a term's torque before its level (a window's state)
            torque = torque + term.torque(q, qd, time_s, sl)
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

    def sequence(self, command_V: F64) -> F64:
        """`apply` over a whole (steps, n) sequence from a fresh state (zeros before it)."""
        steps, n = command_V.shape
        pad = int(self.steps.max()) + 1
        u = np.vstack([np.zeros((pad, n)), command_V])
        rows = pad + np.arange(steps)[:, None] - self.steps[None, :]
        cols = np.arange(n)[None, :]
        newer, older = u[rows, cols], u[rows - 1, cols]
        return newer + self.fraction[None, :] * (older - newer)


class ClipStage:
    """The amplifier's clip at +-level."""

    def __init__(self, level_V: Any) -> None:
        self.level_V = level_V

    def reset(self, n: int, timestep_s: float) -> None:
        self.level = _per_drill(self.level_V, n)

    def apply(self, command_V: Any, sl: slice) -> Any:
        level = self.level[sl]
        return np.minimum(np.maximum(command_V, -level), level)

    def sequence(self, command_V: F64) -> F64:
        return np.minimum(np.maximum(command_V, -self.level), self.level)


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

    def sequence(self, command_V: F64) -> F64:
        """`apply` over a whole (steps, n) sequence from a fresh state (the same arithmetic)."""
        out = np.empty_like(command_V)
        state, decay, tau, h = np.zeros(command_V.shape[1]), self.decay, self.tau, self.h
        for s, u in enumerate(command_V):
            out[s] = u + (state - u) * tau / h * (1.0 - decay)
            state = u + (state - u) * decay
        return out


def _window(edge: Any, sl: slice) -> Any:
    """A window's start or end for the drills ``sl``: a scalar (one window for all) or
    each drill's own (an array over the batch's drills, as models side by side have)."""
    return edge[sl] if np.ndim(edge) else edge


class WindowedTerm:
    """A joint term that acts only for start <= t < end (a load put on part way through)."""

    def __init__(self, term: Any, start_s: float, end_s: float) -> None:
        self.term, self.start_s, self.end_s = term, start_s, end_s
        #: per chunk of drills (chunks may step in parallel threads): on at the last torque
        self._on: dict[int, Any] = {}
        #: per chunk of drills: its window's start and end, and whether both are scalars
        self._edges: dict[tuple[int, int], tuple[Any, Any, bool]] = {}

    def _chunk_edges(self, sl: slice) -> tuple[Any, Any, bool]:
        key = (sl.start, sl.stop)
        edges = self._edges.get(key)
        if edges is None:
            start, end = _window(self.start_s, sl), _window(self.end_s, sl)
            edges = self._edges[key] = (start, end, np.ndim(start) == 0 and np.ndim(end) == 0)
        return edges

    def torque(self, q: Any, qd: Any, t: Any, sl: slice) -> Any:
        start, end, scalar = self._chunk_edges(sl)
        if scalar and not (isinstance(t, np.ndarray) and t.ndim):
            on = self._on[sl.start] = start <= t < end
            return self.term.torque(q, qd, t, sl) if on else 0.0
        # one time or one window per drill: on where each drill's time is inside its window
        on = self._on[sl.start] = (start <= t) & (t < end)
        return np.where(on, self.term.torque(q, qd, t, sl), 0.0) if on.any() else 0.0

    def friction_level(self, qd: Any, sl: slice) -> Any:
        on = self._on.get(sl.start, False)
        if not (isinstance(on, np.ndarray) and on.ndim):
            return self.term.friction_level(qd, sl) if on else 0.0
        return np.where(on, self.term.friction_level(qd, sl), 0.0) if on.any() else 0.0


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
        start, end = _window(self.start_s, sl), _window(self.end_s, sl)
        if np.ndim(start) == 0 and np.ndim(end) == 0:
            return out if start <= t < end else command_V
        return np.where((start <= t) & (t < end), out, command_V)


def command_sequence(stages: list[Any], timestep_s: float, command_V: F64, first_step: Any) -> F64:
    """The command stages run over a whole sequence at once: ``command_V`` (steps, n) held
    per physics step for n drills, from fresh stage states; drill i's first row is physics
    step ``first_step[i]`` of its run (where a windowed stage is on). The same arithmetic
    as `EffectHook.before_step` applying them step by step (the stages depend on the
    command alone, not on the state), without a physics step in between."""
    steps, n = command_V.shape
    for stage in stages:
        stage.reset(n, timestep_s)
    sl = slice(0, n)
    k0 = np.asarray(first_step, dtype=np.int64)
    inner = [st.stage if isinstance(st, WindowedStage) else st for st in stages]
    if all(hasattr(st, "sequence") for st in inner):  # each stage over the whole sequence
        x = command_V
        for stage, block in zip(stages, inner, strict=True):
            y = block.sequence(x)
            if isinstance(stage, WindowedStage):
                t = (k0[None, :] + np.arange(steps)[:, None]) * timestep_s
                y = np.where((stage.start_s <= t) & (t < stage.end_s), y, x)
            x = y
        return np.asarray(x)
    out = np.empty_like(command_V)
    for s in range(steps):
        x = command_V[s]
        for stage in stages:
            if isinstance(stage, WindowedStage):
                t = (k0 + s) * timestep_s
                inner = stage.stage.apply(x, sl)
                x = np.where((stage.start_s <= t) & (t < stage.end_s), inner, x)
            else:
                x = stage.apply(x, sl)
        out[s] = x
    return out

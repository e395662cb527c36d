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

from typing import Any, Protocol

import mujoco
import numpy as np
from numpy.typing import NDArray

__all__ = ["CommandStage", "EffectHook", "JointTerm"]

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

    def reset(self, plant: Any) -> None:
        h = float(plant.model.opt.timestep)
        for stage in self.stages:
            stage.reset(plant.n, h)
        self._coulomb = {
            sl.start: m.dof_frictionloss[drv.dof].copy()
            for m, sl, drv in zip(plant.models, plant.slices, plant.drives, strict=True)
        }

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

"""The plant: the MJCF drill (rotor, holder, pipette on one joint) stepped by MuJoCo.

The plant block only integrates physics: it takes a command in volts (the amplifier
input; torque = torque_per_volt x command) and exposes the joint angle and speed.
Sampling, holding and sensing live in the loop and the encoder.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from rosdrill.errors import InputError

__all__ = ["DEFAULT_MODEL_PATH", "MujocoPlant", "PlantParameters"]


def _asset(relative: str) -> Path:
    """A file of assets/: from the checkout, else from the installed package data."""
    checkout = Path(__file__).resolve().parent.parent / "assets" / relative
    if checkout.is_file():
        return checkout
    from importlib.resources import files

    return Path(str(files("rosdrill_assets").joinpath(relative)))


DEFAULT_MODEL_PATH = _asset("rosdrill/rosdrill.xml")
_INTEGRATORS = {int(v): k.removeprefix("mjINT_") for k, v in mujoco.mjtIntegrator.__members__.items()}


@dataclass(frozen=True)
class PlantParameters:
    """Physical parameters of the one-joint drill, SI units."""

    inertia_kg_m2: float
    viscous_Nm_s_per_rad: float
    coulomb_Nm: float
    torque_per_volt_Nm_per_V: float
    command_limit_V: float
    timestep_s: float
    integrator: str

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


#: Parameters that may be overridden at run time (config [plant] keys).
OVERRIDABLE = ("inertia_kg_m2", "viscous_Nm_s_per_rad", "coulomb_Nm", "torque_per_volt_Nm_per_V")


def _load_model(model_path: str | Path) -> mujoco.MjModel:
    path = Path(model_path)
    if not path.is_file():
        raise InputError("plant.model", "an existing MJCF file", str(path))
    try:
        return mujoco.MjModel.from_xml_path(str(path))
    except ValueError as exc:  # MuJoCo raises ValueError on compile errors
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else "compile error"
        raise InputError("plant.model", f"an MJCF file that compiles ({first})", str(path)) from None


class MujocoPlant:
    """One MuJoCo model with a single joint and a single motor actuator.

    Parameters
    ----------
    model_path : path, optional
        MJCF file; the Ros-Drill model in ``assets/rosdrill`` by default.
    overrides : dict, optional
        Values for any of `OVERRIDABLE`, SI units. Inertia is changed by scaling every
        body's inertia (and the joint armature) by one factor, so the mass distribution
        keeps its shape; MuJoCo's derived constants are then recomputed.
    """

    def __init__(
        self, model_path: str | Path | None = None, overrides: dict[str, float] | None = None
    ) -> None:
        self.model_path = Path(model_path) if model_path is not None else DEFAULT_MODEL_PATH
        self.model = _load_model(self.model_path)
        m = self.model
        if m.njnt != 1 or m.nv != 1:
            raise InputError(
                "plant.model", "a model with exactly one hinge or slide joint", f"{m.njnt} joints"
            )
        if m.nu < 1:
            raise InputError("plant.model", "a model with a motor actuator (the amplifier)", "no actuators")
        # The amplifier: the actuator named "amplifier", else the first. Others (a calibrated
        # torque bias, say) are passive: their force does not depend on their control.
        names = [m.actuator(i).name for i in range(m.nu)]
        self.actuator_index = names.index("amplifier") if "amplifier" in names else 0
        if int(m.jnt_type[0]) not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
            raise InputError("plant.model", "a model whose joint is a hinge or a slide")
        self.joint_type = "hinge" if int(m.jnt_type[0]) == int(mujoco.mjtJoint.mjJNT_HINGE) else "slide"
        self.data = mujoco.MjData(m)
        if overrides:
            self.set_parameters(**overrides)
        mujoco.mj_forward(m, self.data)

    # -- parameters ---------------------------------------------------------------
    def inertia_kg_m2(self) -> float:
        """Joint-space inertia (the 1x1 mass matrix, armature included)."""
        d = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, d)
        full = np.zeros((1, 1))
        mujoco.mj_fullM(self.model, d, full)
        return float(full[0, 0])

    @property
    def parameters(self) -> PlantParameters:
        m = self.model
        a = self.actuator_index
        limited = bool(m.actuator_ctrllimited[a])
        return PlantParameters(
            inertia_kg_m2=self.inertia_kg_m2(),
            viscous_Nm_s_per_rad=float(m.dof_damping[0]),
            coulomb_Nm=float(m.dof_frictionloss[0]),
            torque_per_volt_Nm_per_V=float(m.actuator_gear[a, 0]),
            command_limit_V=float(np.max(np.abs(m.actuator_ctrlrange[a]))) if limited else math.inf,
            timestep_s=float(m.opt.timestep),
            integrator=_INTEGRATORS.get(int(m.opt.integrator), str(m.opt.integrator)),
        )

    def set_parameters(self, **values: float) -> None:
        """Set physical parameters (SI); unknown names raise `InputError`."""
        m = self.model
        for name, value in values.items():
            if name not in OVERRIDABLE:
                raise InputError(f"plant.{name}", f"one of {', '.join(OVERRIDABLE)}")
            value = float(value)
            if name == "inertia_kg_m2":
                if not value > 0:
                    raise InputError("plant.inertia_kg_m2", "> 0", value)
                scale = value / self.inertia_kg_m2()
                m.body_inertia[:] *= scale
                m.body_mass[:] *= scale
                m.dof_armature[:] *= scale
            elif name == "viscous_Nm_s_per_rad":
                if not value >= 0:
                    raise InputError("plant.viscous_Nm_s_per_rad", ">= 0", value)
                m.dof_damping[0] = value
            elif name == "coulomb_Nm":
                if not value >= 0:
                    raise InputError("plant.coulomb_Nm", ">= 0", value)
                m.dof_frictionloss[0] = value
            elif name == "torque_per_volt_Nm_per_V":
                if not value > 0:
                    raise InputError("plant.torque_per_volt_Nm_per_V", "> 0", value)
                m.actuator_gear[self.actuator_index, 0] = value
        # Derived constants (invweight0, used by the friction constraint's regulariser).
        mujoco.mj_setConst(m, self.data)

    # -- state ----------------------------------------------------------------------
    def reset(self, angle_rad: float = 0.0, velocity_rad_s: float = 0.0) -> None:
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[0] = angle_rad
        self.data.qvel[0] = velocity_rad_s
        mujoco.mj_forward(self.model, self.data)

    @property
    def time_s(self) -> float:
        return float(self.data.time)

    @property
    def angle_rad(self) -> float:
        return float(self.data.qpos[0])

    @property
    def velocity_rad_s(self) -> float:
        return float(self.data.qvel[0])

    def set_command(self, command_V: float) -> None:
        self.data.ctrl[self.actuator_index] = command_V

    def step(self) -> None:
        mujoco.mj_step(self.model, self.data)

    def warnings(self) -> dict[str, int]:
        """MuJoCo warnings raised since the last reset, by name."""
        out = {}
        for i, w in enumerate(self.data.warning):
            if w.number:
                out[mujoco.mjtWarning(i).name] = int(w.number)
        return out

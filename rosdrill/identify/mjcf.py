"""The calibrated model: the asset loaded with MjSpec, the fitted values applied.

A rotary run is calibrated onto the Ros-Drill asset (``assets/rosdrill``), a linear
one onto the EMPS asset (``assets/emps``). Each effect of the final model writes its
fitted values where the MJCF expresses it (`Effect.apply_to_spec`: inertia, damping,
friction loss, stiffness, a bias actuator); the drive gain is the run's. The file's
header comment says where every value came from and lists the effects the MJCF cannot
express (kept in the report, not simulated).
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING

import mujoco

from rosdrill.identify.effects import describe_units
from rosdrill.identify.library import EFFECTS
from rosdrill.io.errors import InputError
from rosdrill.sim.plant import DEFAULT_MODEL_PATH, asset_path

if TYPE_CHECKING:
    from rosdrill.identify.calibration import CalibrationResult

__all__ = ["calibrated_mjcf", "calibrated_spec"]


def _asset(joint: str) -> mujoco.MjSpec:
    path = DEFAULT_MODEL_PATH if joint == "hinge" else asset_path("emps/emps.xml")
    return mujoco.MjSpec.from_file(str(path))


def calibrated_spec(result: CalibrationResult) -> mujoco.MjSpec:
    """The asset with the result's fitted values applied (an `mujoco.MjSpec`)."""
    ds = result.dataset
    assert ds is not None
    spec = _asset(result.joint)
    amplifier = spec.actuator("amplifier")
    joint = spec.joint(amplifier.target)
    units = describe_units(result.joint)
    applied: list[str] = []
    kept: list[str] = []
    in_model = set(result.nominal) | set(result.effects_added)
    for name, cls in EFFECTS.items():
        present = name in in_model
        if present and f"{name}_start_s" in result.parameters:  # in part of the run only:
            cls().apply_to_spec(spec, joint, None, units)  # MJCF has no time windows
            kept.append(name)
            continue
        written = cls().apply_to_spec(spec, joint, result.parameters if present else None, units)
        if present:
            (applied if written else kept).append(name)
    amplifier.gear[0] = ds.torque_per_volt
    params = {s["effect"]: s["parameters"] for s in result.steps if s["effect"] in kept}
    spec.comment = "\n".join(
        [
            " Calibrated model written by `rosdrill calibrate`: the asset "
            f"{'rosdrill' if result.joint == 'hinge' else 'emps'}",
            f" with the values calibrated from {result.run} by rosdrill calibrate applied (MjSpec).",
            f" Metric: {result.metric}; error before {result.error_before:.4g} %, after "
            f"{result.error_after:.4g} %.",
            f" Fitted and applied: {', '.join(applied)}; drive gain {ds.torque_per_volt:.9g} from "
            "the run (not fitted).",
            " Values: " + json.dumps({k: round(v, 12) for k, v in result.parameters.items()}),
            " Effects the MJCF cannot express (kept in the report, not simulated): "
            + (json.dumps(params) if kept else "none"),
            " ",
        ]
    )
    return spec


def calibrated_mjcf(result: CalibrationResult) -> str:
    """The calibrated model as MJCF text (`calibrated_spec`, then ``to_xml``).

    Raises `InputError` naming the run where the fitted values are not a physical
    model (a non-positive inertia, say): MuJoCo refuses to compile them.
    """
    spec = calibrated_spec(result)
    try:
        return str(spec.to_xml())
    except ValueError as exc:
        fitted = ", ".join(f"{k} {v:.4g}" for k, v in result.parameters.items())
        reason = str(exc).replace("Error: ", "").splitlines()[0]
        raise InputError(
            result.run,
            "a run that identifies a physical model (MuJoCo compiles the fitted values)",
            f"{reason}; fitted {fitted}",
        ) from None

"""The calibrated model: the asset loaded with MjSpec, the fitted values applied.

A rotary run is calibrated onto the Ros-Drill asset (``assets/rosdrill``), a linear
one onto the EMPS asset (``assets/emps``). Each effect of the final model writes its
fitted values where the MJCF expresses it (`Effect.apply_to_spec`: inertia, damping,
friction loss, stiffness, a bias actuator); the drive gain is the run's. The file's
header comment says where every value came from and lists the effects the MJCF cannot
express (kept in the report, not simulated). A friction level fitted below zero is held
at 0, as the simulated model holds it (`rosdrill.identify.simmodel.held_at_zero`), and
the comment says so.
"""

from __future__ import annotations

import json
import math
from typing import TYPE_CHECKING, Any

import mujoco

from rosdrill.identify.effects import describe_units
from rosdrill.identify.library import EFFECTS
from rosdrill.io.errors import InputError
from rosdrill.sim.plant import DEFAULT_MODEL_PATH, asset_path, physics_variant

if TYPE_CHECKING:
    from rosdrill.identify.calibration import CalibrationResult

__all__ = ["IN_MJCF", "calibrated_mjcf", "calibrated_spec", "calibrated_toml"]


def _asset(joint: str, physics_step_s: float | None = None) -> mujoco.MjSpec:
    """The joint's asset, at its own physics step or at ``physics_step_s``
    (`rosdrill.sim.plant.physics_variant`: the friction's time constant follows the step)."""
    path = DEFAULT_MODEL_PATH if joint == "hinge" else asset_path("emps/emps.xml")
    if physics_step_s is None:
        return mujoco.MjSpec.from_file(str(path))
    return physics_variant(physics_step_s, source=path)


#: effects the MJCF holds (the rest are loop blocks in calibrated.toml). A clip is a block,
#: not the amplifier's ctrlrange: the loop tells the controller the ctrlrange as the
#: amplifier's range (`LoopContext.command_limit_V`), and a law that clips or winds up
#: against it would change; the clip calibration finds sits below the range the
#: controller knows (README, issue 13).
IN_MJCF = ("inertia", "viscous_damping", "coulomb_friction", "torque_bias", "torsional_stiffness")


def calibrated_spec(result: CalibrationResult, parameters: dict[str, float] | None = None) -> mujoco.MjSpec:
    """The asset with the result's fitted values (or ``parameters``) applied (an `mujoco.MjSpec`)."""
    from rosdrill.identify.simmodel import coulomb_base, held_at_zero

    ds = result.dataset
    assert ds is not None
    values = dict(result.parameters if parameters is None else parameters)
    held = held_at_zero(values, result.joint)
    values.update(dict.fromkeys(held, 0.0))
    spec = _asset(result.joint, result.physics_step_s)
    amplifier = spec.actuator("amplifier")
    joint = spec.joint(amplifier.target)
    units = describe_units(result.joint)
    structure = list(dict.fromkeys([*result.nominal, *result.effects_added]))
    if "asymmetric_friction" in structure:  # the joint keeps the lower level; the block adds the rest
        base = coulomb_base(values, result.joint)
        if base is not None:
            values[units["coulomb"]] = base
    applied: list[str] = []
    blocks: list[str] = []
    for name, cls in EFFECTS.items():
        present = name in structure
        windowed = present and f"{name}_start_s" in values
        if name not in IN_MJCF or windowed:  # MJCF has no time windows
            cls().apply_to_spec(spec, joint, None, units)
            if present:
                blocks.append(name)
            continue
        cls().apply_to_spec(spec, joint, values if present else None, units)
        if present:
            applied.append(name)
    amplifier.gear[0] = ds.torque_per_volt
    spec.comment = "\n".join(
        [
            " Calibrated model written by `rosdrill calibrate`: the asset "
            f"{'rosdrill' if result.joint == 'hinge' else 'emps'}",
            f" with the values calibrated from {result.run} by rosdrill calibrate applied (MjSpec).",
            f" Metric: {result.metric}; error before {result.error_before:.4g} %, after "
            f"{result.error_after:.4g} %.",
            f" Fitted and applied here: {', '.join(applied)}; drive gain {ds.torque_per_volt:.9g} from "
            "the run (not fitted).",
            " Values: " + json.dumps({k: round(v, 12) for k, v in values.items()}),
            *(
                [
                    " Held at 0, fitted below zero (not a physical model): "
                    + ", ".join(f"{k} {v:.4g}" for k, v in held.items())
                ]
                if held
                else []
            ),
            " Effects beyond this MJCF, simulated as loop blocks by calibrated.toml beside it: "
            + (", ".join(blocks) if blocks else "none"),
            " ",
        ]
    )
    return spec


def calibrated_mjcf(result: CalibrationResult, parameters: dict[str, float] | None = None) -> str:
    """The calibrated model as MJCF text (`calibrated_spec`, then ``to_xml``).

    Raises `InputError` naming the run where the fitted values are not a physical
    model (a non-positive inertia, say): MuJoCo refuses to compile them.
    """
    spec = calibrated_spec(result, parameters)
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


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(float(v)) if isinstance(v, float) else str(v)
    return json.dumps(str(v))


def calibrated_toml(
    result: CalibrationResult,
    effects: dict[str, dict[str, float]],
    controller: tuple[str, dict[str, Any]] | None,
) -> str:
    """The experiment config that runs the calibrated model: calibrated.xml and the
    effects beyond it as loop blocks (``effects``: block parameters, SI)."""
    ds = result.dataset
    assert ds is not None
    lines = [
        f"# Written by rosdrill calibrate from {result.run}: the calibrated model (calibrated.xml) with",
        "# the effects MuJoCo's MJCF does not express as loop blocks ([effects], SI).",
        "# rosdrill replay RUN --config calibrated.toml"
        + ("; rosdrill simulate --config calibrated.toml" if result.joint == "hinge" else ""),
        "",
        "[run]",
        f"description = {_toml_value('calibrated model of ' + str(result.run))}",
        "",
        "[loop]",
        f"control_rate_hz = {_toml_value(1.0 / ds.dt)}",
        "",
        "[plant]",
        'model = "calibrated.xml"',
    ]
    if result.joint == "hinge" and ds.counts_per_rev:
        lines += ["", "[encoder]", f"counts_per_rev = {int(ds.counts_per_rev)}"]
        a = result.parameters.get("offset_angle_rad")
        if a is not None and 0 < a < 2 * math.pi / ds.counts_per_rev:
            lines.append(f"offset_angle_deg = {_toml_value(math.degrees(a))}")
    if controller is not None:
        lines += ["", "[controller]", f"name = {_toml_value(controller[0])}", "", "[controller.params]"]
        lines += [f"{k} = {_toml_value(v)}" for k, v in controller[1].items() if v is not None]
    for name, params in effects.items():
        if name in IN_MJCF and f"{name}_start_s" not in result.parameters:
            continue
        lines += ["", f"[effects.{name}]"] + [f"{k} = {_toml_value(v)}" for k, v in params.items()]
    return "\n".join(lines) + "\n"

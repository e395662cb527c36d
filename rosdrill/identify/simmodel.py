"""The library's effects as simulation blocks: their parameters, checked, and the hook.

An experiment config (``[effects.NAME]`` tables), a bench case and a calibrated model
all describe the effects outside the MJCF the same way: effect name -> the block's
parameters (SI, the names of `EFFECT_PARAMETERS`), optionally with ``start_s`` and
``end_s`` where the effect acts in part of the run only. `effect_hook` turns them into
the loop's blocks (`rosdrill.sim.blocks.EffectHook`); `block_parameters` reads them
from a calibration's reported values.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from rosdrill.identify.effects import describe_units
from rosdrill.identify.library import EFFECTS
from rosdrill.io.errors import InputError
from rosdrill.sim.blocks import EffectHook, WindowedStage, WindowedTerm

__all__ = ["EFFECT_PARAMETERS", "block_parameters", "check_effects", "effect_hook", "held_at_zero"]

#: effect -> parameter -> (required, allowed range: ">0", ">=0" or "any"), SI units
EFFECT_PARAMETERS: dict[str, dict[str, tuple[bool, str]]] = {
    "torque_bias": {"torque_bias": (True, "any")},
    "torsional_stiffness": {"stiffness": (True, ">=0"), "neutral": (False, "any")},
    "stribeck_friction": {"stribeck": (True, ">=0"), "stribeck_velocity": (True, ">0")},
    "asymmetric_friction": {
        "coulomb_extra_pos": (True, ">=0"),
        "coulomb_extra_neg": (False, ">=0"),
        "viscous_extra_pos": (False, "any"),
    },
    "input_delay": {"delay": (True, ">=0")},
    "motor_inductance": {"electrical_time_constant": (True, ">0")},
    "command_saturation": {"saturation": (True, ">0")},
    "cogging_torque": {
        "cogging": (True, ">=0"),
        "cogging_period": (True, ">0"),
        "cogging_phase": (False, "any"),
    },
    "periodic_disturbance": {
        "disturbance": (True, ">=0"),
        "disturbance_frequency": (True, ">0"),
        "disturbance_phase": (False, "any"),
    },
    "encoder_hysteresis": {"hysteresis": (True, ">=0")},
}
_RANGES = {">0": (lambda v: v > 0, "> 0"), ">=0": (lambda v: v >= 0, ">= 0"), "any": (lambda v: True, "")}


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def check_effects(raw: Mapping[str, Any], section: str = "effects") -> dict[str, dict[str, float]]:
    """Effect tables {name: {parameter: value}} checked name by name and key by key.

    Raises `InputError` naming ``section.NAME.KEY`` and what is allowed.
    """
    out: dict[str, dict[str, float]] = {}
    for name, table in raw.items():
        if name not in EFFECT_PARAMETERS:
            raise InputError(f"{section}.{name}", f"one of {', '.join(EFFECT_PARAMETERS)}")
        if not isinstance(table, Mapping):
            raise InputError(f"{section}.{name}", "a table of the effect's parameters")
        allowed = EFFECT_PARAMETERS[name]
        for key, value in table.items():
            if key not in allowed and key not in ("start_s", "end_s"):
                keys = ", ".join([*allowed, "start_s", "end_s"])
                raise InputError(f"{section}.{name}.{key}", f"a parameter of {name}: {keys}")
            rule = allowed[key][1] if key in allowed else ">=0"
            ok, text = _RANGES[rule]
            if not _number(value) or not ok(float(value)):
                raise InputError(f"{section}.{name}.{key}", f"a finite number {text}".rstrip(), value)
        for key, (required, _) in allowed.items():
            if required and key not in table:
                raise InputError(f"{section}.{name}.{key}", "present (a required parameter of the effect)")
        if ("start_s" in table) != ("end_s" in table):
            raise InputError(f"{section}.{name}", "both start_s and end_s, or neither")
        if "start_s" in table and not float(table["start_s"]) < float(table["end_s"]):
            raise InputError(f"{section}.{name}.end_s", f"> start_s ({table['start_s']})", table["end_s"])
        out[name] = {k: float(v) for k, v in table.items()}
    return out


def effect_hook(
    effects: Mapping[str, Mapping[str, float]], extra_terms: list[Any] | None = None
) -> EffectHook | None:
    """The loop blocks of the effects (encoder effects are the encoder's, not blocks).

    Command stages run in the library's stage order; ``start_s``/``end_s`` put an effect
    in a window. None where there is nothing to simulate beyond the MJCF.
    """
    stages: list[Any] = []
    terms: list[Any] = []
    items = [(EFFECTS[n](), dict(p)) for n, p in effects.items() if EFFECTS[n].acts_on != "encoder"]
    for effect, p in sorted(items, key=lambda x: x[0].stage_order):
        window = (p.pop("start_s"), p.pop("end_s")) if "start_s" in p else None
        block = effect.block(p)
        if effect.acts_on == "command":
            stages.append(block if window is None else WindowedStage(block, *window))
        else:
            terms.append(block if window is None else WindowedTerm(block, *window))
    terms.extend(extra_terms or [])
    if not stages and not terms:
        return None
    return EffectHook(stages=stages, terms=terms)


def block_parameters(name: str, reported: Mapping[str, float], joint: str = "hinge") -> dict[str, float]:
    """An effect's block parameters from a calibration's reported values (`Effect.parameters`).

    Asymmetric friction is reported as the two directions' levels; the block adds the
    difference to the direction with the higher level (the joint keeps the lower one as
    its Coulomb level: `coulomb_base`).
    """
    u = describe_units(joint)
    r = dict(reported)
    if name == "torque_bias":
        return {"torque_bias": r[f"torque_bias_{u['torque']}"]}
    if name == "torsional_stiffness":
        return {
            "stiffness": r[f"stiffness_{u['stiffness']}"],
            "neutral": r.get(f"neutral_{u['position']}", 0.0),
        }
    if name == "stribeck_friction":
        return {
            "stribeck": max(r[f"stribeck_{u['torque']}"], 0.0),
            "stribeck_velocity": r[f"stribeck_velocity_{u['speed']}"],
        }
    if name == "asymmetric_friction":
        c, v = u["coulomb"].split("_", 1)[1], u["viscous"].split("_", 1)[1]
        extra = r[f"coulomb_pos_{c}"] - r[f"coulomb_neg_{c}"]
        return {
            "coulomb_extra_pos": max(extra, 0.0),
            "coulomb_extra_neg": max(-extra, 0.0),
            "viscous_extra_pos": r[f"viscous_pos_{v}"] - r[f"viscous_neg_{v}"],
        }
    if name == "input_delay":
        return {"delay": r["input_delay_s"]}
    if name == "motor_inductance":
        return {"electrical_time_constant": r["electrical_time_constant_s"]}
    if name == "command_saturation":
        return {"saturation": r["saturation_V"]}
    if name == "cogging_torque":
        return {
            "cogging": r[f"cogging_{u['torque']}"],
            "cogging_period": r[f"cogging_period_{u['position']}"],
            "cogging_phase": r.get("cogging_phase_rad", 0.0),
        }
    if name == "periodic_disturbance":
        return {
            "disturbance": r[f"disturbance_{u['torque']}"],
            "disturbance_frequency": r["disturbance_frequency_hz"],
            "disturbance_phase": r.get("disturbance_phase_rad", 0.0),
        }
    if name == "encoder_hysteresis":
        return {"hysteresis": r.get("encoder_hysteresis_rad", r.get("hysteresis_rad", 0.0))}
    raise ValueError(f"{name} is not simulated as a block")


def coulomb_base(reported: Mapping[str, float], joint: str = "hinge") -> float | None:
    """The joint's Coulomb level where asymmetric friction is reported (the lower side)."""
    u = describe_units(joint)
    c = u["coulomb"].split("_", 1)[1]
    pos, neg = reported.get(f"coulomb_pos_{c}"), reported.get(f"coulomb_neg_{c}")
    if pos is None or neg is None:
        return None
    return max(min(pos, neg), 0.0)


def held_at_zero(reported: Mapping[str, float], joint: str = "hinge") -> dict[str, float]:
    """The nominal friction levels fitted below zero, by reported name, with their fitted
    values: a negative viscous damping or Coulomb level is not a physical model (it adds
    energy), and the simulated model and the calibrated MJCF both hold it at 0.

    The IDIM gives them on step-and-hold runs, where the drill sticks briefly at each
    reversal: the Coulomb column takes the sticks up with a level above the plant's and
    the viscous column pays it back (README, "What falls short", issue 12)."""
    u = describe_units(joint)
    return {
        k: float(reported[k])
        for k in (u["viscous"], u["coulomb"])
        if k in reported and math.isfinite(reported[k]) and reported[k] < 0.0
    }

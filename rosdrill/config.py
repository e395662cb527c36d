"""Experiment configuration: a TOML file, checked key by key.

Every key, its unit and default (the Ros-Drill case)::

    [run]
    seed = 0                      # int; draws the offset angle when not given
    description = "..."

    [reference]
    kind = "sine"                 # sine, multisine, chirp or step-hold
    amplitude_deg = 0.2           # A_d, >= 0 (sine, chirp)
    frequency_hz = 500.0          # f_d, > 0 (sine; the nominal frequency the judge uses)
    components = [[0.2, 500.0], [0.05, 170.0]]   # multisine: [amplitude_deg, frequency_hz] lines
    phases_deg = [0.0, 90.0]      # multisine: one phase per line (optional)
    fade_s = 0.01                 # multisine: raised-cosine fade-in (optional)
    start_hz = 10.0               # chirp: log sweep start_hz -> end_hz over loop.duration_s
    end_hz = 600.0
    levels_deg = [0.0, 0.5, -0.5] # step-hold: held levels, each hold_s long
    hold_s = 0.05
    ramp_s = 0.002                # step-hold: raised-cosine ramp of each step (optional)

    [encoder]
    counts_per_rev = 4000         # > 0 (resolution 360/counts_per_rev deg)
    offset_angle_deg = 0.045      # optional, in (0, resolution); drawn if absent
    quantizer = false             # true: offset = resolution / 2

    [loop]
    control_rate_hz = 20000.0     # period an integer multiple of the timestep
    duration_s = 0.2              # > 0

    [plant]
    model = "path/to/model.xml"   # optional, relative to this file
    physics_step_s = 5e-6         # optional: the physics step, in (0, 5e-5] s, dividing the
                                  # control period; the friction's time constant becomes
                                  # 2 x the step (plant.physics_variant; default the model's)
    inertia_kg_m2 = 1.2e-6        # optional overrides of the model's values
    viscous_Nm_s_per_rad = 2e-5
    coulomb_Nm = 1.5e-3
    torque_per_volt_Nm_per_V = 0.012

    [controller]
    name = "pid"                  # a registered controller
    [controller.params]           # keyword parameters of that controller
    kp_V_per_rad = 300.0

    [effects.input_delay]         # optional: effects beyond the MJCF, as loop blocks
    delay = 5e-5                  # the block's parameters, SI (rosdrill.identify.simmodel)
    [effects.stribeck_friction]
    stribeck = 1e-3
    stribeck_velocity = 2.0
    start_s = 0.05                # optional: acts for start_s <= t < end_s only
    end_s = 0.15
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rosdrill.io.errors import InputError, check_divides, check_seconds
from rosdrill.sim.plant import MAX_PHYSICS_STEP_S, OVERRIDABLE, check_plant_parameters

__all__ = ["ExperimentConfig", "check_physics_step", "load_config", "parse_config"]


@dataclass
class ExperimentConfig:
    seed: int | None = None
    description: str = "simulated Ros-Drill run"
    amplitude_deg: float = 0.2
    frequency_hz: float = 500.0
    counts_per_rev: int = 4000
    offset_angle_deg: float | None = None
    quantizer: bool = False
    control_rate_hz: float = 20_000.0
    duration_s: float = 0.2
    model: Path | None = None
    #: the physics step (s) the model is simulated at; None: the model's own
    physics_step_s: float | None = None
    plant_overrides: dict[str, float] = field(default_factory=dict)
    controller: str = "pid"
    controller_params: dict[str, Any] = field(default_factory=dict)
    #: effect -> block parameters (SI), simulated beside the MJCF (`rosdrill.identify.simmodel`)
    effects: dict[str, dict[str, float]] = field(default_factory=dict)
    #: the reference's kind and its keys as given (degrees at this edge; `reference` builds it)
    reference_kind: str = "sine"
    reference_params: dict[str, Any] = field(default_factory=dict)

    def reference(self) -> Any:
        """The set-point this configuration describes (SI: radians inside)."""
        from rosdrill.sim.reference import (
            ChirpReference,
            MultisineReference,
            SinusoidReference,
            StepHoldReference,
        )

        p, rad = self.reference_params, math.radians
        if self.reference_kind == "multisine":
            comps = tuple((rad(float(a)), float(f)) for a, f in p["components"])
            phases = tuple(rad(float(x)) for x in p.get("phases_deg", ()))
            return MultisineReference(comps, 0, phases, float(p.get("fade_s", 0.0)))
        if self.reference_kind == "chirp":
            return ChirpReference(
                rad(self.amplitude_deg), float(p["start_hz"]), float(p["end_hz"]), self.duration_s
            )
        if self.reference_kind == "step-hold":
            levels = tuple(rad(float(x)) for x in p["levels_deg"])
            return StepHoldReference(levels, float(p["hold_s"]), float(p.get("ramp_s", 0.0)))
        return SinusoidReference(rad(self.amplitude_deg), self.frequency_hz)

    def model_spec(self) -> Any:
        """The model as an `mujoco.MjSpec`: the file (None: the drill's asset) at its own
        physics step, or at ``physics_step_s`` (`rosdrill.sim.plant.physics_variant`: the
        friction's time constant follows the step); `InputError` naming ``plant.model``
        where the file is missing or does not parse."""
        from rosdrill.sim.plant import load_spec, physics_variant

        spec = load_spec(self.model)
        return spec if self.physics_step_s is None else physics_variant(self.physics_step_s, source=spec)

    def as_dict(self) -> dict[str, Any]:
        return {
            "run": {"seed": self.seed, "description": self.description},
            "reference": {
                "kind": self.reference_kind,
                "amplitude_deg": self.amplitude_deg,
                "frequency_hz": self.frequency_hz,
                **self.reference_params,
            },
            "encoder": {
                "counts_per_rev": self.counts_per_rev,
                "offset_angle_deg": self.offset_angle_deg,
                "quantizer": self.quantizer,
            },
            "loop": {"control_rate_hz": self.control_rate_hz, "duration_s": self.duration_s},
            "plant": {
                "model": str(self.model) if self.model else None,
                **({"physics_step_s": self.physics_step_s} if self.physics_step_s is not None else {}),
                **self.plant_overrides,
            },
            "controller": {"name": self.controller, "params": dict(self.controller_params)},
            "effects": {k: dict(v) for k, v in self.effects.items()},
        }


_CHECKS: dict[str, tuple[str, Any]] = {
    "int>=0": ("an integer >= 0", lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 0),
    "int>0": ("a positive integer", lambda v: isinstance(v, int) and not isinstance(v, bool) and v > 0),
    "float": ("a finite number", lambda v: _is_number(v)),
    "float>=0": ("a finite number >= 0", lambda v: _is_number(v) and v >= 0),
    "float>0": ("a finite number > 0", lambda v: _is_number(v) and v > 0),
    "bool": ("true or false", lambda v: isinstance(v, bool)),
    "str": ("a string", lambda v: isinstance(v, str)),
    "table": ("a table", lambda v: isinstance(v, dict)),
}

#: (section, key) -> (ExperimentConfig attribute, kind of value). The plant's physical
#: parameters are checked by the plant's own validator (`check_plant_parameters`).
SCHEMA: dict[tuple[str, str], tuple[str, str]] = {
    ("run", "seed"): ("seed", "int>=0"),
    ("run", "description"): ("description", "str"),
    ("reference", "amplitude_deg"): ("amplitude_deg", "float>=0"),
    ("reference", "frequency_hz"): ("frequency_hz", "float>0"),
    ("encoder", "counts_per_rev"): ("counts_per_rev", "int>0"),
    ("encoder", "offset_angle_deg"): ("offset_angle_deg", "float"),
    ("encoder", "quantizer"): ("quantizer", "bool"),
    ("loop", "control_rate_hz"): ("control_rate_hz", "float>0"),
    ("loop", "duration_s"): ("duration_s", "float>0"),
    ("plant", "model"): ("model", "str"),
    ("controller", "name"): ("controller", "str"),
    ("controller", "params"): ("controller_params", "table"),
}
_SECTIONS: dict[str, set[str]] = {}
for _section, _key in SCHEMA:
    _SECTIONS.setdefault(_section, set()).add(_key)
_SECTIONS["plant"] |= {*OVERRIDABLE, "physics_step_s"}  # the step: `check_physics_step`
#: reference kinds and the keys each takes beyond amplitude_deg and frequency_hz
#: (required, optional)
REFERENCE_KINDS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "sine": ((), ()),
    "multisine": (("components",), ("phases_deg", "fade_s")),
    "chirp": (("start_hz", "end_hz"), ()),
    "step-hold": (("levels_deg", "hold_s"), ("ramp_s",)),
}
_SECTIONS["reference"] |= {"kind"} | {k for req, opt in REFERENCE_KINDS.values() for k in (*req, *opt)}
_SECTIONS["effects"] = set()  # effect names, checked by `check_effects`


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _check_keys(raw: dict[str, Any]) -> None:
    for section, table in raw.items():
        if section not in _SECTIONS:
            raise InputError(section, f"a known section: {', '.join(_SECTIONS)}")
        if not isinstance(table, dict):
            raise InputError(section, "a table ([section])")
        if section == "effects":
            continue
        for key in table:
            if key not in _SECTIONS[section]:
                raise InputError(
                    f"{section}.{key}", f"a known key of [{section}]: {', '.join(sorted(_SECTIONS[section]))}"
                )


def parse_config(raw: dict[str, Any], base_dir: Path | None = None) -> ExperimentConfig:
    """Check a parsed TOML table key by key (`SCHEMA`) and build the configuration."""
    _check_keys(raw)
    cfg = ExperimentConfig()
    for (section, key), (attr, kind) in SCHEMA.items():
        if key not in raw.get(section, {}):
            continue
        value = raw[section][key]
        allowed, ok = _CHECKS[kind]
        if not ok(value):
            raise InputError(f"{section}.{key}", allowed, value)
        setattr(cfg, attr, float(value) if kind.startswith("float") else value)
    cfg.controller_params = dict(cfg.controller_params)
    if cfg.offset_angle_deg is not None:
        res_deg = 360.0 / cfg.counts_per_rev
        if not 0.0 < cfg.offset_angle_deg < res_deg:
            raise InputError(
                "encoder.offset_angle_deg",
                f"in (0, {res_deg:g}) deg, i.e. (0, resolution)",
                cfg.offset_angle_deg,
            )
        if cfg.quantizer:
            raise InputError("encoder.offset_angle_deg", "absent when encoder.quantizer = true")
    if "physics_step_s" in raw.get("plant", {}):
        step = raw["plant"]["physics_step_s"]
        if not _is_number(step):  # a number (TOML's), not text read as one
            raise InputError(
                "plant.physics_step_s", f"a number of seconds in (0, {MAX_PHYSICS_STEP_S:g}]", step
            )
        cfg.physics_step_s = check_physics_step(step, cfg.control_rate_hz)
    if cfg.model is not None:
        path = Path(cfg.model)
        cfg.model = base_dir / path if not path.is_absolute() and base_dir is not None else path
    plant = {k: v for k, v in raw.get("plant", {}).items() if k in OVERRIDABLE}
    for key, value in plant.items():  # one value per run; the plant checks the range
        if not _is_number(value):
            raise InputError(f"plant.{key}", "a finite number", value)
    cfg.plant_overrides = {k: float(v) for k, v in check_plant_parameters(plant).items()}
    cfg.reference_kind, cfg.reference_params = _reference(raw.get("reference", {}))
    from rosdrill.identify.simmodel import check_effects

    cfg.effects = check_effects(raw.get("effects", {}))
    return cfg


def check_physics_step(step_s: Any, control_rate_hz: float, field: str = "plant.physics_step_s") -> float:
    """A run's physics step: seconds in (0, `MAX_PHYSICS_STEP_S`] that divide the control
    period a whole number of times; `InputError` naming ``field`` otherwise."""
    step = check_seconds(step_s, 0.0, MAX_PHYSICS_STEP_S, field, lo_open=True)
    return check_divides(step, 1.0 / control_rate_hz, field, "the control period", step_s)


def _number_list(field: str, value: Any, min_len: int = 1) -> list[float]:
    if not isinstance(value, list) or len(value) < min_len or not all(_is_number(v) for v in value):
        raise InputError(field, f"a list of at least {min_len} finite numbers", value)
    return [float(v) for v in value]


def _reference(table: dict[str, Any]) -> tuple[str, dict[str, Any]]:
    """The reference's kind and its own keys, checked (each reference class checks its
    ranges again when it is built)."""
    kind = table.get("kind", "sine")
    if kind not in REFERENCE_KINDS:
        raise InputError("reference.kind", f"one of {', '.join(REFERENCE_KINDS)}", kind)
    required, optional = REFERENCE_KINDS[kind]
    own = {k for req, opt in REFERENCE_KINDS.values() for k in (*req, *opt)}
    for key in table:
        if key in own and key not in (*required, *optional):
            raise InputError(f"reference.{key}", f"absent for reference.kind = {kind!r}")
    for key in required:
        if key not in table:
            raise InputError(f"reference.{key}", f"present for reference.kind = {kind!r}")
    params: dict[str, Any] = {}
    if kind == "multisine":
        comps = table["components"]
        ok = isinstance(comps, list) and comps and all(isinstance(c, list) and len(c) == 2 for c in comps)
        if not ok:
            raise InputError("reference.components", "a list of [amplitude_deg, frequency_hz] pairs", comps)
        for a, f in comps:
            if not (_is_number(a) and a >= 0 and _is_number(f) and f > 0):
                raise InputError("reference.components", "amplitude_deg >= 0 and frequency_hz > 0", [a, f])
        params["components"] = [[float(a), float(f)] for a, f in comps]
        if "phases_deg" in table:
            phases = _number_list("reference.phases_deg", table["phases_deg"])
            if len(phases) != len(comps):
                raise InputError("reference.phases_deg", f"one phase per line ({len(comps)})", len(phases))
            params["phases_deg"] = phases
    if kind == "step-hold":
        params["levels_deg"] = _number_list("reference.levels_deg", table["levels_deg"])
    for key in ("fade_s", "start_hz", "end_hz", "hold_s", "ramp_s"):
        if key in table:
            v = table[key]
            strict = key in ("start_hz", "end_hz", "hold_s")
            if not (_is_number(v) and (v > 0 if strict else v >= 0)):
                raise InputError(
                    f"reference.{key}", "a finite number > 0" if strict else "a finite number >= 0", v
                )
            params[key] = float(v)
    if kind == "chirp" and params["start_hz"] == params["end_hz"]:
        raise InputError("reference.end_hz", "a frequency other than start_hz", params["end_hz"])
    if kind == "step-hold" and params.get("ramp_s", 0.0) >= params["hold_s"]:
        raise InputError(
            "reference.ramp_s", f"a ramp shorter than the hold ({params['hold_s']:g} s)", params["ramp_s"]
        )
    return kind, params


def load_config(path: str | Path) -> ExperimentConfig:
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError("--config", f"a readable TOML file ({exc.strerror})", str(path)) from None
    except UnicodeDecodeError:
        raise InputError("--config", "a UTF-8 text file", str(path)) from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError("--config", f"valid TOML ({exc})", str(path)) from None
    return parse_config(raw, base_dir=path.parent)

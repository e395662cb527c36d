"""Experiment configuration: a TOML file, checked key by key.

Every key, its unit and default (the Ros-Drill case)::

    [run]
    seed = 0                      # int; draws the offset angle when not given
    description = "..."

    [reference]
    amplitude_deg = 0.2           # A_d, >= 0
    frequency_hz = 500.0          # f_d, > 0

    [encoder]
    counts_per_rev = 4000         # > 0 (resolution 360/counts_per_rev deg)
    offset_angle_deg = 0.045      # optional, in (0, resolution); drawn if absent
    quantizer = false             # true: offset = resolution / 2

    [loop]
    control_rate_hz = 20000.0     # period an integer multiple of the timestep
    duration_s = 0.2              # > 0

    [plant]
    model = "path/to/model.xml"   # optional, relative to this file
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

from rosdrill.io.errors import InputError
from rosdrill.sim.plant import OVERRIDABLE, check_plant_parameters

__all__ = ["ExperimentConfig", "load_config", "parse_config"]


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
    plant_overrides: dict[str, float] = field(default_factory=dict)
    controller: str = "pid"
    controller_params: dict[str, Any] = field(default_factory=dict)
    #: effect -> block parameters (SI), simulated beside the MJCF (`rosdrill.identify.simmodel`)
    effects: dict[str, dict[str, float]] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {
            "run": {"seed": self.seed, "description": self.description},
            "reference": {"amplitude_deg": self.amplitude_deg, "frequency_hz": self.frequency_hz},
            "encoder": {
                "counts_per_rev": self.counts_per_rev,
                "offset_angle_deg": self.offset_angle_deg,
                "quantizer": self.quantizer,
            },
            "loop": {"control_rate_hz": self.control_rate_hz, "duration_s": self.duration_s},
            "plant": {"model": str(self.model) if self.model else None, **self.plant_overrides},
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
_SECTIONS["plant"] |= set(OVERRIDABLE)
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
    if cfg.model is not None:
        path = Path(cfg.model)
        cfg.model = base_dir / path if not path.is_absolute() and base_dir is not None else path
    plant = {k: v for k, v in raw.get("plant", {}).items() if k in OVERRIDABLE}
    for key, value in plant.items():  # one value per run; the plant checks the range
        if not _is_number(value):
            raise InputError(f"plant.{key}", "a finite number", value)
    cfg.plant_overrides = {k: float(v) for k, v in check_plant_parameters(plant).items()}
    from rosdrill.identify.simmodel import check_effects

    cfg.effects = check_effects(raw.get("effects", {}))
    return cfg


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

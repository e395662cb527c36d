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
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rosdrill.io.errors import InputError
from rosdrill.sim.plant import OVERRIDABLE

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
        }


def _number(section: str, key: str, value: Any, *, positive: bool = False, nonneg: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(f"{section}.{key}", "a finite number", value)
    if positive and not value > 0:
        raise InputError(f"{section}.{key}", "> 0", value)
    if nonneg and not value >= 0:
        raise InputError(f"{section}.{key}", ">= 0", value)
    return float(value)


_SECTIONS = {
    "run": {"seed", "description"},
    "reference": {"amplitude_deg", "frequency_hz"},
    "encoder": {"counts_per_rev", "offset_angle_deg", "quantizer"},
    "loop": {"control_rate_hz", "duration_s"},
    "plant": {"model", *OVERRIDABLE},
    "controller": {"name", "params"},
}


def parse_config(raw: dict[str, Any], base_dir: Path | None = None) -> ExperimentConfig:
    """Check a parsed TOML table and build the configuration."""
    cfg = ExperimentConfig()
    for section, table in raw.items():
        if section not in _SECTIONS:
            raise InputError(section, f"a known section: {', '.join(_SECTIONS)}")
        if not isinstance(table, dict):
            raise InputError(section, "a table ([section])")
        for key in table:
            if key not in _SECTIONS[section]:
                raise InputError(
                    f"{section}.{key}", f"a known key of [{section}]: {', '.join(sorted(_SECTIONS[section]))}"
                )
    run = raw.get("run", {})
    if "seed" in run:
        if isinstance(run["seed"], bool) or not isinstance(run["seed"], int) or run["seed"] < 0:
            raise InputError("run.seed", "an integer >= 0", run["seed"])
        cfg.seed = run["seed"]
    if "description" in run:
        cfg.description = str(run["description"])
    ref = raw.get("reference", {})
    if "amplitude_deg" in ref:
        cfg.amplitude_deg = _number("reference", "amplitude_deg", ref["amplitude_deg"], nonneg=True)
    if "frequency_hz" in ref:
        cfg.frequency_hz = _number("reference", "frequency_hz", ref["frequency_hz"], positive=True)
    enc = raw.get("encoder", {})
    if "counts_per_rev" in enc:
        c = enc["counts_per_rev"]
        if isinstance(c, bool) or not isinstance(c, int) or c <= 0:
            raise InputError("encoder.counts_per_rev", "a positive integer", c)
        cfg.counts_per_rev = c
    if "quantizer" in enc:
        if not isinstance(enc["quantizer"], bool):
            raise InputError("encoder.quantizer", "true or false", enc["quantizer"])
        cfg.quantizer = enc["quantizer"]
    if "offset_angle_deg" in enc:
        a = _number("encoder", "offset_angle_deg", enc["offset_angle_deg"])
        res_deg = 360.0 / cfg.counts_per_rev
        if not 0.0 < a < res_deg:
            raise InputError("encoder.offset_angle_deg", f"in (0, {res_deg:g}) deg, i.e. (0, resolution)", a)
        if cfg.quantizer:
            raise InputError("encoder.offset_angle_deg", "absent when encoder.quantizer = true")
        cfg.offset_angle_deg = a
    loop = raw.get("loop", {})
    if "control_rate_hz" in loop:
        cfg.control_rate_hz = _number("loop", "control_rate_hz", loop["control_rate_hz"], positive=True)
    if "duration_s" in loop:
        cfg.duration_s = _number("loop", "duration_s", loop["duration_s"], positive=True)
    plant = raw.get("plant", {})
    if "model" in plant:
        if not isinstance(plant["model"], str):
            raise InputError("plant.model", "a path string", plant["model"])
        p = Path(plant["model"])
        if not p.is_absolute() and base_dir is not None:
            p = base_dir / p
        cfg.model = p
    for key in OVERRIDABLE:
        if key in plant:
            cfg.plant_overrides[key] = _number(
                "plant",
                key,
                plant[key],
                nonneg=True,
                positive=key in ("inertia_kg_m2", "torque_per_volt_Nm_per_V"),
            )
    ctl = raw.get("controller", {})
    if "name" in ctl:
        if not isinstance(ctl["name"], str):
            raise InputError("controller.name", "a string", ctl["name"])
        cfg.controller = ctl["name"]
    if "params" in ctl:
        if not isinstance(ctl["params"], dict):
            raise InputError("controller.params", "a table")
        cfg.controller_params = dict(ctl["params"])
    return cfg


def load_config(path: str | Path) -> ExperimentConfig:
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError("--config", f"a readable TOML file ({exc.strerror})", str(path)) from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError("--config", f"valid TOML ({exc})", str(path)) from None
    return parse_config(raw, base_dir=path.parent)

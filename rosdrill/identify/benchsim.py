"""A simulated bench that spans what real benches produce (issue 12).

`bench.bench_run` is one bench: one multisine, the nominal plant, the default PID, one
noise level. A `BenchCase` states every choice of a run explicitly, so a family of
cases can be frozen as data (`rosdrill.identify.families`) and regenerated exactly:

- trajectory: a log chirp, a multisine with random phases, step-and-hold with rest
  phases, or the 500 Hz operating sine with an amplitude ramp (`rosdrill.sim.reference`);
- plant scale: inertia, torque per volt, Coulomb and viscous friction (MuJoCo model
  overrides: every body's inertia scaled by one factor);
- controller: ``pd-ff`` (PD plus model feed-forward, `controllers.pdff`), ``pid``
  (the default PID, gains scaled to the plant, no feed-forward) or ``pid-chatter``
  (a stiff PID whose derivative acts on the encoder steps: it chatters and touches
  the 10 V limit);
- bench-sensor noise (white, rad);
- hidden effects of the library, each optionally present only in a time window;
- an effect outside the library: ``second_mode`` (the pipette as a second body on a
  torsional spring) or ``quadratic_drag`` (a torque -c q'|q'|).

The run is the real closed loop (`rosdrill.sim.loop.run_closed_loop`); its sidecar
carries the plant's nominal parameters as the model and the whole case as metadata.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import mujoco
import numpy as np

from rosdrill.identify.bench import DELTA, _second_mode_spec
from rosdrill.identify.library import EFFECTS
from rosdrill.identify.simmodel import effect_hook
from rosdrill.io.errors import InputError, check_seconds, exit_on_input_error
from rosdrill.io.record import RunRecord, quantise_edges
from rosdrill.sim.blocks import EffectHook
from rosdrill.sim.control import make_controller
from rosdrill.sim.encoder import Encoder
from rosdrill.sim.loop import run_closed_loop
from rosdrill.sim.plant import MAX_PHYSICS_STEP_S, Plant, physics_variant
from rosdrill.sim.reference import (
    ChirpReference,
    MultisineReference,
    RampedSineReference,
    Reference,
    StepHoldReference,
)

__all__ = [
    "OUTSIDE",
    "BenchCase",
    "check_physics_step",
    "make_reference",
    "physics_step_from_cli",
    "run_case",
]

#: The nominal Ros-Drill (the asset): what the gains and the effect scales refer to.
NOMINAL_INERTIA = 1.2e-6
NOMINAL_KT = 0.012
OUTSIDE = ("second_mode", "quadratic_drag")
CONTROLLERS = ("pd-ff", "pid", "pid-chatter")


@dataclass(frozen=True)
class BenchCase:
    """Every choice of one simulated bench run (SI units; JSON-able with `as_dict`)."""

    name: str
    seed: int
    trajectory: dict[str, Any]
    inertia_kg_m2: float = NOMINAL_INERTIA
    torque_per_volt_Nm_per_V: float = NOMINAL_KT
    coulomb_Nm: float = 1.5e-3
    viscous_Nm_s_per_rad: float = 2.0e-5
    controller: str = "pid"
    noise_rad: float = 2e-6
    offset_over_resolution: float = 0.5
    hidden: dict[str, dict[str, float]] = field(default_factory=dict)
    #: effect -> (start, end) in seconds where it acts; absent: the whole run
    windows_s: dict[str, tuple[float, float]] = field(default_factory=dict)
    outside: str | None = None
    outside_params: dict[str, float] = field(default_factory=dict)
    duration_s: float = 2.0
    #: a clip level given as a share of the clean run's peak command (resolved at run time)
    saturation_share: float | None = None
    #: the reference sensor: "bench" (angle_ref_rad with noise_rad) or "none" (an
    #: encoder-only run, the Ros-Drill's case: issue 14)
    sensor: str = "bench"
    #: a capture timer's resolution (s): the run holds edge events latched on it; None: no edges
    edge_resolution_s: float | None = None

    def as_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["windows_s"] = {k: list(v) for k, v in self.windows_s.items()}
        # the sensor fields at their defaults are left out: the families frozen before
        # they existed stay byte for byte what they were
        if out["sensor"] == "bench":
            del out["sensor"]
        if out["edge_resolution_s"] is None:
            del out["edge_resolution_s"]
        return out

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> BenchCase:
        d = dict(d)
        d["windows_s"] = {k: (float(v[0]), float(v[1])) for k, v in d.get("windows_s", {}).items()}
        return cls(**d)

    @property
    def effects(self) -> list[str]:
        """The library effects the run holds (its ground truth)."""
        return sorted(self.hidden)


def make_reference(traj: dict[str, Any]) -> Reference:
    """A reference from its description (the ``describe()`` of the reference classes)."""
    kind = traj.get("kind")
    if kind == "chirp":
        return ChirpReference(traj["amplitude_rad"], traj["start_hz"], traj["end_hz"], traj["duration_s"])
    if kind == "multisine":
        comps = tuple((float(a), float(f)) for a, f in traj["components"])
        return MultisineReference(
            comps, int(traj.get("main", 0)), tuple(traj.get("phases_rad", ())), float(traj.get("fade_s", 0.0))
        )
    if kind == "step-hold":
        return StepHoldReference(tuple(traj["levels_rad"]), traj["hold_s"], traj.get("ramp_s", 0.0))
    if kind == "ramped-sine":
        return RampedSineReference(
            traj["start_amplitude_rad"], traj["end_amplitude_rad"], traj["frequency_hz"], traj["duration_s"]
        )
    raise InputError("trajectory.kind", "chirp, multisine, step-hold or ramped-sine", kind)


class _QuadraticDrag:
    """Outside the library: -c q'|q'| (air or fluid drag on the pipette)."""

    def __init__(self, c: float) -> None:
        self.c = c

    def torque(self, q: Any, qd: Any, t: float, sl: slice) -> Any:
        return -self.c * qd * abs(qd)

    def friction_level(self, qd: Any, sl: slice) -> Any:
        return 0.0


def _hook(case: BenchCase, hidden: dict[str, dict[str, float]]) -> EffectHook | None:
    effects = {
        n: {**p, **dict(zip(("start_s", "end_s"), case.windows_s.get(n, ()), strict=False))}
        for n, p in hidden.items()
    }
    drag = case.outside_params["drag_Nm_s2_per_rad2"] if case.outside == "quadratic_drag" else None
    return effect_hook(effects, [_QuadraticDrag(drag)] if drag is not None else None)


def declared_controller(case: BenchCase) -> tuple[str, dict[str, float]]:
    """The case's controller (a registered name and its parameters), its gains scaled to
    the plant (the same loop bandwidth): what the run's sidecar declares."""
    g = (case.inertia_kg_m2 / case.torque_per_volt_Nm_per_V) / (NOMINAL_INERTIA / NOMINAL_KT)
    if case.controller == "pid":
        return "pid", {"kp_V_per_rad": 300.0 * g, "ki_V_per_rad_s": 3.0e4 * g, "kd_V_s_per_rad": 0.25 * g}
    if case.controller == "pid-chatter":
        return "pid", {
            "kp_V_per_rad": 600.0 * g,
            "ki_V_per_rad_s": 6.0e4 * g,
            "kd_V_s_per_rad": 0.6 * g,
            "derivative_filter_s": 1.0e-5,
        }
    if case.controller == "pd-ff":
        rng = np.random.default_rng(case.seed + 7)  # the feed-forward model is a bit off
        err = rng.uniform(0.85, 1.15, 3)
        return "pd-feedforward", {
            "kp_V_per_rad": 300.0 * g,
            "kd_V_s_per_rad": 0.25 * g,
            "inertia_kg_m2": case.inertia_kg_m2 * float(err[0]),
            "viscous_Nm_s_per_rad": case.viscous_Nm_s_per_rad * float(err[1]),
            "coulomb_Nm": case.coulomb_Nm * float(err[2]),
            "torque_per_volt_Nm_per_V": case.torque_per_volt_Nm_per_V,
        }
    raise InputError("case.controller", f"one of {', '.join(CONTROLLERS)}", case.controller)


def _controller(case: BenchCase) -> Any:
    name, params = declared_controller(case)
    return make_controller(name, **params)


def _simulate(
    case: BenchCase,
    hidden: dict[str, dict[str, float]],
    model: mujoco.MjSpec | None = None,
    physics_step_s: float | None = None,
) -> RunRecord:
    spec = _second_mode_spec(physics_step_s) if case.outside == "second_mode" else model
    plant = Plant(
        1,
        spec,
        overrides={
            "inertia_kg_m2": case.inertia_kg_m2,
            "torque_per_volt_Nm_per_V": case.torque_per_volt_Nm_per_V,
            "coulomb_Nm": case.coulomb_Nm,
            "viscous_Nm_s_per_rad": case.viscous_Nm_s_per_rad,
        },
    )
    hyst = hidden.get("encoder_hysteresis", {}).get("hysteresis", 0.0)
    encoder = Encoder(4000, case.offset_over_resolution * DELTA, hyst)
    return run_closed_loop(
        plant,
        encoder,
        _controller(case),
        make_reference(case.trajectory),
        duration_s=case.duration_s,
        capture_edges=case.edge_resolution_s is not None,
        hook=_hook(case, hidden),
        description=f"simulated bench run {case.name} (rosdrill.identify.benchsim)",
    )


def check_physics_step(value: Any, field: str = "physics_step_s") -> float:
    """A bench run's physics step in seconds, in (0, MAX_PHYSICS_STEP_S]; `InputError`
    naming ``field`` otherwise (a string is read as a number, for a script's option)."""
    return check_seconds(value, 0.0, MAX_PHYSICS_STEP_S, field, lo_open=True)


#: The help of a bench script's ``--physics-step-s`` (`physics_step_from_cli`).
PHYSICS_STEP_HELP = (
    "the bench plant's physics step (default: the asset's, 2.5e-5 s; "
    "5e-6 s takes out the friction's early reversal, README: issue 12)"
)


def physics_step_from_cli(value: float | None, prog: str) -> float | None:
    """A bench script's ``--physics-step-s``, checked before anything runs: None stays
    None (the asset's step); out of range, one line on stderr and exit status 2
    (`exit_on_input_error`)."""
    if value is None:
        return None
    return exit_on_input_error(prog, check_physics_step, value, "--physics-step-s")


def run_case(
    case: BenchCase,
    *,
    truth: bool = False,
    model: mujoco.MjSpec | None = None,
    physics_step_s: float | None = None,
) -> RunRecord:
    """The case's run: the closed loop, the bench sensor's noise, the sidecar.

    Like a real bench's, the run holds the reference sensor's angle and not the true
    one (``truth=True`` keeps ``angle_true_rad``, for tests of the truth itself).
    ``model``: the drill's MJCF as an MjSpec in place of the asset; not with a second
    mode, which edits the asset. ``physics_step_s``: the asset at another physics step
    (`rosdrill.sim.plant.physics_variant`, with a second mode too). MuJoCo's friction
    reverses about one step early; at the asset's 2.5e-5 s an IDIM reads that as a
    delay on some 500 Hz runs, at 5e-6 s it does not (`scripts/friction_lead.py`).
    """
    if model is not None and case.outside == "second_mode":
        raise InputError("model", "the asset itself for a case with a second mode", "an MjSpec")
    if physics_step_s is not None:
        if model is not None:
            raise InputError("physics_step_s", "left out where a model is given", physics_step_s)
        physics_step_s = check_physics_step(physics_step_s)
        model = None if case.outside == "second_mode" else physics_variant(physics_step_s)
    for name in case.hidden:
        if name not in EFFECTS or name in ("inertia", "viscous_damping", "coulomb_friction"):
            raise InputError("case.hidden", "library effects beyond the nominal ones", name)
    hidden = {k: dict(v) for k, v in case.hidden.items()}
    if "command_saturation" in hidden and case.saturation_share is not None:
        clean = _simulate(
            case, {k: v for k, v in hidden.items() if k != "command_saturation"}, model, physics_step_s
        )
        hidden["command_saturation"] = {
            "saturation": case.saturation_share * float(np.max(np.abs(clean.command_V)))
        }
    if case.sensor not in ("bench", "none"):
        raise InputError("case.sensor", "bench or none", case.sensor)
    rec = _simulate(case, hidden, model, physics_step_s)
    rng = np.random.default_rng(case.seed)
    assert rec.angle_true_rad is not None
    noise = rng.normal(0.0, case.noise_rad, len(rec.time_s)) if case.noise_rad > 0 else 0.0
    rec.angle_ref_rad = rec.angle_true_rad + noise if case.sensor == "bench" else None
    quantise_edges(rec, case.edge_resolution_s)
    if not truth:
        rec.angle_true_rad = None
    rec.model = {
        "inertia_kg_m2": case.inertia_kg_m2,
        "viscous_Nm_s_per_rad": case.viscous_Nm_s_per_rad,
        "coulomb_Nm": case.coulomb_Nm,
        "joint": "hinge",
    }
    name, params = declared_controller(case)
    rec.metadata = {
        "case": case.as_dict(),
        "hidden": hidden,
        "seed": case.seed,
        "noise_rad": case.noise_rad,
        "controller_name": name,
        "controller_params": params,
        "reference": rec.metadata.get("reference", {}),
    }
    if physics_step_s is not None:
        rec.metadata["physics_step_s"] = float(physics_step_s)
    return rec

"""Simulated bench runs with an effect the model does not declare (for calibration tests).

A bench run is the real closed loop (`rosdrill.sim.loop`, the default PID) on the
Ros-Drill model following a calibration trajectory, a sum of sines at 7, 37, 130, 500
and 710 Hz (amplitudes 1.5, 0.8, 0.3, 0.2 and 0.05 deg; the 710 Hz line is what
separates a lag from a delay), with the reference angle recorded by a high-resolution
bench sensor (white noise, 2 microrad by default) beside the command and the encoder
counts. Hidden effects act in the simulation as the library describes them
(`rosdrill.identify.library`), each as a block on the loop (`rosdrill.sim.blocks`):
torques and friction levels on the joint each physics step, command stages (delay,
clip, lag) between controller and amplifier, and hysteresis in the encoder.
``second_mode`` adds what the library lacks: the pipette as a second body on a
torsional spring (a second mode near 310 Hz).
"""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np

from rosdrill.identify.library import EFFECTS
from rosdrill.io.errors import InputError
from rosdrill.io.record import RunRecord
from rosdrill.sim.blocks import EffectHook
from rosdrill.sim.control import make_controller
from rosdrill.sim.encoder import Encoder
from rosdrill.sim.loop import run_closed_loop
from rosdrill.sim.plant import DEFAULT_MODEL_PATH, Plant, physics_variant
from rosdrill.sim.reference import MultisineReference

__all__ = ["HIDDEN_RANGES", "bench_run", "draw_hidden", "effect_hook"]

DELTA = 2 * math.pi / 4000
COMPONENTS_DEG_HZ = ((1.5, 7.0), (0.8, 37.0), (0.3, 130.0), (0.2, 500.0), (0.05, 710.0))
FC = 1.5e-3

#: Ranges the hidden effects' parameters are drawn from (SI).
HIDDEN_RANGES: dict[str, dict[str, tuple[float, float]]] = {
    "torque_bias": {"torque_bias": (0.8 * FC, 2.0 * FC)},
    "torsional_stiffness": {"stiffness": (0.15, 0.4)},
    "stribeck_friction": {"stribeck": (2.0 * FC, 3.0 * FC), "stribeck_velocity": (2.0, 4.0)},
    "asymmetric_friction": {"coulomb_extra_pos": (0.5 * FC, 1.0 * FC), "viscous_extra_pos": (1.0e-4, 2.0e-4)},
    "input_delay": {"delay": (3e-5, 7e-5)},
    "motor_inductance": {"electrical_time_constant": (3e-5, 7e-5)},
    "command_saturation": {"saturation": (3.0, 4.0)},
    "cogging_torque": {
        "cogging": (1.0 * FC, 2.0 * FC),
        "cogging_period": (math.radians(0.6), math.radians(1.2)),
    },
    "periodic_disturbance": {"disturbance": (1.5 * FC, 3.0 * FC), "disturbance_frequency": (180.0, 320.0)},
    "encoder_hysteresis": {"hysteresis": (0.15 * DELTA, 0.3 * DELTA)},
}


def draw_hidden(effect: str, rng: np.random.Generator) -> dict[str, float]:
    """Random parameters for a hidden effect (sign of the bias random too)."""
    p = {k: float(rng.uniform(*r)) for k, r in HIDDEN_RANGES[effect].items()}
    if effect == "torque_bias" and rng.uniform() < 0.5:
        p["torque_bias"] = -p["torque_bias"]
    if effect == "input_delay":
        p["delay"] = round(p["delay"] / 1e-5) * 1e-5  # a whole number of physics steps
    return p


def _set3(joint: Any, name: str, value: float) -> None:
    try:
        setattr(joint, name, [value, 0.0, 0.0])
    except TypeError:
        setattr(joint, name, value)


def _second_mode_spec(timestep_s: float | None = None) -> mujoco.MjSpec:
    """The asset with the pipette as a second body on a torsional spring; at another
    physics step where given (`rosdrill.sim.plant.physics_variant`)."""
    spec = (
        mujoco.MjSpec.from_file(str(DEFAULT_MODEL_PATH))
        if timestep_s is None
        else physics_variant(timestep_s)
    )
    spec.compiler.fusestatic = False
    pip = spec.body("pipette")
    # A heavy tip on a torsional spring: J2 = 0.25 J1, mode near 310 Hz.
    pip.mass = 0.01
    pip.inertia = [1e-6, 1e-6, 3.0e-7]
    j = pip.add_joint()
    j.name = "pipette_twist"
    j.type = mujoco.mjtJoint.mjJNT_HINGE
    j.axis = [0, 0, 1]
    # MjsJoint.stiffness and .damping are 3-vectors in MuJoCo 4 (a, b, c of a x + b x|x| + c x^3).
    _set3(j, "stiffness", 3.0e-7 * (2 * math.pi * 310.0) ** 2 * 0.8)
    _set3(j, "damping", 2e-6)
    return spec


def effect_hook(hidden: dict[str, dict[str, Any]]) -> EffectHook | None:
    """The loop blocks of the given effects {name: parameters} (None where there are none)."""
    effects = [(EFFECTS[name](), p) for name, p in hidden.items()]
    if not effects:
        return None
    stages = sorted((e for e in effects if e[0].acts_on == "command"), key=lambda e: e[0].stage_order)
    return EffectHook(
        stages=[e.block(p) for e, p in stages],
        terms=[e.block(p) for e, p in effects if e.acts_on == "joint"],
    )


def bench_run(
    hidden: dict[str, dict[str, float]] | None = None,
    *,
    seed: int = 0,
    duration_s: float = 2.0,
    noise_rad: float = 2e-6,
    offset_over_resolution: float | None = None,
    second_mode: bool = False,
) -> RunRecord:
    """One bench run with the given hidden effects {name: parameters}."""
    hidden = dict(hidden or {})
    for name in hidden:
        if name not in HIDDEN_RANGES:
            raise InputError("hidden effect", f"one of {', '.join(HIDDEN_RANGES)}", name)
    rng = np.random.default_rng(seed)
    a_frac = float(rng.uniform(0.05, 0.95)) if offset_over_resolution is None else offset_over_resolution
    nominal = Plant().parameters
    plant = Plant(1, _second_mode_spec() if second_mode else None)
    encoder = Encoder(4000, a_frac * DELTA, hidden.get("encoder_hysteresis", {}).get("hysteresis", 0.0))
    reference = MultisineReference(tuple((math.radians(a), f) for a, f in COMPONENTS_DEG_HZ), main=3)
    rec = run_closed_loop(
        plant,
        encoder,
        make_controller("pid"),
        reference,
        duration_s=duration_s,
        capture_edges=False,
        hook=effect_hook({k: p for k, p in hidden.items() if EFFECTS[k].acts_on != "encoder"}),
        description="simulated bench run (rosdrill.identify.bench)",
    )
    n = len(rec.time_s)
    noise = rng.normal(0.0, noise_rad, n) if noise_rad > 0 else np.zeros(n)
    assert rec.angle_true_rad is not None
    rec.angle_ref_rad = rec.angle_true_rad + noise
    rec.model = {
        "inertia_kg_m2": nominal.inertia_kg_m2,
        "viscous_Nm_s_per_rad": nominal.viscous_Nm_s_per_rad,
        "coulomb_Nm": nominal.coulomb_Nm,
        "joint": "hinge",
    }
    rec.metadata = {"hidden": hidden, "second_mode": second_mode, "seed": seed, "noise_rad": noise_rad}
    return rec

"""Simulated bench runs with an effect the model does not declare (for calibration tests).

A bench run is a closed loop (the default PID) on the Ros-Drill model following a
calibration trajectory, a sum of sines at 7, 37, 130, 500 and 710 Hz (amplitudes 1.5,
0.8, 0.3, 0.2 and 0.05 deg; the 710 Hz line is what separates a lag from a delay), with the reference angle recorded by a high-resolution bench sensor
(white noise, 2 microrad by default) beside the command and the encoder counts.
Hidden effects act in the simulation as the library describes them
(`rosdrill.effects`): torques on the joint through ``qfrc_applied`` each physics
step, command transforms (delay, lag, clip) between controller and amplifier, and
hysteresis in the encoder. ``second_mode`` adds what the library lacks: the pipette
as a second body on a torsional spring (a second mode near 310 Hz).
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import mujoco
import numpy as np

from controllers.base import LoopContext
from controllers.pid import PID
from rosdrill.effects import EFFECTS
from rosdrill.encoder import EdgeEvents
from rosdrill.errors import InputError
from rosdrill.plant import DEFAULT_MODEL_PATH, MujocoPlant
from rosdrill.record import RunRecord

__all__ = ["HIDDEN_RANGES", "bench_run", "draw_hidden"]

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


def _reference(t: float) -> float:
    return sum(math.radians(a) * math.sin(2 * math.pi * f * t) for a, f in COMPONENTS_DEG_HZ)


def _set3(joint: Any, name: str, value: float) -> None:
    try:
        setattr(joint, name, [value, 0.0, 0.0])
    except TypeError:
        setattr(joint, name, value)


def _second_mode_model() -> mujoco.MjModel:
    spec = mujoco.MjSpec.from_file(str(DEFAULT_MODEL_PATH))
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
    return spec.compile()


def bench_run(
    hidden: dict[str, dict[str, float]] | None = None,
    *,
    seed: int = 0,
    duration_s: float = 2.0,
    noise_rad: float = 2e-6,
    offset_over_resolution: float | None = None,
    second_mode: bool = False,
    timestep_s: float | None = None,
) -> RunRecord:
    """One bench run with the given hidden effects {name: parameters}.

    ``timestep_s`` overrides the model's physics step (with the friction time constant
    kept at twice the step): the simulator's dry friction switches one step early, and
    a finer step shrinks that error where a friction-level effect must stand out.
    """
    hidden = dict(hidden or {})
    for name in hidden:
        if name not in HIDDEN_RANGES:
            raise InputError("hidden effect", f"one of {', '.join(HIDDEN_RANGES)}", name)
    rng = np.random.default_rng(seed)
    a_frac = float(rng.uniform(0.05, 0.95)) if offset_over_resolution is None else offset_over_resolution
    offset = a_frac * DELTA
    if second_mode:
        m = _second_mode_model()
    else:
        m = MujocoPlant().model
    if timestep_s is not None:
        m.opt.timestep = timestep_s
        m.dof_solref[:, 0] = 2 * timestep_s  # the friction constraint's time constant
    d = mujoco.MjData(m)
    plant_params = MujocoPlant().parameters
    h = m.opt.timestep
    rate = 20_000.0
    n_sub = round(1 / (rate * h))
    period = n_sub * h
    n = round(duration_s / period)
    pid = PID()
    pid.reset(LoopContext(period, DELTA, 10.0, math.radians(0.2), 500.0))
    torque_effects = [(EFFECTS[k](), p) for k, p in hidden.items() if EFFECTS[k].kind == "torque"]
    delay_steps = round(hidden["input_delay"]["delay"] / h) if "input_delay" in hidden else 0
    lag = hidden.get("motor_inductance", {}).get("electrical_time_constant")
    sat = hidden.get("command_saturation", {}).get("saturation")
    hyst = hidden.get("encoder_hysteresis", {}).get("hysteresis", 0.0)
    fifo: deque[float] = deque([0.0] * delay_steps)
    fc0 = float(m.dof_frictionloss[0])
    lag_state = 0.0
    count = 0
    half = hyst / 2

    def read(theta: float, c: int) -> int:
        while theta + offset - half >= (c + 1) * DELTA:
            c += 1
        while theta + offset + half < c * DELTA:
            c -= 1
        return c

    time_s = np.arange(n, dtype=np.float64) * period
    angle = np.empty(n)
    counts = np.empty(n, dtype=np.int64)
    command = np.empty(n)
    ref = np.empty(n)
    empty = EdgeEvents()
    count = read(0.0, int(math.floor(offset / DELTA)))
    for k in range(n):
        t_k = k * period
        theta = float(d.qpos[0])
        count = read(theta, count)
        angle[k] = theta
        counts[k] = count
        r = _reference(t_k)
        ref[k] = r
        u = pid.step(t_k, DELTA * count, r, empty)
        command[k] = u
        for j in range(n_sub):
            applied = u
            if delay_steps:
                fifo.append(u)
                applied = fifo.popleft()
            if sat is not None:
                applied = max(-sat, min(sat, applied))
            if lag is not None:
                # Exact: the lag's mean over the step (what a held ctrl must be), then its end value.
                decay = math.exp(-h / lag)
                mean = applied + (lag_state - applied) * lag / h * (1.0 - decay)
                lag_state = applied + (lag_state - applied) * decay
                applied = mean
            d.ctrl[0] = applied
            if torque_effects:
                q, qd, t = float(d.qpos[0]), float(d.qvel[0]), t_k + j * h
                d.qfrc_applied[0] = sum(e.apply_torque(q, qd, t, p) for e, p in torque_effects)
                m.dof_frictionloss[0] = fc0 + sum(e.friction_level(qd, p) for e, p in torque_effects)
            mujoco.mj_step(m, d)
    noise = rng.normal(0.0, noise_rad, n) if noise_rad > 0 else np.zeros(n)
    model: dict[str, Any] = {
        "inertia_kg_m2": plant_params.inertia_kg_m2,
        "viscous_Nm_s_per_rad": plant_params.viscous_Nm_s_per_rad,
        "coulomb_Nm": plant_params.coulomb_Nm,
        "joint": "hinge",
    }
    return RunRecord(
        time_s=time_s,
        command_V=command,
        encoder_counts=counts,
        counts_per_rev=4000,
        torque_per_volt_Nm_per_V=plant_params.torque_per_volt_Nm_per_V,
        description="simulated bench run (rosdrill.benchsim)",
        angle_true_rad=angle,
        reference_rad=ref,
        angle_ref_rad=angle + noise,
        offset_angle_rad=offset,
        model=model,
        metadata={"hidden": hidden, "second_mode": second_mode, "seed": seed, "noise_rad": noise_rad},
    )

"""Families of bench cases: the frozen held-out family and the tuning family (issue 12).

A family is a list of `BenchCase` drawn from one seed by `draw_family` and stored as
JSON. The held-out family (``tests/families/heldout.json``) was drawn and committed
before anything in the calibration was tuned; thresholds are tuned on the tuning
family (another seed), and figures are reported on the held-out one.

Composition (both families): clean runs, runs with one library effect (some present
only in part of the run), runs with two library effects, and runs with an effect
outside the library. Each case draws its trajectory family, plant scale, controller,
bench noise and offset angle at random within the ranges below.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from rosdrill.identify.bench import DELTA
from rosdrill.identify.benchsim import CONTROLLERS, NOMINAL_INERTIA, OUTSIDE, BenchCase
from rosdrill.identify.library import EFFECTS, NOMINAL

__all__ = [
    "COMPOSITION",
    "ENCODER_COMPOSITION",
    "FAMILY_DIR",
    "LIBRARY_EFFECTS",
    "draw_encoder_family",
    "draw_family",
    "load_family",
    "save_family",
]

FAMILY_DIR = Path(__file__).resolve().parents[2] / "tests" / "families"
#: every library effect beyond the nominal model, in the library's order
LIBRARY_EFFECTS = tuple(name for name in EFFECTS if name not in NOMINAL)
#: clean runs, runs per library effect, two-effect runs, runs per outside effect
COMPOSITION = {"clean": 10, "per_effect": 3, "two": 6, "per_outside": 2}
TRAJECTORIES = ("chirp", "multisine", "step-hold", "ramped-sine")
#: peak set-point speed (rad/s): a run file's counts may change by one count per
#: sample at most (31 rad/s at 20 kHz), and the nominal operating sine moves at 11
MAX_SPEED = 15.0
#: effects that may act in part of a run only (the encoder's hysteresis is always on)
WINDOWABLE = tuple(e for e in LIBRARY_EFFECTS if e != "encoder_hysteresis")
#: pairs left out of the two-effect draws: the library names them look-alikes of
#: each other (a bias inside an asymmetric friction; a lag and a delay at one line)
LOOKALIKE_PAIRS = {("asymmetric_friction", "torque_bias"), ("input_delay", "motor_inductance")}


def _trajectory(kind: str, rng: np.random.Generator, j_over_kt: float, duration_s: float) -> dict[str, Any]:
    volts = float(rng.uniform(2.5, 6.0))  # peak inertial command the trajectory asks for
    accel_per_volt = 1.0 / j_over_kt  # rad/s^2 per volt
    if kind == "chirp":
        f1 = float(rng.uniform(300.0, 600.0))
        amp = min(volts * accel_per_volt / (2 * math.pi * f1) ** 2, MAX_SPEED / (2 * math.pi * f1))
        return {
            "kind": "chirp",
            "amplitude_rad": amp,
            "start_hz": float(rng.uniform(5.0, 20.0)),
            "end_hz": f1,
            "duration_s": duration_s,
        }
    if kind == "multisine":
        n = int(rng.integers(4, 8))
        freqs = np.sort(np.exp(rng.uniform(math.log(5.0), math.log(750.0), n)))
        weights = freqs ** -float(rng.uniform(1.0, 2.0))
        weights /= float(np.sum(weights * (2 * np.pi * freqs) ** 2))
        amps = weights * volts * accel_per_volt
        amps *= min(1.0, MAX_SPEED / float(np.sum(amps * 2 * np.pi * freqs)))
        return {
            "kind": "multisine",
            "components": [[float(a), float(f)] for a, f in zip(amps, freqs, strict=True)],
            "main": int(np.argmax(amps * freqs)),
            "phases_rad": rng.uniform(0.0, 2 * math.pi, n).tolist(),
            "fade_s": 0.05,
        }
    if kind == "step-hold":
        hold = float(rng.uniform(0.08, 0.25))
        span = float(rng.uniform(4.0, 15.0)) * DELTA
        n_levels = int(math.ceil(duration_s / hold))
        levels = [0.0] + rng.uniform(-span, span, n_levels - 1).tolist()
        ramp = float(rng.uniform(0.004, 0.012))  # raised cosine: peak speed pi/2 x step / ramp
        return {"kind": "step-hold", "levels_rad": levels, "hold_s": hold, "ramp_s": ramp}
    if kind == "ramped-sine":
        amp = min(volts * accel_per_volt / (2 * math.pi * 500.0) ** 2, MAX_SPEED / (2 * math.pi * 500.0))
        return {
            "kind": "ramped-sine",
            "start_amplitude_rad": amp * float(rng.uniform(0.2, 0.5)),
            "end_amplitude_rad": amp,
            "frequency_hz": 500.0,
            "duration_s": duration_s,
        }
    raise ValueError(kind)


def _hidden(effect: str, rng: np.random.Generator, fc: float, j_scale: float) -> dict[str, float]:
    """An effect's parameters, scaled to the plant (torques to its Coulomb level)."""
    u = rng.uniform
    if effect == "torque_bias":
        return {"torque_bias": float(u(0.8, 2.0) * fc * (1 if u() < 0.5 else -1))}
    if effect == "torsional_stiffness":
        return {"stiffness": float(u(0.15, 0.4) * j_scale)}
    if effect == "stribeck_friction":
        return {"stribeck": float(u(1.0, 2.0) * fc), "stribeck_velocity": float(u(0.5, 3.0))}
    if effect == "asymmetric_friction":
        return {
            "coulomb_extra_pos": float(u(0.5, 1.0) * fc),
            "viscous_extra_pos": float(u(1e-4, 2e-4) * j_scale),
        }
    if effect == "input_delay":
        return {"delay": float(u(3e-5, 7e-5))}
    if effect == "motor_inductance":
        return {"electrical_time_constant": float(u(3e-5, 7e-5))}
    if effect == "command_saturation":
        return {}  # the level is resolved from saturation_share at run time
    if effect == "cogging_torque":
        return {"cogging": float(u(1.0, 2.0) * fc), "cogging_period": float(math.radians(u(0.3, 1.2)))}
    if effect == "periodic_disturbance":
        return {"disturbance": float(u(1.5, 3.0) * fc), "disturbance_frequency": float(u(180.0, 320.0))}
    if effect == "encoder_hysteresis":
        return {"hysteresis": float(u(0.15, 0.3) * DELTA)}
    raise ValueError(effect)


def _case(
    name: str,
    rng: np.random.Generator,
    seed: int,
    kind: str,
    effects: list[str],
    outside: str | None,
    windowed: bool,
    duration_s: float = 2.0,
) -> BenchCase:
    j = float(math.exp(rng.uniform(math.log(1e-7), math.log(1e-6))))
    kt = float(np.clip(j / 1e-4 * math.exp(rng.uniform(math.log(0.5), math.log(2.0))), 1e-3, 1.2e-2))
    fc = kt * float(rng.uniform(0.06, 0.2))
    j_scale = j / NOMINAL_INERTIA
    fv = 2e-5 * j_scale * float(rng.uniform(0.5, 2.0))
    controller = str(rng.choice(list(CONTROLLERS), p=[0.4, 0.4, 0.2]))
    hidden = {e: _hidden(e, rng, fc, j_scale) for e in effects}
    windows: dict[str, tuple[float, float]] = {}
    if windowed:
        e = effects[0]
        start = float(rng.uniform(0.1, 0.9))
        windows[e] = (start, min(start + float(rng.uniform(0.6, 1.0)), duration_s))
    outside_params: dict[str, float] = {}
    if outside == "quadratic_drag":
        # about one Coulomb level at the run's typical top speed
        outside_params["drag_Nm_s2_per_rad2"] = float(fc * rng.uniform(0.5, 1.5) / 10.0**2)
    return BenchCase(
        name=name,
        seed=seed,
        trajectory=_trajectory(kind, rng, j / kt, duration_s),
        inertia_kg_m2=j,
        torque_per_volt_Nm_per_V=kt,
        coulomb_Nm=fc,
        viscous_Nm_s_per_rad=fv,
        controller=controller,
        noise_rad=float(rng.uniform(0.0, 5e-6)),
        offset_over_resolution=float(rng.uniform(0.05, 0.95)),
        hidden=hidden,
        windows_s=windows,
        outside=outside,
        outside_params=outside_params,
        duration_s=duration_s,
        saturation_share=float(rng.uniform(0.55, 0.8)) if "command_saturation" in effects else None,
    )


def draw_family(seed: int, composition: dict[str, int] | None = None) -> list[BenchCase]:
    """A family of cases from one seed (deterministic)."""
    comp = dict(COMPOSITION, **(composition or {}))
    rng = np.random.default_rng(seed)
    plan: list[tuple[str, list[str], str | None, bool]] = []
    plan += [(f"clean-{i}", [], None, False) for i in range(comp["clean"])]
    for e in LIBRARY_EFFECTS:
        for i in range(comp["per_effect"]):
            plan.append((f"{e}-{i}", [e], None, e in WINDOWABLE and i == comp["per_effect"] - 1))
    pairs = [
        (a, b)
        for ai, a in enumerate(LIBRARY_EFFECTS)
        for b in LIBRARY_EFFECTS[ai + 1 :]
        if (a, b) not in LOOKALIKE_PAIRS and (b, a) not in LOOKALIKE_PAIRS
    ]
    for i in rng.choice(len(pairs), comp["two"], replace=False):
        a, b = pairs[int(i)]
        plan.append((f"{a}+{b}", [a, b], None, False))
    for o in OUTSIDE:
        plan += [(f"{o}-{i}", [], o, False) for i in range(comp["per_outside"])]
    kinds = rng.permutation(np.resize(np.array(TRAJECTORIES), len(plan)))  # balanced
    cases = []
    for k, (name, effects, outside, windowed) in enumerate(plan):
        kind = str(kinds[k])
        cases.append(_case(name, rng, seed * 1000 + k, kind, effects, outside, windowed))
    return cases


#: the encoder-only families (issue 14): no reference sensor, edges latched at 1 us;
#: clean runs, two runs per library effect (one of them windowed), one per outside effect
ENCODER_COMPOSITION = {"clean": 8, "per_effect": 2, "two": 0, "per_outside": 1}
ENCODER_EDGE_RESOLUTION_S = 1e-6


def draw_encoder_family(seed: int, composition: dict[str, int] | None = None) -> list[BenchCase]:
    """An encoder-only family: `draw_family`'s cases without a reference sensor, with
    edge events latched at `ENCODER_EDGE_RESOLUTION_S`."""
    from dataclasses import replace

    cases = draw_family(seed, dict(ENCODER_COMPOSITION, **(composition or {})))
    return [replace(c, sensor="none", edge_resolution_s=ENCODER_EDGE_RESOLUTION_S) for c in cases]


def save_family(cases: list[BenchCase], path: Path) -> None:
    path.write_text(json.dumps([c.as_dict() for c in cases], indent=1) + "\n")


def load_family(name_or_path: str | Path) -> list[BenchCase]:
    """A family by name (``heldout``, ``tuning``: the files in tests/families) or path."""
    path = Path(name_or_path)
    if not path.suffix:
        path = FAMILY_DIR / f"{name_or_path}.json"
    return [BenchCase.from_dict(d) for d in json.loads(path.read_text())]

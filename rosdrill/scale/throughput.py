"""Throughput of the closed loop, measured side by side in one run.

Unit: rotor-steps per second, one rotor-step being one drill advanced by one physics
timestep (1e-5 s of simulated time) with the loop around it. Same model and timestep
throughout:

- scalar: `rosdrill.sim.loop.run_closed_loop`, N = 1, PID, encoder with edge capture;
- batched: the same loop with N drills (`rosdrill.sim.plant.Plant`), one vectorised
  PID and encoder;
- physics limit: bare mj_step on the same batched models (same threads), no encoder,
  no controller, no recording;
- scipy: what a user would otherwise write, `scipy.integrate.solve_ivp` (RK45) over
  each control interval of the same closed loop (same inertia, damping, Coulomb
  friction as F_c tanh(omega / 1e-3 rad/s), encoder sampled at the control rate, PID).
"""

from __future__ import annotations

import math
import os
import platform
import time
from typing import Any

import numpy as np

from rosdrill import case
from rosdrill.io.record import EdgeEvents
from rosdrill.sim.control import LoopContext, make_controller
from rosdrill.sim.encoder import Encoder
from rosdrill.sim.loop import run_closed_loop
from rosdrill.sim.plant import MujocoPlant, Plant
from rosdrill.sim.reference import SinusoidReference

__all__ = ["run_bench"]

REF = SinusoidReference(case.AMPLITUDE_RAD, case.FREQUENCY_HZ)
DELTA = case.RESOLUTION_RAD


def _scalar(duration_s: float) -> float:
    plant = MujocoPlant()
    enc = Encoder(case.COUNTS_PER_REV, 0.3 * DELTA)
    t0 = time.perf_counter()
    run_closed_loop(plant, enc, make_controller("pid"), REF, duration_s=duration_s)
    wall = time.perf_counter() - t0
    return duration_s / plant.parameters.timestep_s / wall


def _batched(n: int, duration_s: float, threads: int | None) -> tuple[float, float, int]:
    plant = Plant(n, threads=threads)
    offsets = np.random.default_rng(0).uniform(0.01, 0.99, n) * DELTA
    h = plant.parameters.timestep_s
    t0 = time.perf_counter()
    run_closed_loop(
        plant, Encoder(case.COUNTS_PER_REV, offsets), make_controller("pid"), REF, duration_s=duration_s
    )
    loop = n * duration_s / h / (time.perf_counter() - t0)
    plant.reset()
    for d in plant.datas:
        d.ctrl[:] = 3.0
    steps = round(duration_s / h)
    t0 = time.perf_counter()
    plant.step_bare(steps)
    limit = n * steps / (time.perf_counter() - t0)
    threads_used = len(plant.models)
    plant.close()
    return loop, limit, threads_used


def _scipy(duration_s: float) -> float:
    from scipy.integrate import solve_ivp

    p = MujocoPlant().parameters
    j, b, fc, kt = p.inertia_kg_m2, p.viscous_Nm_s_per_rad, p.coulomb_Nm, p.torque_per_volt_Nm_per_V
    enc = Encoder(case.COUNTS_PER_REV, 0.3 * DELTA)
    pid = make_controller("pid")
    period = 1.0 / case.CONTROL_RATE_HZ
    limit = case.COMMAND_LIMIT_V
    pid.reset(LoopContext(period, DELTA, limit, REF.amplitude_rad, REF.frequency_hz))
    x = np.zeros(2)
    n = round(duration_s / period)
    t0 = time.perf_counter()
    for k in range(n):
        t = k * period
        u = min(max(pid.step(t, enc.resolution_rad * enc.count(x[0]), REF(t), EdgeEvents()), -limit), limit)

        def rhs(_t: float, y: np.ndarray, u: float = u) -> list[float]:
            return [y[1], (kt * u - b * y[1] - fc * math.tanh(y[1] / 1e-3)) / j]

        sol = solve_ivp(rhs, (t, t + period), x, method="RK45", rtol=1e-8, atol=1e-12)
        x = sol.y[:, -1]
    wall = time.perf_counter() - t0
    return duration_s / p.timestep_s / wall


def run_bench(
    n: int = 1000, threads: int | None = None, quick: bool = False, repeats: int = 3
) -> dict[str, Any]:
    """Each figure is the median of ``repeats`` runs, the four kinds interleaved so that
    a burst of load on the (shared) machine hits them alike; the spread is reported."""
    scalar_s = 0.01 if quick else 0.1
    batched_s = 0.001 if quick else 0.01
    scipy_s = 0.002 if quick else 0.01
    repeats = 1 if quick else repeats
    _scalar(0.002)  # warm-up (imports, caches)
    runs: dict[str, list[float]] = {"scalar": [], "batched": [], "limit": [], "scipy": []}
    threads_used = 1
    for _ in range(repeats):
        runs["scalar"].append(_scalar(scalar_s))
        batched, limit, threads_used = _batched(n, batched_s, threads)
        runs["batched"].append(batched)
        runs["limit"].append(limit)
        runs["scipy"].append(_scipy(scipy_s))
    med = {k: float(np.median(v)) for k, v in runs.items()}
    return {
        "scalar_steps_per_s": med["scalar"],
        "batched_steps_per_s": med["batched"],
        "physics_limit_steps_per_s": med["limit"],
        "scipy_steps_per_s": med["scipy"],
        "batched_over_scalar": med["batched"] / med["scalar"],
        "batched_over_limit": med["batched"] / med["limit"],
        "batched_over_scipy": med["batched"] / med["scipy"],
        "spread": {k: [float(min(v)), float(max(v))] for k, v in runs.items()},
        "repeats": repeats,
        "n": n,
        "threads": threads_used,
        "simulated_s": {"scalar": scalar_s, "batched": batched_s, "scipy": scipy_s},
        "machine": {
            "cpu_count": os.cpu_count(),
            "platform": platform.platform(),
            "processor": platform.processor(),
        },
    }

"""Throughput of the closed loop in simulated drill-seconds per wall second, side by side.

Four loops of the same drill (inertia, damping, Coulomb friction, 20 kHz PID on the
encoder, command held over each control period), measured in one run:

- scalar: `rosdrill.sim.loop.run_closed_loop`, one drill, encoder with edge capture;
- batched: the same loop with N drills (`rosdrill.sim.plant.Plant`, ``threads``
  threads), one vectorised PID and encoder;
- physics limit: bare ``mj_step`` on the same batched models (same threads), no
  encoder, no controller, no recording;
- scipy: the loop a user would otherwise write, ``scipy.integrate.solve_ivp`` (RK45,
  rtol 1e-8, atol 1e-10 rad and 1e-7 rad/s) over each control interval, friction
  F_c tanh(omega / 1e-3 rad/s), encoder sampled at the control rate, the same PID.

Before it is timed, every loop passes one accuracy check: a 500 Hz command of 3.6 V
held over each control period, driven through that loop's own machinery, against the
exact held-input solution with Coulomb stick (`rosdrill.analysis.exact`); the
amplitude and the phase of the last 10 cycles must lie within 0.5 % and 0.5 deg. A
loop that fails is reported as failing, and not timed.
"""

from __future__ import annotations

import math
import os
import platform
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from rosdrill import case
from rosdrill.analysis.exact import held_response_error
from rosdrill.io.record import EdgeEvents
from rosdrill.sim.control import LoopContext, make_controller
from rosdrill.sim.encoder import Encoder
from rosdrill.sim.loop import run_closed_loop
from rosdrill.sim.plant import MujocoPlant, Plant
from rosdrill.sim.reference import SinusoidReference

__all__ = ["ACCURACY_LIMITS", "run_bench"]

REF = SinusoidReference(case.AMPLITUDE_RAD, case.FREQUENCY_HZ)
DELTA = case.RESOLUTION_RAD
PERIOD_S = 1.0 / case.CONTROL_RATE_HZ
CHECK_FREQUENCY_HZ = 500.0
CHECK_AMPLITUDE_V = 3.6
CHECK_DURATION_S = 0.06
#: the accuracy gate: amplitude error (fraction) and phase error (deg) at 500 Hz
ACCURACY_LIMITS = {"amplitude_error": 5e-3, "phase_error_deg": 0.5}


class _OpenLoop:
    """The check's command, u_k = U sin(omega t_k), for one drill or N (vectorised)."""

    vectorised = True

    def reset(self, context: LoopContext) -> None:
        pass

    def step(self, time_s: float, measured_angle_rad: Any, reference_rad: float, edges: EdgeEvents) -> Any:
        u = CHECK_AMPLITUDE_V * math.sin(2 * math.pi * CHECK_FREQUENCY_HZ * time_s)
        if isinstance(measured_angle_rad, np.ndarray) and measured_angle_rad.size > 1:
            return np.full(measured_angle_rad.shape, u)
        return u


def _check_commands() -> np.ndarray:
    n = round(CHECK_DURATION_S / PERIOD_S)
    return CHECK_AMPLITUDE_V * np.sin(2 * math.pi * CHECK_FREQUENCY_HZ * np.arange(n) * PERIOD_S)


def _accuracy(theta_at_samples: np.ndarray) -> dict[str, float]:
    """Worst amplitude and phase error over the drills, (samples + 1, drills) angles."""
    p = MujocoPlant().parameters
    u = _check_commands()
    worst_amp, worst_phase = 0.0, 0.0
    for col in np.atleast_2d(theta_at_samples.T):
        rel, dphi = held_response_error(col, u, PERIOD_S, p, CHECK_FREQUENCY_HZ)
        worst_amp = rel if abs(rel) > abs(worst_amp) else worst_amp
        worst_phase = dphi if abs(dphi) > abs(worst_phase) else worst_phase
    return {"amplitude_error": worst_amp, "phase_error_deg": worst_phase}


def _passes(acc: dict[str, float]) -> bool:
    return all(abs(acc[k]) <= lim for k, lim in ACCURACY_LIMITS.items())


def _loop_angles(plant: Plant, offsets: Any) -> np.ndarray:
    """The check through run_closed_loop: angles at the samples, plus the final one."""
    rec = run_closed_loop(
        plant, Encoder(case.COUNTS_PER_REV, offsets), _OpenLoop(), REF, duration_s=CHECK_DURATION_S
    )
    assert rec.angle_true_rad is not None
    theta = rec.angle_true_rad.reshape(len(rec.time_s), -1)
    return np.vstack([theta, plant.angle_rad[None, :]])


# -- the loops, timed --------------------------------------------------------------------
def _scalar(duration_s: float) -> float:
    plant = MujocoPlant()
    enc = Encoder(case.COUNTS_PER_REV, 0.3 * DELTA)
    t0 = time.perf_counter()
    run_closed_loop(plant, enc, make_controller("pid"), REF, duration_s=duration_s)
    return duration_s / (time.perf_counter() - t0)


def _offsets(n: int) -> np.ndarray:
    return np.random.default_rng(0).uniform(0.01, 0.99, n) * DELTA


def _batched(plant: Plant, duration_s: float) -> float:
    enc = Encoder(case.COUNTS_PER_REV, _offsets(plant.n))
    t0 = time.perf_counter()
    run_closed_loop(plant, enc, make_controller("pid"), REF, duration_s=duration_s)
    return plant.n * duration_s / (time.perf_counter() - t0)


def _limit(plant: Plant, duration_s: float) -> float:
    plant.reset()
    plant.set_command(np.full(plant.n, 3.0))
    steps = round(duration_s / plant.parameters.timestep_s)
    t0 = time.perf_counter()
    plant.step_bare(steps)
    return plant.n * duration_s / (time.perf_counter() - t0)


def _limit_angles(plant: Plant) -> np.ndarray:
    """The check on the bare physics: the command set, then the steps of one period."""
    plant.reset()
    n_sub = round(PERIOD_S / plant.parameters.timestep_s)
    u = _check_commands()
    out = np.empty((len(u) + 1, plant.n))
    out[0] = plant.angle_rad
    for k, uk in enumerate(u):
        plant.set_command(np.full(plant.n, uk))
        plant.step_bare(n_sub)
        out[k + 1] = plant.angle_rad
    return out


def _scipy_loop(duration_s: float, command: Callable[[float, float], float] | None = None) -> np.ndarray:
    """The user's loop: solve_ivp over each control interval; angles at the samples.

    ``command(t, measured)`` replaces the PID (the accuracy check's open loop).
    """
    from scipy.integrate import solve_ivp

    p = MujocoPlant().parameters
    j, b, fc, kt = p.inertia_kg_m2, p.viscous_Nm_s_per_rad, p.coulomb_Nm, p.torque_per_volt_Nm_per_V
    enc = Encoder(case.COUNTS_PER_REV, 0.3 * DELTA)
    pid = make_controller("pid")
    limit = case.COMMAND_LIMIT_V
    pid.reset(LoopContext(PERIOD_S, DELTA, limit, REF.amplitude_rad, REF.frequency_hz))
    no_edges = EdgeEvents()
    x = np.zeros(2)
    n = round(duration_s / PERIOD_S)
    out = np.empty(n + 1)
    out[0] = 0.0
    for k in range(n):
        t = k * PERIOD_S
        measured = enc.resolution_rad * enc.count(x[0])
        u = command(t, measured) if command else pid.step(t, measured, REF(t), no_edges)
        u = min(max(u, -limit), limit)

        def rhs(_t: float, y: np.ndarray, u: float = u) -> list[float]:
            return [y[1], (kt * u - b * y[1] - fc * math.tanh(y[1] / 1e-3)) / j]

        sol = solve_ivp(rhs, (t, t + PERIOD_S), x, method="RK45", rtol=1e-8, atol=[1e-10, 1e-7])
        x = sol.y[:, -1]
        out[k + 1] = x[0]
    return out


def _scipy(duration_s: float) -> float:
    t0 = time.perf_counter()
    _scipy_loop(duration_s)
    return duration_s / (time.perf_counter() - t0)


def _scipy_angles() -> np.ndarray:
    def command(t: float, measured: float) -> float:
        return CHECK_AMPLITUDE_V * math.sin(2 * math.pi * CHECK_FREQUENCY_HZ * t)

    return _scipy_loop(CHECK_DURATION_S, command)[:, None]


# -- the bench -----------------------------------------------------------------------------
def run_bench(
    n: int = 1000, threads: int | None = 2, quick: bool = False, repeats: int = 3
) -> dict[str, Any]:
    """Check every loop's accuracy, then time the ones that pass, interleaved.

    Each figure is the median of ``repeats`` runs, the loops interleaved so that a
    burst of load on the (shared) machine hits them alike; the spread is reported.
    """
    scalar_s = 0.02 if quick else 0.1
    batched_s = 0.002 if quick else 0.01
    scipy_s = 0.002 if quick else 0.01
    repeats = 1 if quick else repeats
    batch = Plant(n, threads=threads)
    accuracy = {
        "scalar": _accuracy(_loop_angles(MujocoPlant(), 0.3 * DELTA)),
        "batched": _accuracy(_loop_angles(batch, _offsets(n))),
        "physics_limit": _accuracy(_limit_angles(batch)),
        "scipy": _accuracy(_scipy_angles()),
    }
    passed = {k: _passes(v) for k, v in accuracy.items()}
    timers: dict[str, Callable[[], float]] = {
        "scalar": lambda: _scalar(scalar_s),
        "batched": lambda: _batched(batch, batched_s),
        "physics_limit": lambda: _limit(batch, batched_s),
        "scipy": lambda: _scipy(scipy_s),
    }
    runs: dict[str, list[float]] = {k: [] for k in timers if passed[k]}
    for _ in range(repeats):
        for name in runs:
            runs[name].append(timers[name]())
    threads_used = len(batch.models)
    batch.close()
    med = {k: float(np.median(v)) for k, v in runs.items()}

    def ratio(a: str, b: str) -> float | None:
        return med[a] / med[b] if a in med and b in med else None

    return {
        "unit": "simulated drill-seconds per wall second",
        "scalar_sim_s_per_s": med.get("scalar"),
        "batched_sim_s_per_s": med.get("batched"),
        "physics_limit_sim_s_per_s": med.get("physics_limit"),
        "scipy_sim_s_per_s": med.get("scipy"),
        "batched_over_scalar": ratio("batched", "scalar"),
        "batched_over_limit": ratio("batched", "physics_limit"),
        "batched_over_scipy": ratio("batched", "scipy"),
        "accuracy": {k: {**v, "passes": passed[k]} for k, v in accuracy.items()},
        "accuracy_limits": ACCURACY_LIMITS,
        "failing": sorted(k for k, ok in passed.items() if not ok),
        "spread": {k: [float(min(v)), float(max(v))] for k, v in runs.items()},
        "repeats": repeats,
        "n": n,
        "threads": threads_used,
        "timestep_s": MujocoPlant().parameters.timestep_s,
        "simulated_s": {"scalar": scalar_s, "batched": batched_s, "scipy": scipy_s},
        "machine": {
            "cpu_count": os.cpu_count(),
            "platform": platform.platform(),
            "processor": platform.processor(),
        },
    }

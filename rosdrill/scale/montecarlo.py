"""Monte Carlo of a controller on the Ros-Drill case over offset angle and plant spread.

Each trial: offset angle a ~ U(0, Delta); inertia, viscous damping, Coulomb friction
and torque per volt each scaled by an independent U(1 - spread, 1 + spread); the
closed loop from rest for ``duration_s`` at 20 kHz, on the asset at its own physics step
or at ``physics_step_s`` (`rosdrill.sim.plant.physics_variant`); outcome judged on the
true angle over the last ``judge_cycles`` cycles. Trial i draws from ``default_rng([seed, i])``, so a
trial's outcome does not depend on how many trials run or in which process.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from rosdrill.analysis.outcome import judge
from rosdrill.case import CONTROL_RATE_HZ
from rosdrill.io.errors import InputError
from rosdrill.scale.workers import process_pool
from rosdrill.sim.control import make_controller
from rosdrill.sim.encoder import Encoder
from rosdrill.sim.loop import run_closed_loop
from rosdrill.sim.plant import MujocoPlant, physics_variant
from rosdrill.sim.reference import SinusoidReference

__all__ = ["MonteCarloSettings", "run_montecarlo", "run_trial", "summarise"]


@dataclass(frozen=True)
class MonteCarloSettings:
    controller: str
    controller_params: tuple[tuple[str, Any], ...] = ()
    amplitude_deg: float = 0.2
    frequency_hz: float = 500.0
    counts_per_rev: int = 4000
    spread: float = 0.2
    duration_s: float = 0.24
    judge_cycles: int = 20
    settle_band: float = 0.02
    n_steps: int = 2
    physics_step_s: float | None = None  # None: the asset's own (2.5e-5 s)

    def __post_init__(self) -> None:
        if self.physics_step_s is not None:
            from rosdrill.config import check_physics_step

            step = check_physics_step(self.physics_step_s, CONTROL_RATE_HZ, "physics_step_s")
            object.__setattr__(self, "physics_step_s", step)


def run_trial(settings: MonteCarloSettings, seed: int, index: int) -> dict[str, Any]:
    """One closed loop; returns its parameters and outcome."""
    rng = np.random.default_rng([seed, index])
    delta = 2 * math.pi / settings.counts_per_rev
    encoder = Encoder.with_random_offset(settings.counts_per_rev, rng)
    nominal = MujocoPlant().parameters
    factors = rng.uniform(1 - settings.spread, 1 + settings.spread, 4)
    overrides = {
        "inertia_kg_m2": nominal.inertia_kg_m2 * factors[0],
        "viscous_Nm_s_per_rad": nominal.viscous_Nm_s_per_rad * factors[1],
        "coulomb_Nm": nominal.coulomb_Nm * factors[2],
        "torque_per_volt_Nm_per_V": nominal.torque_per_volt_Nm_per_V * factors[3],
    }
    step = settings.physics_step_s
    plant = MujocoPlant(None if step is None else physics_variant(step), overrides=overrides)
    controller = make_controller(settings.controller, **dict(settings.controller_params))
    amp = math.radians(settings.amplitude_deg)
    t0 = time.perf_counter()
    rec = run_closed_loop(
        plant,
        encoder,
        controller,
        SinusoidReference(amp, settings.frequency_hz),
        control_rate_hz=CONTROL_RATE_HZ,
        duration_s=settings.duration_s,
    )
    wall = time.perf_counter() - t0
    timestep_s = float(plant.model.opt.timestep)
    outcome = judge(
        rec,
        settings.frequency_hz,
        settings.judge_cycles,
        n_steps=settings.n_steps,
        settle_band=settings.settle_band,
    )
    desired = 2 * amp
    return {
        "trial": index,
        "offset_angle_rad": encoder.offset_angle_rad,
        "offset_over_resolution": encoder.offset_angle_rad / delta,
        **{f"{k}_factor": float(f) for k, f in zip(overrides, factors, strict=True)},
        "a12_rad": outcome.a12_rad,
        "stroke_error": outcome.stroke_error(desired),
        "stroke_error_signed": (outcome.a12_rad - desired) / desired,
        "bias_rad": outcome.bias_rad,
        "bias_error_rad": outcome.bias_error_rad,
        "bias_error_ripple_rad": outcome.bias_error_ripple_rad,
        "symmetric": outcome.symmetric_2n,
        "settling_time_s": outcome.settling_time_s,
        "command_peak_V": outcome.command_peak_V,
        "seed": seed,
        "model_file": rec.metadata["model_file"],
        "versions": rec.metadata["versions"],
        "mujoco_warnings": rec.metadata["mujoco_warnings"],
        "physics_step_s": timestep_s,
        "wall_time_s": wall,
    }


def _trial_star(args: tuple[MonteCarloSettings, int, int]) -> dict[str, Any]:
    return run_trial(*args)


def summarise(runs: list[dict[str, Any]], resolution_rad: float) -> dict[str, Any]:
    err = np.array([r["stroke_error"] for r in runs])
    eb = np.abs([r["bias_error_rad"] for r in runs])
    bias = np.abs([r["bias_rad"] for r in runs])
    settle = np.array([r["settling_time_s"] for r in runs])
    return {
        "trials": len(runs),
        "stroke_error_p50": float(np.percentile(err, 50)),
        "stroke_error_p95": float(np.percentile(err, 95)),
        "stroke_error_max": float(err.max()),
        "stroke_error_min": float(err.min()),
        # Among runs whose reading is the symmetric 2n steps (the paper's band applies to these).
        "stroke_error_max_symmetric": float(
            max((r["stroke_error"] for r in runs if r["symmetric"]), default=math.nan)
        ),
        # |E_b| = |A12-b - (Delta - 2a)/2|: the bias the encoder can observe and a
        # controller can regulate. The absolute |A12-b| is reported beside it.
        "bias_p95_rad": float(np.percentile(eb, 95)),
        "bias_p95_over_resolution": float(np.percentile(eb, 95) / resolution_rad),
        "bias_abs_p95_rad": float(np.percentile(bias, 95)),
        "symmetric_fraction": float(np.mean([r["symmetric"] for r in runs])),
        "settling_time_s": float(np.nanmedian(settle)) if np.isfinite(settle).any() else math.nan,
        "settling_time_p95_s": float(np.nanpercentile(settle, 95)) if np.isfinite(settle).any() else math.nan,
        "unsettled_fraction": float(np.mean(~np.isfinite(settle))),
        "command_peak_max_V": float(max(r["command_peak_V"] for r in runs)),
        "runs_with_mujoco_warnings": int(sum(bool(r["mujoco_warnings"]) for r in runs)),
    }


def run_montecarlo(
    settings: MonteCarloSettings, trials: int, seed: int, workers: int | None = None, progress: Any = None
) -> dict[str, Any]:
    """Run ``trials`` trials on ``workers`` processes (default: all cores)."""
    if trials < 1:
        raise InputError("--trials", "an integer >= 1", trials)
    make_controller(settings.controller, **dict(settings.controller_params))  # fail early on bad names
    workers = workers or os.cpu_count() or 1
    t0 = time.perf_counter()
    jobs = [(settings, seed, i) for i in range(trials)]
    runs: list[dict[str, Any]] = []
    if workers == 1:
        for job in jobs:
            runs.append(_trial_star(job))
            if progress:
                progress(len(runs), trials)
    else:
        with process_pool(workers) as pool:
            for r in pool.map(_trial_star, jobs, chunksize=max(1, trials // (8 * workers))):
                runs.append(r)
                if progress:
                    progress(len(runs), trials)
    wall = time.perf_counter() - t0
    out = summarise(runs, 2 * math.pi / settings.counts_per_rev)
    out.update(
        {
            "controller": settings.controller,
            "controller_params": dict(settings.controller_params),
            "seed": seed,
            "workers": workers,
            "wall_time_s": wall,
            "duration_s": settings.duration_s,
            "judge_cycles": settings.judge_cycles,
            "spread": settings.spread,
            "physics_step_s": runs[0]["physics_step_s"],
            "runs": runs,
        }
    )
    return out

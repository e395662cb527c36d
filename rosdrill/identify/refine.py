"""The calibrated model in simulation: its simulation error, and refinement by output error.

`simulation_model` turns a calibration's parameters (reported names, SI) into a model the
testbed simulates: the asset for the run's joint, the nominal terms as plant parameters,
and every other effect as a loop block (`rosdrill.identify.simmodel`). `sim_errors`
replays the run through it (multiple shooting on the held-out and estimation samples,
and the closed loop where the run declares its controller). `refine` fits the
parameters of the chosen structure by the multiple-shooting error on the estimation
windows (output error), from the IDIM fit, with `scipy.optimize.least_squares`. Its
Jacobian comes from one batched simulation: the p perturbed models are the p drills
of one MuJoCo model (`rosdrill.identify.shooting.shoot`). Beside the IDIM start, a scan
of the plant's Coulomb level (`FRICTION_SCAN_SHARES`, one batched simulation) gives a
second start where it screens below the IDIM fit's end; the fit that ends lower is
taken. The refined parameters are kept only where they lower the shooting error on the
held-out windows and do not raise the closed-loop position error (where the run
declares its controller).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import lru_cache
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from rosdrill.identify.effects import describe_units
from rosdrill.identify.library import EFFECTS, library
from rosdrill.identify.replay import WINDOW_S, ReplayRun, SimModel, load_replay_run, replay, simulation_errors
from rosdrill.identify.shooting import batched_least_squares, shoot, window_bounds
from rosdrill.identify.simmodel import EFFECT_PARAMETERS, block_parameters, coulomb_base, held_at_zero
from rosdrill.io.errors import InputError

if TYPE_CHECKING:
    from rosdrill.identify.calibration import CalibrationResult

__all__ = ["REFINE_SAMPLES", "Refinement", "nominal_parameters", "refine", "sim_errors", "simulation_model"]

F64 = NDArray[np.float64]
NOMINAL_TERMS = ("inertia", "viscous_damping", "coulomb_friction")
#: samples the refinement fits: windows evenly spread over the estimation data (at
#: least 4 windows; all where there are fewer)
REFINE_SAMPLES = 4800
#: least-squares budget: residual evaluations (each Jacobian is one more, batched)
REFINE_MAX_NFEV = 8
#: block parameters the refinement leaves at their IDIM values: a period or a frequency
#: has minima too narrow for a local fit, and window ends are not smooth parameters
FIXED = {"cogging_period", "disturbance_frequency", "start_s", "end_s"}
#: the friction scan beside the IDIM start (`_friction_starts`): the Coulomb level over
#: these shares of the friction the IDIM fit gives at the run's rms speed (its Coulomb
#: level plus its viscous torque there), `FRICTION_SCAN_POINTS` of them evenly in log
#: (2 % apart), at these shares of the IDIM's viscous coefficient; the rest as the IDIM
#: fit. Where a loop hunts between encoder counts (dither), the friction column cannot
#: follow the switches inside a sample, and the IDIM fit puts the dry friction into the
#: viscous term. On the thirty-ninth bench family's clean step-and-hold run under PD +
#: feed-forward (seen), the IDIM fit's viscous coefficient was 47 times the truth and its
#: Coulomb level half of it; the held-out shooting error was 58 % there and 0.02 % at
#: the true parameters, and the refinement from the IDIM fit ended at 17 times the
#: inertia. The shooting cost over the Coulomb level is a notch a few percent wide at the
#: truth (0.0002 there, 0.016 at 1.1 times, 0.23 at 0.9 times, about 0.02 from 1.25 to 3
#: times): a grid of factors of 2 missed it, the scan found it at 0.99 and 1.01 times
FRICTION_SCAN_SHARES = (0.25, 4.0)
FRICTION_SCAN_POINTS = 141
FRICTION_SCAN_VISCOUS = (1.0, 0.01)
#: the scan is screened on every `FRICTION_SCAN_WINDOW_STEP`-th estimation window, with
#: the IDIM fit's end beside it, and fitted from only where its best start screens below
#: that end. Measured on the first 25 runs of the fortieth bench family (seen; screened
#: then on all windows, against the IDIM start): the scan was fitted on 13. In 12 of
#: them its best start screened above the IDIM fit's end, and the fit from it ended
#: within 1 % of that end in 10 (4 % lower in a chirp asymmetric friction whose
#: refinement was then not kept; 1.3 % and 6.5 % higher in two). In one, a clean
#: step-and-hold run, it screened below that end and ended 74 % lower. Every second
#: window gave the best start of all of them in 22 of the 25 runs (one a 2 % step off).
#: The screen took a median 6.3 s there and the second fit 4.6 s. Logged afterwards on
#: all 50 (README, "The friction scan"): of the 31 fitted runs whose best start screened
#: above the IDIM fit's end, the fit from it ended within 1 % of that end in 22, 4-18 %
#: lower in 4; every second window gave the best start of all of them in 30 of 49
FRICTION_SCAN_WINDOW_STEP = 2
#: and fitted from it also where the IDIM fit's end has a Coulomb level more than this
#: share away from the best start's (the two may then lie in different basins). Chosen on
#: the logs of the fortieth family's 34 fitted runs and the forty-first's ramped-sine
#: lag + hysteresis (all seen): where the fit from the best start met the IDIM fit's
#: minimum, the IDIM end's level was 0.97-1.02 times the best start's; the run the screen
#: alone lost (the fit from the scan ended twenty times lower) was at 1.16 times. On those
#: logs the rule skips 17 of the 35 second fits and misses two lower ends (4 % and 18 %).
#: Then measured once on the forty-second family (unseen; README, "The friction scan"):
#: 21 more second fits, 8 of them ending lower; the final inertia within 5 % in 45 of 46
#: runs (44 without), the closed loop lower after refinement in 43 of 50 (41), the held-out
#: shooting error better in 3 runs and worse in 3, for 7 % more wall time (median)
FRICTION_SCAN_COULOMB_TOLERANCE = 0.03


def _asset_spec(joint: str, torque_per_volt: float, physics_step_s: float | None = None) -> mujoco.MjSpec:
    """The asset for the joint, without its own offset (the fitted model has its own:
    simulated as a block), with the run's drive gain, at the asset's physics step or at
    ``physics_step_s`` (`CalibrationResult.physics_step_s`)."""
    from rosdrill.identify.mjcf import _asset

    spec = _asset(joint, physics_step_s)
    for a in list(spec.actuators):
        if a.name in ("torque_bias", "force_offset"):
            spec.delete(a)
    spec.actuator("amplifier").gear[0] = torque_per_volt
    return spec


def nominal_parameters(result: CalibrationResult) -> dict[str, float]:
    """The nominal structure's fitted parameters (the model before any effect is added)."""
    lib = library()
    units = describe_units(result.joint)
    fit = result.history[0]
    out: dict[str, float] = {}
    for name in result.nominal:
        out.update(lib[name].parameters(fit.coef, fit.nonlinear.get(name), units))
    if "offset_angle_rad" in result.parameters:
        out["offset_angle_rad"] = result.parameters["offset_angle_rad"]
    return out


def _structure(result: CalibrationResult, after: bool) -> list[str]:
    if not after:
        return list(result.nominal)
    return list(dict.fromkeys([*result.nominal, *result.effects_added]))


def simulation_model(
    result: CalibrationResult, parameters: dict[str, float], structure: list[str], source: str
) -> SimModel:
    """The model ``structure`` with ``parameters`` (reported names), as the testbed simulates it.

    Raises `InputError` where the parameters are not a model MuJoCo can simulate (an
    inertia <= 0)."""
    ds = result.dataset
    assert ds is not None
    units = describe_units(result.joint)
    p = parameters
    inertia = p.get(units["inertia"], math.nan)
    if not inertia > 0:
        raise InputError(
            result.run, "a run that identifies a positive inertia (to simulate the model)", inertia
        )
    p = {**p, **dict.fromkeys(held_at_zero(p, result.joint), 0.0)}
    overrides = {
        "inertia_kg_m2": inertia,
        "viscous_Nm_s_per_rad": p.get(units["viscous"], 0.0) if "viscous_damping" in structure else 0.0,
        "coulomb_Nm": p.get(units["coulomb"], 0.0) if "coulomb_friction" in structure else 0.0,
        "torque_per_volt_Nm_per_V": ds.torque_per_volt,
    }
    if "asymmetric_friction" in structure:
        base = coulomb_base(p, result.joint)
        overrides["coulomb_Nm"] = 0.0 if base is None else base
    effects: dict[str, dict[str, float]] = {}
    for name in structure:
        if name in NOMINAL_TERMS or EFFECTS[name].kind == "encoder":
            continue
        block = block_parameters(name, p, result.joint)
        if f"{name}_start_s" in p:
            block.update(start_s=p[f"{name}_start_s"], end_s=p[f"{name}_end_s"])
        effects[name] = block
    if "encoder_hysteresis_rad" in p:
        effects["encoder_hysteresis"] = {"hysteresis": p["encoder_hysteresis_rad"]}
    return SimModel(
        _asset_spec(result.joint, ds.torque_per_volt, result.physics_step_s),
        source,
        overrides,
        effects,
        p.get("offset_angle_rad"),
    )


def _replay_run(result: CalibrationResult, path: str) -> ReplayRun:
    """The run as calibration saw it: the bench sensor's angle, never a simulation's truth
    (loaded once per file version: the replays of one calibration share it)."""
    from pathlib import Path

    p = Path(path)
    if not p.exists() and p.with_name(p.name + ".csv").is_file():  # a run named by its stem
        p = p.with_name(p.name + ".csv")
    return _load_as_calibrated(str(p.resolve()), p.stat().st_mtime_ns, result.joint)


@lru_cache(maxsize=4)
def _load_as_calibrated(path: str, mtime_ns: int, joint: str) -> ReplayRun:
    from rosdrill.identify.signals import load_dataset

    run = load_replay_run(path)
    ds = load_dataset(path)
    run.position, run.position_channel = ds.position, "angle_ref_rad" if joint == "hinge" else "qm"
    return run


def _full_rate_masks(result: CalibrationResult, n: int) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """(estimation, held-out) masks over the run's n samples: the calibration's
    interleaved blocks mapped back to full rate (rest samples in both: simulation
    handles stick)."""
    from rosdrill.identify.calibration import holdout_blocks, moving_holdout

    prob = result.problem
    assert prob is not None
    est = prob.est
    n_dec = len(est.dec(est.sig.t))
    fraction = float(result.processing.get("holdout_fraction", 0.3))
    if result.processing.get("holdout_over") == "moving samples" and prob.rest is not None:
        held_dec, guard_dec = moving_holdout(prob.rest, fraction)  # the IDIM's own blocks
    else:
        held_dec, guard_dec = holdout_blocks(n_dec, fraction)
    idx = np.clip(np.arange(n) // est.decimation - est.trim, 0, n_dec - 1)
    held, guard = held_dec[idx], guard_dec[idx]
    return ~held & ~guard, held & ~guard


def _window_samples(run: ReplayRun, keep: NDArray[np.bool_] | None, window_s: float | None = None) -> int:
    w = int(round((WINDOW_S[run.joint] if window_s is None else window_s) / run.dt))
    if keep is not None:  # a window must fit in a block of the hold-out
        change = np.flatnonzero(np.diff(keep.astype(np.int8)) != 0)
        if len(change) > 1:
            w = min(w, int(np.min(np.diff(change))) // 2)
    return max(w, 20)


def _shooting_errors(run: ReplayRun, model: SimModel, bounds: list[tuple[int, int]]) -> dict[str, Any]:
    from rosdrill.identify.replay import run_encoder

    assert run.position is not None
    q = shoot(model.spec, run.position, run.command_V, run.dt, bounds, model.overrides, model.effects)[:, 0]
    sel = np.concatenate([np.arange(a, b) for a, b in bounds])
    local = []
    start = 0
    for a, b in bounds:
        local.append((start, start + b - a))
        start += b - a
    counts = sim_counts = None
    if run.joint == "hinge" and run.counts is not None and run.counts_per_rev is not None:
        enc = run_encoder(run, model)
        counts = run.counts[sel]
        sim_counts = np.concatenate([enc.count_sequence(q[a:b], int(run.counts[a])) for a, b in bounds])
    return simulation_errors(
        run.position[sel], q[sel], run.dt, local, counts=counts, simulated_counts=sim_counts
    )


def sim_errors(
    result: CalibrationResult,
    model: SimModel,
    validate: str | None,
    closed_loop: bool = True,
    parts: tuple[str, ...] = ("held_out", "estimation"),
) -> dict[str, dict[str, Any] | None]:
    """Shooting errors on the held-out data and on the estimation data (``parts``), and
    closed-loop errors on the estimation run (and the validation run) where the run
    declares its controller."""
    out: dict[str, dict[str, Any] | None] = {}
    run = _replay_run(result, result.run)
    n = len(run.time_s)
    data: dict[str, tuple[ReplayRun, NDArray[np.bool_] | None]]
    if validate is None:
        est_mask, held_mask = _full_rate_masks(result, n)
        w = _window_samples(run, est_mask)
        data = {"held_out": (run, held_mask), "estimation": (run, est_mask)}
    else:
        w = _window_samples(run, None)
        data = {"held_out": (_replay_run(result, validate), None), "estimation": (run, None)}
    for part in parts:
        r, mask = data[part]
        out[part] = _shooting_errors(r, model, window_bounds(len(r.time_s), w, mask))
    out["window_s"] = {"window_s": w * run.dt}
    if closed_loop:
        out.update(closed_loop_errors(result, model, validate))
    return out


def closed_loop_errors(
    result: CalibrationResult, model: SimModel, validate: str | None
) -> dict[str, dict[str, Any] | None]:
    """Closed-loop errors on the estimation run (whole) and the validation run, where
    each declares its controller."""
    out: dict[str, dict[str, Any] | None] = {}
    run = _replay_run(result, result.run)
    out["closed_loop_estimation"] = replay(run, model, "closed-loop").errors if run.controller else None
    out["closed_loop_held_out"] = None
    if validate is not None:
        vrun = _replay_run(result, validate)
        out["closed_loop_held_out"] = replay(vrun, model, "closed-loop").errors if vrun.controller else None
    return out


# -- refinement ----------------------------------------------------------------------------
@dataclass
class _Vector:
    """The refined parameters as one scaled vector x (theta = scale * x)."""

    names: list[tuple[str, str]]  # (effect or "plant", parameter)
    scale: F64
    lower: F64
    upper: F64
    x0: F64


def _vector(model: SimModel) -> _Vector:
    names: list[tuple[str, str]] = []
    scale, lower, x0 = [], [], []
    inertia = model.overrides["inertia_kg_m2"]
    # scales where the IDIM value is 0 (a fit clipped at the bound): a damping time
    # constant of 1 ms, and a friction level that stops the rotor from 1 rad/s in 1 ms
    floor = {"inertia_kg_m2": inertia, "viscous_Nm_s_per_rad": inertia * 1e3, "coulomb_Nm": inertia * 1e3}
    for key in ("inertia_kg_m2", "viscous_Nm_s_per_rad", "coulomb_Nm"):
        v = model.overrides[key]
        if key == "coulomb_Nm" and v <= 0 and "asymmetric_friction" in model.effects:
            continue  # the lower level of an asymmetric friction: kept where the fit put it
        s = abs(v) if v > 0 else floor[key]
        names.append(("plant", key))
        scale.append(s)
        lower.append(1e-3 if key == "inertia_kg_m2" else 0.0)
        x0.append(v / s)
    for eff, params in model.effects.items():
        if eff == "encoder_hysteresis":
            continue
        for key, v in params.items():
            if key in FIXED or key not in EFFECT_PARAMETERS[eff]:
                continue
            rule = EFFECT_PARAMETERS[eff][key][1]
            s = abs(v) if v != 0 else (1.0 if key.endswith("phase") else 0.0)
            if s == 0.0:
                continue  # a parameter at zero is the effect's absence: not refined from there
            names.append((eff, key))
            scale.append(s)
            lower.append(-np.inf if rule == "any" else (1e-3 if rule == ">0" else 0.0))
            x0.append(v / s)
    n = len(names)
    return _Vector(names, np.array(scale), np.array(lower), np.full(n, np.inf), np.array(x0))


def _models(model: SimModel, vec: _Vector, xs: F64) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """Overrides and effects for K parameter vectors (rows of xs): one per drill."""
    theta = xs * vec.scale[None, :]
    overrides: dict[str, Any] = dict(model.overrides)
    effects: dict[str, dict[str, Any]] = {
        k: dict(v) for k, v in model.effects.items() if k != "encoder_hysteresis"
    }
    for j, (owner, key) in enumerate(vec.names):
        if owner == "plant":
            overrides[key] = theta[:, j]
        else:
            effects[owner][key] = theta[:, j]
    return overrides, effects


@dataclass
class Refinement:
    method: str
    iterations: int
    evaluations: int
    before: dict[str, float]
    after: dict[str, float]
    intervals: dict[str, float]
    shooting_error_estimation_before: float | None
    shooting_error_estimation_after: float | None
    kept: bool
    reason: str
    wall_s: float
    windows: int
    notes: list[str] = field(default_factory=list)
    #: where the refinement was fitted from the friction scan's best start too
    #: (`FRICTION_SCAN_SHARES`; it screened below the IDIM fit's end on every
    #: `FRICTION_SCAN_WINDOW_STEP`-th window, or the end's Coulomb level is more than
    #: `FRICTION_SCAN_COULOMB_TOLERANCE` from the start's): that start (SI, as
    #: ``before``), the rms of the scaled residual each fit ended at (from the scan's
    #: start, from the IDIM fit), whether the scan's was taken, and why it was fitted
    #: (``why``); None where it was not fitted
    friction_scan: dict[str, Any] | None = None

    def public(self) -> dict[str, Any]:
        return dict(self.__dict__)


def refine_windows(
    result: CalibrationResult, run: ReplayRun, window_s: float | None = None, samples: int | None = None
) -> list[tuple[int, int]]:
    """The estimation windows the refinement fits: ``samples`` (default `REFINE_SAMPLES`)
    samples in windows of ``window_s`` (default `WINDOW_S` of the joint), evenly spread."""
    n = len(run.time_s)
    est_mask = None if result.validate is not None else _full_rate_masks(result, n)[0]
    w = _window_samples(run, est_mask, window_s)
    bounds = window_bounds(n, w, est_mask)
    n_windows = max(4, (REFINE_SAMPLES if samples is None else samples) // w)
    if len(bounds) > n_windows:
        pick = np.unique(np.linspace(0, len(bounds) - 1, n_windows).round().astype(int))
        bounds = [bounds[i] for i in pick]
    return bounds


def refine(
    result: CalibrationResult, model: SimModel, window_s: float | None = None, samples: int | None = None
) -> tuple[SimModel, Refinement]:
    """Output-error refinement of ``model`` on the estimation windows (see the module;
    ``window_s`` and ``samples`` as `refine_windows`)."""
    t0 = time.perf_counter()
    run = _replay_run(result, result.run)
    assert run.position is not None
    bounds = refine_windows(result, run, window_s, samples)
    sel = np.concatenate([np.arange(a, b) for a, b in bounds])
    scale_q = float(np.sqrt(np.mean((run.position[sel] - run.position[sel].mean()) ** 2))) or 1.0
    vec = _vector(model)
    evals = {"n": 0}

    position = run.position

    def sim(xs: F64, on: list[tuple[int, int]] = bounds) -> F64:
        overrides, effects = _models(model, vec, xs)
        evals["n"] += xs.shape[0]
        q = shoot(model.spec, position, run.command_V, run.dt, on, overrides, effects, k=xs.shape[0])
        idx = sel if on is bounds else np.concatenate([np.arange(a, b) for a, b in on])
        return (q[idx] - position[idx, None]) / scale_q

    fun, jac, _ = batched_least_squares(sim, vec.upper)  # upper is inf: plain forward differences

    before = {f"{o}.{k}": float(v * s) for (o, k), v, s in zip(vec.names, vec.x0, vec.scale, strict=True)}
    r_start = fun(vec.x0)
    cost0 = float(np.sqrt(np.mean(r_start**2)))
    norm_q = float(np.linalg.norm(run.position[sel]))
    err_before = 100 * float(np.linalg.norm(r_start)) * scale_q / norm_q if norm_q else None
    if len(vec.names) == 0:
        return model, Refinement(
            "none",
            0,
            evals["n"],
            {},
            {},
            {},
            err_before,
            err_before,
            False,
            "no parameters to refine",
            time.perf_counter() - t0,
            len(bounds),
        )

    def solve(x_start: F64) -> Any:
        return least_squares(
            fun,
            np.clip(x_start, vec.lower, vec.upper),
            jac=jac,
            bounds=(vec.lower, vec.upper),
            method="trf",
            x_scale="jac",
            max_nfev=REFINE_MAX_NFEV,
        )

    sol = solve(vec.x0)
    notes: list[str] = []
    scan: dict[str, Any] | None = None
    grid = _friction_starts(vec, run.position[sel], run.dt)
    if len(grid):  # one batched simulation of the whole scan and the IDIM fit's end
        screen = bounds[::FRICTION_SCAN_WINDOW_STEP]
        costs = np.sum(sim(np.vstack([grid, sol.x[None, :]]), screen) ** 2, axis=0)
        best = int(np.argmin(costs[:-1]))
        ic = vec.names.index(("plant", "coulomb_Nm"))
        why = _scan_fit_reason(float(costs[best]), float(costs[-1]), float(grid[best, ic]), float(sol.x[ic]))
        if why is not None:  # fitted from the scan's best start too
            other = solve(grid[best])
            rms = {key: math.sqrt(2 * f.cost / len(r_start)) for key, f in (("scan", other), ("idim", sol))}
            named = zip(vec.names, grid[best], vec.scale, strict=True)
            scan = {
                "start": {f"{o}.{k}": float(v * sc) for (o, k), v, sc in named},
                "end_rms_from_scan": rms["scan"],
                "end_rms_from_idim": rms["idim"],
                "taken": bool(other.cost < sol.cost),
                "why": why,
            }
            start_note = ", ".join(f"{k} {v:.4g}" for k, v in scan["start"].items())
            notes.append(
                f"the friction scan's best start ({start_note}) {scan['why']}: fitted "
                f"from it too, ending at {rms['scan']:.4g} against {rms['idim']:.4g} from the IDIM fit: "
                + ("taken" if scan["taken"] else "not taken")
            )
            if scan["taken"]:
                sol = other
    r_end = fun(sol.x)
    err_after = 100 * float(np.linalg.norm(r_end)) * scale_q / norm_q if norm_q else None
    after = {f"{o}.{k}": float(v * s) for (o, k), v, s in zip(vec.names, sol.x, vec.scale, strict=True)}
    intervals = _intervals(sol, vec, len(r_end))
    overrides, effects = _models(model, vec, sol.x[None, :])
    refined = SimModel(
        model.spec,
        model.source + ", refined by output error",
        {k: float(np.ravel(v)[0]) for k, v in overrides.items()},
        {e: {k: float(np.ravel(v)[0]) for k, v in p.items()} for e, p in effects.items()},
        model.offset_angle_rad,
    )
    if "encoder_hysteresis" in model.effects:
        refined.effects["encoder_hysteresis"] = dict(model.effects["encoder_hysteresis"])
    info = Refinement(
        "scipy.optimize.least_squares (trf) on the multiple-shooting error, Jacobian from one batched "
        "MuJoCo simulation of the perturbed models",
        int(sol.nfev),
        evals["n"],
        before,
        after,
        intervals,
        err_before,
        err_after,
        False,
        "",
        0.0,
        len(bounds),
        [
            f"start cost (rms of the scaled residual) {cost0:.4g}, "
            f"end {float(np.sqrt(np.mean(r_end**2))):.4g}",
            *notes,
        ],
    )
    info.friction_scan = scan
    info.wall_s = time.perf_counter() - t0
    return refined, info


def _scan_fit_reason(
    cost_start: float, cost_idim_end: float, coulomb_start: float, coulomb_idim_end: float
) -> str | None:
    """Why the refinement is fitted again from the friction scan's best start (its
    screened cost and Coulomb level against the IDIM fit's end), or None: where the start
    screens below that end, or where the end's Coulomb level is more than
    `FRICTION_SCAN_COULOMB_TOLERANCE` of the start's away from it."""
    if cost_start < cost_idim_end:
        return "screened below the IDIM fit's end"
    if abs(coulomb_idim_end - coulomb_start) > FRICTION_SCAN_COULOMB_TOLERANCE * abs(coulomb_start):
        tol = 100 * FRICTION_SCAN_COULOMB_TOLERANCE
        return f"its Coulomb level more than {tol:g} % from the IDIM fit's end"
    return None


def _friction_starts(vec: _Vector, position: F64, dt: float) -> F64:
    """Rows of starts (the scan `FRICTION_SCAN_SHARES` x `FRICTION_SCAN_VISCOUS`) that
    differ from the IDIM fit only in its friction; none where the vector lacks the plant's
    viscous or Coulomb term (an asymmetric friction's lower level) or the IDIM fit has no
    friction at the run's rms speed. The run's speed: the central difference of the
    sensed position (its noise raises it a little)."""
    names = list(vec.names)
    if ("plant", "viscous_Nm_s_per_rad") not in names or ("plant", "coulomb_Nm") not in names:
        return np.zeros((0, len(names)))
    iv, ic = names.index(("plant", "viscous_Nm_s_per_rad")), names.index(("plant", "coulomb_Nm"))
    viscous = max(float(vec.x0[iv] * vec.scale[iv]), 0.0)
    coulomb = max(float(vec.x0[ic] * vec.scale[ic]), 0.0)
    speed = float(np.sqrt(np.mean(np.gradient(position, dt) ** 2))) if len(position) > 1 else 0.0
    level = coulomb + viscous * speed
    if not (level > 0 and math.isfinite(level)):
        return np.zeros((0, len(names)))
    rows = []
    for v in FRICTION_SCAN_VISCOUS:
        for c in np.geomspace(*FRICTION_SCAN_SHARES, FRICTION_SCAN_POINTS):
            x = vec.x0.copy()
            x[ic] = float(c) * level / vec.scale[ic]
            x[iv] = v * viscous / vec.scale[iv]
            rows.append(x)
    return np.clip(np.array(rows), vec.lower, vec.upper)


def _intervals(sol: Any, vec: _Vector, m: int) -> dict[str, float]:
    """95 % half-widths from the Gauss-Newton covariance s^2 (J^T J)^-1 (SI)."""
    j = np.asarray(sol.jac)
    p = j.shape[1]
    dof = max(m - p, 1)
    s2 = 2 * float(sol.cost) / dof
    try:
        cov = np.linalg.pinv(j.T @ j) * s2
    except np.linalg.LinAlgError:
        return {}
    half = 1.96 * np.sqrt(np.maximum(np.diag(cov), 0.0)) * vec.scale
    return {f"{o}.{k}": float(h) for (o, k), h in zip(vec.names, half, strict=True)}


def reported_names(joint: str) -> dict[str, dict[str, str]]:
    """Effect -> block parameter -> the name a calibration reports it under (SI)."""
    u = describe_units(joint)
    return {
        "torque_bias": {"torque_bias": f"torque_bias_{u['torque']}"},
        "torsional_stiffness": {
            "stiffness": f"stiffness_{u['stiffness']}",
            "neutral": f"neutral_{u['position']}",
        },
        "stribeck_friction": {
            "stribeck": f"stribeck_{u['torque']}",
            "stribeck_velocity": f"stribeck_velocity_{u['speed']}",
        },
        "input_delay": {"delay": "input_delay_s"},
        "motor_inductance": {"electrical_time_constant": "electrical_time_constant_s"},
        "command_saturation": {"saturation": "saturation_V"},
        "cogging_torque": {
            "cogging": f"cogging_{u['torque']}",
            "cogging_phase": "cogging_phase_rad",
            "cogging_period": f"cogging_period_{u['position']}",
        },
        "periodic_disturbance": {
            "disturbance": f"disturbance_{u['torque']}",
            "disturbance_phase": "disturbance_phase_rad",
            "disturbance_frequency": "disturbance_frequency_hz",
        },
    }


def reported_parameters(result: CalibrationResult, model: SimModel) -> dict[str, float]:
    """The calibration's parameters (reported names) with ``model``'s values written back."""
    u = describe_units(result.joint)
    out = dict(result.parameters)
    o, e = model.overrides, model.effects
    out[u["inertia"]] = o["inertia_kg_m2"]
    if u["viscous"] in out:
        out[u["viscous"]] = o["viscous_Nm_s_per_rad"]
    if "asymmetric_friction" in e:
        a = e["asymmetric_friction"]
        c, v = u["coulomb"].split("_", 1)[1], u["viscous"].split("_", 1)[1]
        base = o["coulomb_Nm"]
        out[f"coulomb_pos_{c}"] = base + a.get("coulomb_extra_pos", 0.0)
        out[f"coulomb_neg_{c}"] = base + a.get("coulomb_extra_neg", 0.0)
        out[u["coulomb"]] = out[f"coulomb_neg_{c}"]
        out[f"viscous_neg_{v}"] = o["viscous_Nm_s_per_rad"]
        out[f"viscous_pos_{v}"] = o["viscous_Nm_s_per_rad"] + a.get("viscous_extra_pos", 0.0)
    elif u["coulomb"] in out:
        out[u["coulomb"]] = o["coulomb_Nm"]
    names = reported_names(result.joint)
    for eff, params in e.items():
        for key, value in params.items():
            target = names.get(eff, {}).get(key)
            if target is not None and target in out:
                out[target] = float(value)
    return out


def _position(errors: dict[str, Any] | None) -> float:
    v = None if errors is None else errors.get("position_error_pct")
    return math.inf if v is None else float(v)


def close_loop(result: CalibrationResult, do_refine: bool = True) -> None:
    """Simulate the nominal and the calibrated model against the run, refine the chosen
    structure by output error, and keep the refined values where they lower the
    held-out shooting error without raising the closed-loop position error (where the
    run declares its controller). Fills the result's ``sim_*`` and ``refinement`` fields
    and, where the refinement is kept, its parameters."""
    t0 = time.perf_counter()
    run = _replay_run(result, result.run)
    structure = _structure(result, True)
    notes: list[str] = []
    try:
        nominal = simulation_model(
            result, nominal_parameters(result), list(result.nominal), "the nominal IDIM fit"
        )
        before = sim_errors(result, nominal, result.validate)
    except InputError as exc:
        before = {}
        notes.append(f"the nominal fit is not simulated: {exc.allowed} (got {exc.got})")
    try:
        idim = simulation_model(result, result.parameters, structure, "the calibrated IDIM fit")
    except InputError as exc:  # not a model MuJoCo simulates: reported, not simulated
        result.sim_notes = [*notes, f"the calibrated fit is not simulated: {exc.allowed} (got {exc.got})"]
        return
    after = sim_errors(result, idim, result.validate, closed_loop=False)
    loop_idim = closed_loop_errors(result, idim, result.validate)
    after.update(loop_idim)
    chosen = idim
    refinement: dict[str, Any] | None = None
    if do_refine:
        refined, info = refine(result, idim)
        if info.after:
            refined_errors = sim_errors(
                result, refined, result.validate, closed_loop=False, parts=("held_out",)
            )
            held_idim, held_ref = _position(after.get("held_out")), _position(refined_errors.get("held_out"))
            # the closed loop only where the shooting error falls (else it is not kept anyway)
            loop_ref = closed_loop_errors(result, refined, result.validate) if held_ref < held_idim else {}
            # the closed loop must not get worse either (where the run declares its
            # controller): a structure that lacks an effect can buy a lower shooting
            # error with parameters far off (seen on the second held-out family)
            loop_worse = [
                key
                for key in ("closed_loop_estimation", "closed_loop_held_out")
                if loop_idim.get(key) is not None
                and _position(loop_ref.get(key)) > _position(loop_idim.get(key))
            ]
            info.kept = held_ref < held_idim and not loop_worse
            verdict = "kept" if info.kept else "not kept, the IDIM values stand"
            if held_ref < held_idim and loop_worse:
                rises = []
                for k in loop_worse:
                    which = k.removeprefix("closed_loop_").replace("_", "-")
                    a, b = _position(loop_idim.get(k)), _position(loop_ref.get(k))
                    rises.append(f"{which} run {a:.4g} % -> {b:.4g} %")
                verdict += f" (the closed-loop position error rises: {', '.join(rises)})"
            info.reason = (
                f"held-out shooting position error {held_idim:.4g} % (IDIM) -> {held_ref:.4g} % "
                f"(refined): {verdict}"
            )
            if info.kept:
                refined_errors.update(sim_errors(result, refined, result.validate, False, ("estimation",)))
                after = {**refined_errors, **loop_ref}
                result.parameters = reported_parameters(result, refined)
                chosen = refined
        refinement = info.public()
    result.sim_error_before = before.get("held_out")
    result.sim_error_after = after.get("held_out")
    result.sim_error_before_estimation = before.get("estimation")
    result.sim_error_after_estimation = after.get("estimation")
    result.sim_error_closed_loop = {
        "before": before.get("closed_loop_estimation"),
        "after": after.get("closed_loop_estimation"),
        "before_held_out": before.get("closed_loop_held_out"),
        "after_held_out": after.get("closed_loop_held_out"),
    }
    window = (after.get("window_s") or {}).get("window_s")
    result.sim_mode = (
        f"multiple shooting: windows of {window:.4g} s, each from the measured position (speed fitted to its "
        "first samples), driven by the measured command"
        + ("; closed loop with the run's controller as well" if run.controller else "")
    )
    result.refinement = refinement
    result.sim_notes = notes
    result.sim_effects = {k: dict(v) for k, v in chosen.effects.items()}
    result.sim_controller = None if run.controller is None else [run.controller[0], dict(run.controller[1])]
    result.sim_wall_s = time.perf_counter() - t0

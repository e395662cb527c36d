"""Replay a run through a model: simulate it under the run's inputs, report the simulation error.

Two modes (`replay`):

- ``closed-loop``: the run's controller acts on the simulated sensor (the encoder for
  a rosdrill run, the position for an EMPS run) against the run's recorded reference;
  the run must declare its controller (a rosdrill sidecar's ``controller_name`` and
  ``controller_params``; an EMPS file's kp and kv, the published cascade). Added
  command inputs the run records (the EMPS pulses) are added to the controller's
  output, as on the bench.
- ``shooting`` (multiple shooting): windows of ``window_s``, each started from the
  measured position, with the initial speed that fits the window's first samples
  through the model, and driven by the measured command (`rosdrill.identify.shooting`).
  It needs a measured position (``angle_ref_rad`` or ``angle_true_rad``, or the
  EMPS ``qm``).

The errors are 100 ||x - x_hat|| / ||x|| in percent: position, velocity and
acceleration (both by central differences of the positions, within each window), the
command (closed loop only: in shooting the command is the measured one); the share of
samples whose counts agree; and the rms time error of the encoder edges where the run
has edges (closed loop).

A model is a `SimModel`: the MJCF (an `mujoco.MjSpec`), parameter overrides, and the
effects beyond the MJCF as loop blocks (`rosdrill.identify.simmodel`). `model_from_run`
reads the model the run's own sidecar records; `model_from_config` an experiment
config (``calibrated.toml``, ``assets/emps/emps.toml``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from rosdrill.config import ExperimentConfig, load_config, parse_config
from rosdrill.identify.shooting import shoot, window_bounds
from rosdrill.identify.simmodel import effect_hook
from rosdrill.io.errors import InputError
from rosdrill.io.record import EdgeEvents
from rosdrill.sim.blocks import EffectHook
from rosdrill.sim.control import LoopContext, make_controller
from rosdrill.sim.encoder import Encoder
from rosdrill.sim.loop import control_substeps, run_closed_loop
from rosdrill.sim.plant import Plant, asset_path, load_spec
from rosdrill.sim.reference import SampledReference

__all__ = [
    "MODES",
    "WINDOW_S",
    "ReplayResult",
    "ReplayRun",
    "SimModel",
    "load_replay_run",
    "model_from_config",
    "model_from_run",
    "replay",
    "run_encoder",
    "simulation_errors",
]

F64 = NDArray[np.float64]
MODES = ("closed-loop", "shooting")
#: default shooting window by joint type (s); see the README's replay figures
WINDOW_S = {"hinge": 0.01, "slide": 1.0}
#: the EMPS pulses enter the command in volts as 1.01 x pulses_N (the data's README)
EMPS_PULSE_GAIN_V_PER_N = 1.01
EMPS_CONFIG = "emps/emps.toml"
ERROR_KEYS = (
    "position_error_pct",
    "velocity_error_pct",
    "acceleration_error_pct",
    "torque_error_pct",
    "counts_agreement",
    "edge_time_error_rms_s",
)


@dataclass
class ReplayRun:
    """What a replay takes from a run (SI; the position in the joint's unit)."""

    name: str
    joint: str
    time_s: F64
    command_V: F64
    torque_per_volt: float
    position: F64 | None = None
    position_channel: str = ""
    counts: NDArray[np.int64] | None = None
    counts_per_rev: int | None = None
    reference: F64 | None = None
    reference_description: dict[str, Any] = field(default_factory=dict)
    edges: EdgeEvents | None = None
    offset_angle_rad: float | None = None
    controller: tuple[str, dict[str, Any]] | None = None
    #: a command input added after the controller (the EMPS pulses, in volts)
    added_command_V: F64 | None = None
    #: the sidecar's own experiment config (a rosdrill simulate run), else None
    config: ExperimentConfig | None = None
    sidecar_model: dict[str, Any] = field(default_factory=dict)

    @property
    def dt(self) -> float:
        return float((self.time_s[-1] - self.time_s[0]) / (len(self.time_s) - 1))


@dataclass
class SimModel:
    """A model to simulate a run with: the MJCF, overrides, effects beyond the MJCF."""

    spec: mujoco.MjSpec
    source: str
    overrides: dict[str, float] = field(default_factory=dict)
    effects: dict[str, dict[str, float]] = field(default_factory=dict)
    offset_angle_rad: float | None = None

    def plant(self) -> Plant:
        return Plant(1, self.spec.copy(), overrides=self.overrides or None)

    def hook(self) -> EffectHook | None:
        return effect_hook(self.effects)

    @property
    def hysteresis_rad(self) -> float:
        return float(self.effects.get("encoder_hysteresis", {}).get("hysteresis", 0.0))


@dataclass
class ReplayResult:
    mode: str
    errors: dict[str, float | None]
    time_s: F64
    position: F64 | None
    simulated_position: F64
    command_V: F64
    simulated_command_V: F64
    counts: NDArray[np.int64] | None
    simulated_counts: NDArray[np.int64] | None
    window_s: float | None
    model_source: str
    notes: list[str] = field(default_factory=list)

    def public(self) -> dict[str, Any]:
        return {
            "mode": self.mode,
            **self.errors,
            "window_s": self.window_s,
            "samples": len(self.time_s),
            "model": self.model_source,
            "notes": list(self.notes),
        }


# -- loading ------------------------------------------------------------------------------
def load_replay_run(path: str | Path) -> ReplayRun:
    """A rosdrill run file or an EMPS .mat file, as what a replay needs."""
    path = Path(path)
    if path.suffix.lower() == ".mat":
        return _load_emps(path)
    from rosdrill.io.record import load_run

    rec = load_run(path)
    meta = rec.metadata or {}
    # the simulation's truth where the run has it, else the bench sensor's angle
    position, channel = (
        (rec.angle_true_rad, "angle_true_rad")
        if rec.angle_true_rad is not None
        else (rec.angle_ref_rad, "angle_ref_rad")
    )
    controller = None
    if isinstance(meta.get("controller_name"), str):
        controller = (meta["controller_name"], dict(meta.get("controller_params") or {}))
    config = None
    if isinstance(meta.get("config"), dict):
        raw = {k: v for k, v in meta["config"].items() if isinstance(v, dict)}
        raw = {s: {k: v for k, v in t.items() if v is not None} for s, t in raw.items()}
        config = parse_config(raw)
    offset = rec.offset_angle_rad
    return ReplayRun(
        name=path.name,
        joint=str((rec.model or {}).get("joint", "hinge")),
        time_s=rec.time_s,
        command_V=rec.command_V,
        torque_per_volt=float(rec.torque_per_volt_Nm_per_V),
        position=position,
        position_channel=channel if position is not None else "",
        counts=rec.encoder_counts,
        counts_per_rev=rec.counts_per_rev,
        reference=rec.reference_rad,
        reference_description=dict(meta.get("reference") or {}),
        edges=rec.edges,
        offset_angle_rad=None if offset is None else float(offset),
        controller=controller,
        config=config,
        sidecar_model=dict(rec.model or {}),
    )


def _load_emps(path: Path) -> ReplayRun:
    from scipy.io import loadmat

    from rosdrill.identify.signals import load_dataset

    ds = load_dataset(path)  # checks the signals
    d = loadmat(str(path))
    gains = {}
    for key in ("kp", "kv"):
        if key in d and np.size(d[key]) == 1:
            gains[key] = float(np.ravel(d[key])[0])
    controller = None
    if len(gains) == 2:
        controller = (
            "cascade",
            {"kp_per_s": gains["kp"], "kv_V_s_per_unit": gains["kv"], "command_limit_V": 10.0},
        )
    pulses = None
    if "pulses_N" in d:
        pulses = np.ravel(np.asarray(d["pulses_N"], dtype=np.float64))
        if len(pulses) != len(ds.time_s):
            raise InputError(
                f"{path.name}: pulses_N", f"as long as t ({len(ds.time_s)} samples)", len(pulses)
            )
    return ReplayRun(
        name=path.name,
        joint="slide",
        time_s=ds.time_s,
        command_V=ds.command_V,
        torque_per_volt=ds.torque_per_volt,
        position=ds.position,
        position_channel="qm",
        reference=ds.reference,
        controller=controller,
        added_command_V=None if pulses is None else EMPS_PULSE_GAIN_V_PER_N * pulses,
    )


def model_from_config(cfg: ExperimentConfig, source: str) -> SimModel:
    """The model an experiment config describes (its MJCF at its physics step, overrides
    and effects)."""
    offset = None if cfg.offset_angle_deg is None else math.radians(cfg.offset_angle_deg)
    return SimModel(cfg.model_spec(), source, dict(cfg.plant_overrides), dict(cfg.effects), offset)


def model_from_run(run: ReplayRun) -> SimModel:
    """The model the run's own sidecar records: its experiment config where it has one,
    else the asset for its joint with the sidecar's model parameters."""
    if run.joint == "slide":
        return model_from_config(load_config(asset_path(EMPS_CONFIG)), f"assets/{EMPS_CONFIG}")
    if run.config is not None:
        return model_from_config(run.config, f"{run.name} (sidecar config)")
    m = run.sidecar_model
    overrides = {
        k: float(m[k])
        for k in ("inertia_kg_m2", "viscous_Nm_s_per_rad", "coulomb_Nm")
        if isinstance(m.get(k), (int, float))
    }
    overrides["torque_per_volt_Nm_per_V"] = run.torque_per_volt
    return SimModel(load_spec(None), f"{run.name} (sidecar model)", overrides)


def _check_model(run: ReplayRun, plant: Plant) -> None:
    if plant.joint_type != run.joint:
        raise InputError(
            "--config",
            f"a model whose driven joint is a {run.joint} (the run's joint)",
            f"a {plant.joint_type} joint",
        )


# -- errors -------------------------------------------------------------------------------
def _pct(x: F64, xhat: F64) -> float | None:
    norm = float(np.linalg.norm(x))
    return None if norm == 0.0 else 100.0 * float(np.linalg.norm(x - xhat)) / norm


def _windows_gradient(x: F64, bounds: list[tuple[int, int]], dt: float) -> F64:
    out = np.empty_like(x)
    for a, b in bounds:
        out[a:b] = np.gradient(x[a:b], dt) if b - a > 1 else 0.0
    return out


def _edge_rms(measured: EdgeEvents | None, simulated: EdgeEvents | None) -> float | None:
    """rms of (simulated - measured) edge times, each measured edge paired with the nearest
    simulated edge of the same count and direction (None where there are no edges)."""
    if measured is None or simulated is None or len(measured) == 0 or len(simulated) == 0:
        return None
    diffs = []
    for c, s in {(int(c), int(s)) for c, s in zip(measured.counts_after, measured.direction, strict=True)}:
        mt = measured.time_s[(measured.counts_after == c) & (measured.direction == s)]
        st = np.sort(simulated.time_s[(simulated.counts_after == c) & (simulated.direction == s)])
        if len(st) == 0:
            continue
        i = np.clip(np.searchsorted(st, mt), 1, len(st)) if len(st) > 1 else np.zeros(len(mt), dtype=int)
        if len(st) > 1:
            near = np.where(np.abs(st[i - 1] - mt) <= np.abs(st[np.minimum(i, len(st) - 1)] - mt), i - 1, i)
            near = np.minimum(near, len(st) - 1)
        else:
            near = i
        diffs.append(st[near] - mt)
    if not diffs:
        return None
    d = np.concatenate(diffs)
    return float(np.sqrt(np.mean(d * d)))


def simulation_errors(
    position: F64 | None,
    simulated: F64,
    dt: float,
    bounds: list[tuple[int, int]],
    command: F64 | None = None,
    simulated_command: F64 | None = None,
    counts: NDArray[np.int64] | None = None,
    simulated_counts: NDArray[np.int64] | None = None,
    edges: EdgeEvents | None = None,
    simulated_edges: EdgeEvents | None = None,
) -> dict[str, float | None]:
    """The replay's errors (`ERROR_KEYS`); velocity and acceleration by central
    differences of both positions inside each window of ``bounds``."""
    out: dict[str, float | None] = dict.fromkeys(ERROR_KEYS)
    if position is not None:
        out["position_error_pct"] = _pct(position, simulated)
        v, vs = _windows_gradient(position, bounds, dt), _windows_gradient(simulated, bounds, dt)
        out["velocity_error_pct"] = _pct(v, vs)
        out["acceleration_error_pct"] = _pct(
            _windows_gradient(v, bounds, dt), _windows_gradient(vs, bounds, dt)
        )
    if command is not None and simulated_command is not None:
        out["torque_error_pct"] = _pct(command, simulated_command)
    if counts is not None and simulated_counts is not None:
        out["counts_agreement"] = float(np.mean(counts == simulated_counts))
    out["edge_time_error_rms_s"] = _edge_rms(edges, simulated_edges)
    return out


# -- the two modes -------------------------------------------------------------------------
def run_encoder(run: ReplayRun, model: SimModel) -> Encoder:
    """The run's encoder with the model's offset angle (else the sidecar's, else fitted
    from the counts against the position) and the model's hysteresis."""
    assert run.counts_per_rev is not None
    delta = 2 * math.pi / run.counts_per_rev
    a = model.offset_angle_rad if model.offset_angle_rad is not None else run.offset_angle_rad
    if a is None and run.position is not None and run.counts is not None:
        from rosdrill.identify.encoder_fit import offset_from_counts

        a = offset_from_counts(run.position, run.counts, delta)
    if a is None:
        raise InputError(
            f"{run.name}: offset_angle_rad", "in the sidecar, or a position channel to fit it from"
        )
    return Encoder(run.counts_per_rev, a, model.hysteresis_rad)


def _closed_loop(run: ReplayRun, model: SimModel, controller: tuple[str, dict[str, Any]]) -> ReplayResult:
    if run.reference is None:
        raise InputError(
            f"{run.name}: column reference_rad", "present: closed-loop replay follows the run's reference"
        )
    plant = model.plant()
    _check_model(run, plant)
    hook = model.hook()
    law = make_controller(controller[0], **controller[1])
    n = len(run.time_s)
    dt = run.dt
    if run.joint == "slide":
        q, u = _position_loop(run, plant, law, hook, dt)
        counts_sim = None
        edges_sim = None
    else:
        encoder = run_encoder(run, model)
        rec = run_closed_loop(
            plant,
            encoder,
            law,
            SampledReference(run.reference, dt, run.reference_description),
            control_rate_hz=1.0 / dt,
            duration_s=n * dt,
            capture_edges=run.edges is not None,
            hook=hook,
        )
        assert rec.angle_true_rad is not None
        q, u, counts_sim, edges_sim = rec.angle_true_rad, rec.command_V, rec.encoder_counts, rec.edges
    plant.close()
    errors = simulation_errors(
        run.position, q, dt, [(0, n)], run.command_V, u, run.counts, counts_sim, run.edges, edges_sim
    )
    return ReplayResult(
        "closed-loop",
        errors,
        run.time_s,
        run.position,
        q,
        run.command_V,
        u,
        run.counts,
        counts_sim,
        None,
        model.source,
    )


def _position_loop(
    run: ReplayRun, plant: Plant, law: Any, hook: EffectHook | None, dt: float
) -> tuple[F64, F64]:
    """The loop on a position sensor (EMPS): sample, control, add the recorded input, hold."""
    q, u = position_loop(run, plant, [law], hook, dt)
    return q[:, 0], u[:, 0]


def position_loop(
    run: ReplayRun, plant: Plant, laws: list[Any], hook: EffectHook | None, dt: float
) -> tuple[F64, F64]:
    """The position-sensor loop for the plant's K drills (one law each): (n, K) positions
    and commands."""
    from rosdrill.sim.control import ScalarBank

    assert run.reference is not None
    h = float(plant.model.opt.timestep)
    n_sub = control_substeps(1.0 / dt, h)
    n, k = len(run.time_s), plant.n
    p0 = float(run.position[0]) if run.position is not None else 0.0
    plant.reset(p0, 0.0)
    if hook is not None:
        hook.reset(plant)
    bank = ScalarBank(laws)
    bank.reset(LoopContext(dt, 0.0, plant.parameters.command_limit_V, 0.0, 0.0), k)
    added = run.added_command_V if run.added_command_V is not None else np.zeros(n)
    q, u = np.empty((n, k)), np.empty((n, k))
    theta, omega = np.empty((n_sub, k)), np.empty((n_sub, k))
    none = EdgeEvents()
    for j in range(n):
        y = plant.angle_rad
        q[j] = y
        cmd = bank.step(j * dt, y, float(run.reference[j]), none) + added[j]
        u[j] = cmd
        plant.advance(cmd, n_sub, theta, omega, j * dt, hook)
    return q, u


def _shooting(run: ReplayRun, model: SimModel, window_s: float) -> ReplayResult:
    if run.position is None:
        raise InputError(
            f"{run.name}: column angle_ref_rad",
            "present: multiple shooting starts each window from the measured state",
        )
    plant = model.plant()
    _check_model(run, plant)
    plant.close()
    dt = run.dt
    n = len(run.time_s)
    w = max(2, int(round(window_s / dt)))
    bounds = window_bounds(n, w)
    q = shoot(model.spec, run.position, run.command_V, dt, bounds, model.overrides, model.effects)[:, 0]
    counts_sim = None
    if run.counts is not None and run.counts_per_rev is not None and run.joint == "hinge":
        enc = run_encoder(run, model)
        counts_sim = np.empty(n, dtype=np.int64)
        for a, b in bounds:
            counts_sim[a:b] = enc.count_sequence(q[a:b], int(run.counts[a]))
    errors = simulation_errors(run.position, q, dt, bounds, counts=run.counts, simulated_counts=counts_sim)
    return ReplayResult(
        "shooting",
        errors,
        run.time_s,
        run.position,
        q,
        run.command_V,
        run.command_V,
        run.counts,
        counts_sim,
        w * dt,
        model.source,
        ["torque_error_pct is null in shooting: the command is the measured one"],
    )


def replay(
    run: ReplayRun, model: SimModel, mode: str | None = None, window_s: float | None = None
) -> ReplayResult:
    """Simulate ``run`` through ``model``; ``mode`` None: closed loop where the run
    declares its controller, else shooting."""
    if mode is None:
        mode = "closed-loop" if run.controller is not None else "shooting"
    if mode not in MODES:
        raise InputError("--mode", f"one of {', '.join(MODES)}", mode)
    if mode == "closed-loop":
        if run.controller is None:
            raise InputError(
                f"{run.name}: controller",
                "declared by the run (sidecar metadata controller_name and controller_params) for "
                "closed-loop replay; --mode shooting needs none",
            )
        return _closed_loop(run, model, run.controller)
    if window_s is None:
        window_s = WINDOW_S[run.joint]
    if not (math.isfinite(window_s) and window_s > 0):
        raise InputError("--window-s", "a number > 0", window_s)
    return _shooting(run, model, window_s)

"""The sampled closed loop: sample the encoder, run the controller, hold the command.

Timing (one control period T_c = n_sub x timestep)::

    t_k = k T_c:  counts_k = floor((theta(t_k) + a)/delta)   (latched)
                  u_k = controller.step(t_k, delta counts_k, theta_d(t_k), edges in (t_{k-1}, t_k])
    [t_k, t_{k+1}): command u_k held; n_sub physics steps; every edge timed inside its step

One driver for one drill or N: the plant, the encoder and the controller are the
same blocks with per-drill arrays, and a one-drill run is the N = 1 case.
"""

from __future__ import annotations

import math
import platform
from dataclasses import dataclass, field
from typing import Any, Protocol

import mujoco
import numpy as np

from rosdrill.io import termination
from rosdrill.io.errors import InputError
from rosdrill.io.record import EdgeEvents, RunRecord
from rosdrill.sim.control import BatchController, LoopContext, ScalarBank, VectorisedOne
from rosdrill.sim.encoder import Encoder
from rosdrill.sim.plant import Plant, StepHook
from rosdrill.sim.reference import Reference, SinusoidReference

__all__ = [
    "BlockSink",
    "LoopSettings",
    "SinusoidReference",
    "as_batch",
    "control_substeps",
    "run_closed_loop",
    "versions",
]


class BlockSink(Protocol):
    """Receives a one-drill run in blocks while it goes (the rerun logger is one)."""

    def log_block(self, start: int, channels: dict[str, np.ndarray], edges: EdgeEvents) -> None: ...


def versions() -> dict[str, str]:
    import numpy
    import scipy

    out = {
        "python": platform.python_version(),
        "mujoco": mujoco.__version__,
        "numpy": numpy.__version__,
        "scipy": scipy.__version__,
    }
    try:
        from importlib.metadata import version

        out["rosdrill"] = version("rosdrill")
    except Exception:  # not installed (running from a checkout)
        out["rosdrill"] = "unknown"
    return out


def control_substeps(control_rate_hz: float, timestep_s: float) -> int:
    """Physics steps per control period; the period must be an integer multiple."""
    if isinstance(control_rate_hz, bool) or not isinstance(control_rate_hz, (int, float)):
        raise InputError("loop.control_rate_hz", "a number > 0", control_rate_hz)
    if not (math.isfinite(control_rate_hz) and control_rate_hz > 0):
        raise InputError("loop.control_rate_hz", "> 0", control_rate_hz)
    ratio = 1.0 / (control_rate_hz * timestep_s)
    n = round(ratio)
    if n < 1 or abs(ratio - n) > 1e-9 * max(ratio, 1.0):
        raise InputError(
            "loop.control_rate_hz",
            f"a rate whose period is an integer multiple of the model timestep {timestep_s:g} s "
            f"(e.g. {1.0 / (max(n, 1) * timestep_s):g} Hz)",
            control_rate_hz,
        )
    return n


def as_batch(controller: Any, n: int) -> BatchController:
    """The loop's view of a controller: vectorised laws as they are, others one per drill."""
    if isinstance(controller, (ScalarBank, VectorisedOne)):
        return controller
    if isinstance(controller, list):
        return ScalarBank(controller)
    if getattr(type(controller), "vectorised", False):
        return VectorisedOne(controller)
    if n == 1:
        return ScalarBank([controller])
    raise InputError("controller", f"a vectorised controller, or a list of {n} controllers (one per drill)")


@dataclass
class LoopSettings:
    """Sampling of the loop: control rate, duration, and what is recorded."""

    control_rate_hz: float = 20_000.0
    duration_s: float = 0.2
    capture_edges: bool = True
    block_steps: int = 2000

    def samples(self, period_s: float) -> int:
        d = self.duration_s
        if isinstance(d, bool) or not isinstance(d, (int, float)) or not (math.isfinite(d) and d > 0):
            raise InputError("loop.duration_s", "a finite number > 0", d)
        n = round(d / period_s)
        if n < 2:
            raise InputError("loop.duration_s", f"at least two control periods ({2 * period_s:g} s)", d)
        return n


@dataclass
class _Trace:
    """The channels of a run as it goes, (time, drill)."""

    n: int
    drills: int
    angle: np.ndarray = field(init=False)
    counts: np.ndarray = field(init=False)
    command: np.ndarray = field(init=False)
    reference: np.ndarray = field(init=False)
    edges: list[EdgeEvents] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.angle = np.empty((self.n, self.drills))
        self.counts = np.empty((self.n, self.drills), dtype=np.int64)
        self.command = np.empty((self.n, self.drills))
        self.reference = np.empty(self.n)


def run_closed_loop(
    plant: Plant,
    encoder: Encoder,
    controller: Any,
    reference: Reference,
    *,
    control_rate_hz: float = 20_000.0,
    duration_s: float = 0.2,
    sink: BlockSink | None = None,
    block_steps: int = 2000,
    metadata: dict[str, Any] | None = None,
    description: str = "simulated Ros-Drill run",
    capture_edges: bool = True,
    hook: StepHook | None = None,
) -> RunRecord:
    """Run the loop from rest at theta = 0 and return the run record.

    Parameters
    ----------
    plant, encoder, controller, reference : the blocks of the loop. For N drills the
        encoder's offsets are one per drill (or one for all), and the controller is a
        vectorised law or a list of N controllers.
    control_rate_hz : controller sampling rate; its period must be an integer
        multiple of the plant's timestep.
    duration_s : simulated time; ``round(duration_s * control_rate_hz)`` samples.
    sink : receives blocks of ``block_steps`` samples while a one-drill run goes (rerun).
    metadata : merged into the record's metadata (seed, config, ...).
    capture_edges : whether a capture timer is wired: edge times are found, passed to
        the controller and recorded (False: the controller gets no edges, the record none).
    hook : acts before every physics step (effect blocks: `rosdrill.sim.blocks`).

    Returns a one-drill record for N = 1, else an N-drill record (``record.drill(i)``).
    """
    settings = LoopSettings(control_rate_hz, duration_s, capture_edges, block_steps)
    h = float(plant.model.opt.timestep)
    n_sub = control_substeps(control_rate_hz, h)
    period_s = n_sub * h
    n = settings.samples(period_s)
    drills = plant.n
    if encoder.n is not None and encoder.n != drills:
        raise InputError("encoder.offset_angle", f"one offset angle, or one per drill ({drills})", encoder.n)
    law = as_batch(controller, drills)
    params = plant.parameters
    plant.reset()
    if hook is not None and hasattr(hook, "reset"):
        hook.reset(plant)
    law.reset(
        LoopContext(
            control_period_s=period_s,
            resolution_rad=encoder.resolution_rad,
            command_limit_V=params.command_limit_V,
            reference_amplitude_rad=reference.amplitude_rad,
            reference_frequency_hz=reference.frequency_hz,
        ),
        drills,
    )
    trace = _Trace(n, drills)
    _drive(plant, encoder, law, reference, trace, n_sub, period_s, h, settings, sink, hook)
    return _record(
        plant, encoder, reference, trace, n_sub, period_s, description, metadata, controller, capture_edges
    )


def _drive(
    plant: Plant,
    encoder: Encoder,
    law: BatchController,
    reference: Reference,
    trace: _Trace,
    n_sub: int,
    period_s: float,
    h: float,
    settings: LoopSettings,
    sink: BlockSink | None,
    hook: StepHook | None,
) -> None:
    drills = plant.n
    theta = np.empty((n_sub + 1, drills))
    omega = np.empty((n_sub + 1, drills))
    theta[0] = plant.angle_rad
    omega[0] = plant.velocity_rad_s
    c_now = encoder.counts(theta[0])
    delta = encoder.resolution_rad
    pending = EdgeEvents()
    block_start, block_edges = 0, len(trace.edges)
    for k in range(trace.n):
        termination.check()  # a SIGTERM whose exit Python dropped on the way (40 ns)
        t_k = k * period_s
        trace.angle[k] = theta[0]
        trace.counts[k] = c_now
        r_k = reference(t_k)
        trace.reference[k] = r_k
        u = law.step(t_k, (delta * c_now).astype(np.float64, copy=False), r_k, pending)
        trace.command[k] = u
        plant.advance(u, n_sub, theta[1:], omega[1:], t_k, hook)
        c_now, pending = encoder.advance(t_k, h, theta, omega, c_now, settings.capture_edges)
        if len(pending):
            trace.edges.append(pending)
        theta[0] = theta[-1]
        omega[0] = omega[-1]
        if sink is not None and (k + 1 - block_start >= settings.block_steps or k == trace.n - 1):
            _send(sink, trace, block_start, k + 1, period_s, delta, trace.edges[block_edges:])
            block_start, block_edges = k + 1, len(trace.edges)


def _send(
    sink: BlockSink,
    trace: _Trace,
    start: int,
    stop: int,
    period_s: float,
    delta: float,
    edges: list[EdgeEvents],
) -> None:
    sl = slice(start, stop)
    counts = trace.counts[sl, 0]
    sink.log_block(
        start,
        {
            "time_s": np.arange(start, stop, dtype=np.float64) * period_s,
            "angle_true_rad": trace.angle[sl, 0],
            "encoder_counts": counts,
            "reading_rad": delta * counts,
            "reference_rad": trace.reference[sl],
            "command_V": trace.command[sl, 0],
        },
        EdgeEvents.concatenate(edges).of(0),
    )


def _record(
    plant: Plant,
    encoder: Encoder,
    reference: Reference,
    trace: _Trace,
    n_sub: int,
    period_s: float,
    description: str,
    metadata: dict[str, Any] | None,
    controller: Any,
    settings_edges: bool,
) -> RunRecord:
    params = plant.parameters
    arrays = plant.parameter_arrays()
    one = plant.n == 1
    name = type(controller[0] if isinstance(controller, list) else controller).__name__
    meta: dict[str, Any] = {
        "versions": versions(),
        "control_rate_hz": 1.0 / period_s,
        "physics_substeps": n_sub,
        "reference": reference.describe() if hasattr(reference, "describe") else {},
        "controller": name,
        "model_file": str(plant.model_path) if plant.model_path is not None else "(MjSpec)",
        "mujoco_warnings": plant.warnings(),
        "threads": len(plant.models),
    }
    if isinstance(reference, SinusoidReference):  # the historical keys of the run file
        meta["reference"] = {"amplitude_rad": reference.amplitude_rad, "frequency_hz": reference.frequency_hz}
    meta.update(metadata or {})
    model = (
        params.as_dict()
        if one
        else {**arrays, **{k: v for k, v in params.as_dict().items() if k not in arrays}}
    )
    edges = EdgeEvents.concatenate(trace.edges)
    offsets = encoder.offset_angle_rad
    if not one and not isinstance(offsets, np.ndarray):
        offsets = np.full(plant.n, offsets)

    def ch(x: np.ndarray) -> np.ndarray:
        return x[:, 0] if one else x

    return RunRecord(
        time_s=np.arange(trace.n, dtype=np.float64) * period_s,
        command_V=ch(trace.command),
        encoder_counts=ch(trace.counts),
        counts_per_rev=encoder.counts_per_rev,
        torque_per_volt_Nm_per_V=params.torque_per_volt_Nm_per_V
        if one
        else arrays["torque_per_volt_Nm_per_V"],
        description=description,
        angle_true_rad=ch(trace.angle),
        reference_rad=trace.reference,
        edges=None if not settings_edges else (edges.of(0) if one else edges),
        offset_angle_rad=offsets,
        model=model,
        metadata=meta,
    )

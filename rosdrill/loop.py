"""The sampled closed loop: sample the encoder, run the controller, hold the command.

Timing (one control period T_c = n_sub x timestep)::

    t_k = k T_c:  counts_k = floor((theta(t_k) + a)/delta)   (latched)
                  u_k = controller.step(t_k, delta counts_k, theta_d(t_k), edges in (t_{k-1}, t_k])
    [t_k, t_{k+1}): command u_k held; n_sub physics steps; every edge timed inside its step

The reference is theta_d = A_d sin(2 pi f_d t) (`SinusoidReference`).
"""

from __future__ import annotations

import math
import platform
from dataclasses import dataclass
from typing import Any, Protocol

import mujoco
import numpy as np

from controllers.base import Controller, LoopContext
from rosdrill.encoder import EdgeEvents, Encoder
from rosdrill.errors import InputError
from rosdrill.plant import MujocoPlant
from rosdrill.record import RunRecord

__all__ = ["BlockSink", "SinusoidReference", "control_substeps", "run_closed_loop", "versions"]


@dataclass(frozen=True)
class SinusoidReference:
    """theta_d(t) = amplitude_rad sin(2 pi frequency_hz t)."""

    amplitude_rad: float
    frequency_hz: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.amplitude_rad) and self.amplitude_rad >= 0):
            raise InputError("reference.amplitude", "a finite number >= 0", self.amplitude_rad)
        if not (math.isfinite(self.frequency_hz) and self.frequency_hz > 0):
            raise InputError("reference.frequency_hz", "> 0", self.frequency_hz)

    def __call__(self, time_s: float) -> float:
        return self.amplitude_rad * math.sin(2.0 * math.pi * self.frequency_hz * time_s)


class BlockSink(Protocol):
    """Receives the run in blocks while it goes (the rerun logger is one)."""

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


def run_closed_loop(
    plant: MujocoPlant,
    encoder: Encoder,
    controller: Controller,
    reference: SinusoidReference,
    *,
    control_rate_hz: float = 20_000.0,
    duration_s: float = 0.2,
    sink: BlockSink | None = None,
    block_steps: int = 2000,
    metadata: dict[str, Any] | None = None,
    description: str = "simulated Ros-Drill run",
) -> RunRecord:
    """Run the loop from rest at theta = 0 and return the run record.

    Parameters
    ----------
    plant, encoder, controller, reference : the blocks of the loop.
    control_rate_hz : controller sampling rate; its period must be an integer
        multiple of the plant's timestep.
    duration_s : simulated time; ``round(duration_s * control_rate_hz)`` samples.
    sink : receives blocks of ``block_steps`` samples while the run goes (rerun).
    metadata : merged into the record's metadata (seed, config, ...).
    """
    params = plant.parameters
    n_sub = control_substeps(control_rate_hz, params.timestep_s)
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise InputError("loop.duration_s", "> 0", duration_s)
    period_s = n_sub * params.timestep_s
    n = max(1, round(duration_s / period_s))

    plant.reset()
    controller.reset(
        LoopContext(
            control_period_s=period_s,
            resolution_rad=encoder.resolution_rad,
            command_limit_V=params.command_limit_V,
            reference_amplitude_rad=reference.amplitude_rad,
            reference_frequency_hz=reference.frequency_hz,
        )
    )
    time_s = np.arange(n, dtype=np.float64) * period_s
    angle = np.empty(n)
    counts = np.empty(n, dtype=np.int64)
    ref = np.empty(n)
    command = np.empty(n)
    edge_parts: list[EdgeEvents] = []
    block_edges: list[EdgeEvents] = []
    empty = EdgeEvents()
    pending: list[EdgeEvents] = []

    m, d = plant.model, plant.data
    qpos, qvel, ctrl = d.qpos, d.qvel, d.ctrl
    act = plant.actuator_index
    h = params.timestep_s
    step = mujoco.mj_step
    count_of = encoder.count
    block_start = 0
    theta = float(qpos[0])
    omega = float(qvel[0])
    c_now = count_of(theta)
    for k in range(n):
        t_k = k * period_s
        angle[k] = theta
        counts[k] = c_now
        r_k = reference(t_k)
        ref[k] = r_k
        edges_k = EdgeEvents.concatenate(pending) if pending else empty
        pending = []
        u = float(controller.step(t_k, encoder.resolution_rad * c_now, r_k, edges_k))
        command[k] = u
        ctrl[act] = u
        for j in range(n_sub):
            step(m, d)
            theta1 = float(qpos[0])
            omega1 = float(qvel[0])
            c1 = count_of(theta1)
            if c1 != c_now or omega * omega1 <= 0.0:
                t0 = t_k + j * h
                ev = encoder.edges_in_step(t0, t0 + h, theta, theta1, omega, omega1)
                if len(ev):
                    pending.append(ev)
                    edge_parts.append(ev)
                    block_edges.append(ev)
            theta, omega, c_now = theta1, omega1, c1
        if sink is not None and (k + 1 - block_start >= block_steps or k == n - 1):
            sl = slice(block_start, k + 1)
            sink.log_block(
                block_start,
                {
                    "time_s": time_s[sl],
                    "angle_true_rad": angle[sl],
                    "encoder_counts": counts[sl],
                    "reading_rad": encoder.resolution_rad * counts[sl],
                    "reference_rad": ref[sl],
                    "command_V": command[sl],
                },
                EdgeEvents.concatenate(block_edges),
            )
            block_edges = []
            block_start = k + 1

    warnings = plant.warnings()
    model_params = params.as_dict()
    meta: dict[str, Any] = {
        "versions": versions(),
        "control_rate_hz": 1.0 / period_s,
        "physics_substeps": n_sub,
        "reference": {"amplitude_rad": reference.amplitude_rad, "frequency_hz": reference.frequency_hz},
        "controller": type(controller).__name__,
        "model_file": str(plant.model_path),
        "mujoco_warnings": warnings,
    }
    meta.update(metadata or {})
    return RunRecord(
        time_s=time_s,
        command_V=command,
        encoder_counts=counts,
        counts_per_rev=encoder.counts_per_rev,
        torque_per_volt_Nm_per_V=params.torque_per_volt_Nm_per_V,
        description=description,
        angle_true_rad=angle,
        reference_rad=ref,
        edges=EdgeEvents.concatenate(edge_parts),
        offset_angle_rad=encoder.offset_angle_rad,
        model=model_params,
        metadata=meta,
    )

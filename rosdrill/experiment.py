"""Build the blocks of one experiment from its configuration and run it."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from controllers import make_controller
from rosdrill.config import ExperimentConfig
from rosdrill.encoder import Encoder
from rosdrill.loop import BlockSink, SinusoidReference, control_substeps, run_closed_loop
from rosdrill.plant import MujocoPlant
from rosdrill.record import RunRecord
from rosdrill.units import deg_to_rad, rad_to_deg

__all__ = ["Experiment", "SteadyState", "steady_state"]


@dataclass(frozen=True)
class SteadyState:
    """Motion over the last whole cycles of a run (Zhang & Gao eq. (2))."""

    cycles: int
    a_enc_counts: int
    counts_max: int
    counts_min: int
    a12_rad: float  # A12 = A1 + A2, true peak-to-peak stroke
    bias_rad: float  # A12-b = (A1 - A2) / 2

    def as_dict(self) -> dict[str, Any]:
        return {
            "cycles": self.cycles,
            "a_enc_counts": self.a_enc_counts,
            "counts_max": self.counts_max,
            "counts_min": self.counts_min,
            "a12_rad": self.a12_rad,
            "bias_rad": self.bias_rad,
        }


def steady_state(record: RunRecord, frequency_hz: float, cycles: int = 20) -> SteadyState:
    """Stroke and bias over the last ``cycles`` whole cycles (at most half the run)."""
    period = 1.0 / frequency_hz
    dt = record.sample_period_s
    n_cycle = period / dt
    total_cycles = int(len(record.time_s) / n_cycle)
    use = max(1, min(cycles, total_cycles // 2))
    start = len(record.time_s) - int(round(use * n_cycle))
    counts = record.encoder_counts[start:]
    out_max, out_min = int(counts.max()), int(counts.min())
    if record.angle_true_rad is not None:
        th = record.angle_true_rad[start:]
        a1, a2 = float(th.max()), float(-th.min())
    else:
        a1 = a2 = math.nan
    return SteadyState(use, out_max - out_min, out_max, out_min, a1 + a2, (a1 - a2) / 2.0)


class Experiment:
    """The blocks of one run, built from an `ExperimentConfig`.

    The offset angle is the configured one, the quantizer's (delta/2), or drawn
    uniformly in (0, delta) from ``numpy.random.default_rng(seed)``.
    """

    def __init__(self, config: ExperimentConfig, seed: int | None = None) -> None:
        self.config = config
        self.seed = seed if seed is not None else (config.seed if config.seed is not None else 0)
        self.plant = MujocoPlant(config.model, overrides=config.plant_overrides or None)
        control_substeps(config.control_rate_hz, self.plant.parameters.timestep_s)
        self.reference = SinusoidReference(deg_to_rad(config.amplitude_deg), config.frequency_hz)
        rng = np.random.default_rng(self.seed)
        if config.quantizer:
            self.encoder = Encoder.quantizer(config.counts_per_rev)
        elif config.offset_angle_deg is not None:
            self.encoder = Encoder(config.counts_per_rev, deg_to_rad(config.offset_angle_deg))
        else:
            self.encoder = Encoder.with_random_offset(config.counts_per_rev, rng)
        self.controller = make_controller(config.controller, **config.controller_params)

    def run(self, sink: BlockSink | None = None) -> RunRecord:
        cfg = self.config
        return run_closed_loop(
            self.plant,
            self.encoder,
            self.controller,
            self.reference,
            control_rate_hz=cfg.control_rate_hz,
            duration_s=cfg.duration_s,
            sink=sink,
            description=cfg.description,
            metadata={
                "seed": self.seed,
                "controller_name": cfg.controller,
                "controller_params": dict(cfg.controller_params),
                "config": cfg.as_dict(),
            },
        )

    def summary(self, record: RunRecord) -> dict[str, Any]:
        ss = steady_state(record, self.config.frequency_hz)
        return {
            "offset_angle_deg": rad_to_deg(self.encoder.offset_angle_rad),
            "offset_angle_over_resolution": self.encoder.offset_angle_rad / self.encoder.resolution_rad,
            "ideal_bias_deg": rad_to_deg(
                (self.encoder.resolution_rad - 2 * self.encoder.offset_angle_rad) / 2
            ),
            "a_enc_counts": ss.a_enc_counts,
            "counts_range": [ss.counts_min, ss.counts_max],
            "a12_deg": rad_to_deg(ss.a12_rad),
            "bias_deg": rad_to_deg(ss.bias_rad),
            "desired_a12_deg": 2 * self.config.amplitude_deg,
            "cycles": ss.cycles,
            "command_peak_V": float(np.max(np.abs(record.command_V))),
        }

"""Build the blocks of one experiment from its configuration and run it."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from controllers import make_controller
from rosdrill.config import ExperimentConfig
from rosdrill.descriptors import describe
from rosdrill.encoder import Encoder
from rosdrill.loop import BlockSink, SinusoidReference, control_substeps, run_closed_loop
from rosdrill.plant import MujocoPlant
from rosdrill.record import RunRecord
from rosdrill.units import deg_to_rad, rad_to_deg

__all__ = ["Experiment", "SteadyState", "steady_state"]


@dataclass(frozen=True)
class SteadyState:
    """Motion over the last whole cycles of a run, per-cycle means (Zhang & Gao eq. (2))."""

    cycles: int
    a_enc_counts: int
    counts_max: int
    counts_min: int
    symmetric_fraction: float
    a12_rad: float  # mean over cycles of A12 = A1 + A2, true peak-to-peak stroke
    bias_rad: float  # mean over cycles of A12-b = (A1 - A2) / 2
    bias_min_rad: float
    bias_max_rad: float


def steady_state(record: RunRecord, frequency_hz: float, cycles: int = 20) -> SteadyState:
    """Per-cycle descriptors over the last ``cycles`` whole cycles (at most half the run).

    ``counts_max``/``counts_min`` are the extremes over those cycles; a12 and bias are
    per-cycle means, with the range of the per-cycle bias.
    """
    result = describe(record, frequency_hz)
    use = result.cycles[-max(1, min(cycles, len(result.cycles) // 2)) :]
    cmax = max(c.values["counts_max"] for c in use)
    cmin = min(c.values["counts_min"] for c in use)
    known = use[0].values.get("a12_true_rad") is not None
    a12 = np.array([c.values.get("a12_true_rad") for c in use], dtype=float) if known else np.zeros(0)
    bias = np.array([c.values.get("bias_true_rad") for c in use], dtype=float) if known else np.zeros(0)
    return SteadyState(
        cycles=len(use),
        a_enc_counts=cmax - cmin,
        counts_max=cmax,
        counts_min=cmin,
        symmetric_fraction=float(np.mean([c.values["symmetric"] for c in use])),
        a12_rad=float(np.mean(a12)) if known else math.nan,
        bias_rad=float(np.mean(bias)) if known else math.nan,
        bias_min_rad=float(np.min(bias)) if known else math.nan,
        bias_max_rad=float(np.max(bias)) if known else math.nan,
    )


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
            "symmetric_fraction": ss.symmetric_fraction,
            "a12_deg": rad_to_deg(ss.a12_rad),
            "bias_deg": rad_to_deg(ss.bias_rad),
            "bias_range_deg": [rad_to_deg(ss.bias_min_rad), rad_to_deg(ss.bias_max_rad)],
            "desired_a12_deg": 2 * self.config.amplitude_deg,
            "cycles": ss.cycles,
            "command_peak_V": float(np.max(np.abs(record.command_V))),
        }

"""Build the blocks of one experiment from its configuration and run it."""

from __future__ import annotations

from typing import Any

import numpy as np

from rosdrill import case
from rosdrill.analysis.descriptors import RunDescriptors, describe
from rosdrill.analysis.outcome import judge
from rosdrill.config import ExperimentConfig
from rosdrill.identify.simmodel import effect_hook
from rosdrill.io.errors import InputError
from rosdrill.io.record import RunRecord
from rosdrill.io.units import deg_to_rad, rad_to_deg
from rosdrill.sim.control import make_controller
from rosdrill.sim.encoder import Encoder
from rosdrill.sim.loop import BlockSink, control_substeps, run_closed_loop
from rosdrill.sim.plant import MujocoPlant

__all__ = ["Experiment"]


class Experiment:
    """The blocks of one run, built from an `ExperimentConfig`.

    The offset angle is the configured one, the quantizer's (delta/2), or drawn
    uniformly in (0, delta) from ``numpy.random.default_rng(seed)``.
    """

    def __init__(self, config: ExperimentConfig, seed: int | None = None) -> None:
        self.config = config
        self.seed = seed if seed is not None else (config.seed if config.seed is not None else 0)
        # the model file as it is (its path in the run file), or at another physics step
        model = config.model if config.physics_step_s is None else config.model_spec()
        self.plant = MujocoPlant(model, overrides=config.plant_overrides or None)
        if self.plant.joint_type != "hinge":
            self.plant.close()
            raise InputError(
                "plant.model",
                "a model whose driven joint is a hinge (the encoder counts an angle, per revolution)",
                f"a {self.plant.joint_type} joint",
            )
        control_substeps(config.control_rate_hz, self.plant.parameters.timestep_s)
        self.reference = config.reference()
        rng = np.random.default_rng(self.seed)
        if config.quantizer:
            self.encoder = Encoder.quantizer(config.counts_per_rev)
        elif config.offset_angle_deg is not None:
            self.encoder = Encoder(config.counts_per_rev, deg_to_rad(config.offset_angle_deg))
        else:
            self.encoder = Encoder.with_random_offset(config.counts_per_rev, rng)
        hysteresis = config.effects.get("encoder_hysteresis", {}).get("hysteresis", 0.0)
        if hysteresis:
            if not hysteresis < self.encoder.resolution_rad:
                raise InputError(
                    "effects.encoder_hysteresis.hysteresis",
                    f"in [0, resolution) = [0, {self.encoder.resolution_rad:.6g}) rad",
                    hysteresis,
                )
            self.encoder = Encoder(config.counts_per_rev, self.encoder.offset_angle_rad, hysteresis)
        self.hook = effect_hook(config.effects)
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
            hook=self.hook,
            description=cfg.description,
            metadata={
                "seed": self.seed,
                "controller_name": cfg.controller,
                "controller_params": dict(cfg.controller_params),
                "config": cfg.as_dict(),
            },
        )

    def describe(self, record: RunRecord) -> RunDescriptors:
        """Per-cycle descriptors of the run (the judge's input and the recording's views)."""
        return describe(
            record,
            self.config.frequency_hz,
            frequency_field="reference.frequency_hz",
            duration_field="loop.duration_s",
        )

    def cycles(self, record: RunRecord) -> list[Any]:
        """Per-cycle descriptors of the run (for the recording's per-cycle views)."""
        return self.describe(record).cycles

    def basic_summary(self, record: RunRecord) -> dict[str, Any]:
        """What every run has, whatever its reference: the encoder, the reading, the command."""
        return {
            "reference": self.reference.describe(),
            "offset_angle_deg": rad_to_deg(self.encoder.offset_angle_rad),
            "offset_angle_over_resolution": self.encoder.offset_angle_rad / self.encoder.resolution_rad,
            "counts_range": [int(record.encoder_counts.min()), int(record.encoder_counts.max())],
            "command_peak_V": float(np.max(np.abs(record.command_V))),
        }

    def summary(self, record: RunRecord, descriptors: RunDescriptors | None = None) -> dict[str, Any]:
        """The run judged; ``descriptors``: its `describe` result, where made already."""
        ss = judge(
            record,
            self.config.frequency_hz,
            case.JUDGE_CYCLES,
            frequency_field="reference.frequency_hz",
            duration_field="loop.duration_s",
            descriptors=descriptors,
        )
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

"""Scripted experiments: `run` one drill, `run_many` drills at once, each a `Run`.

    import rosdrill

    r = rosdrill.run(**{"encoder.offset_angle_deg": 0.03, "controller.name": "pid"})
    r = rosdrill.run(encoder__offset_angle_deg=0.03)        # the same: "__" stands for "."
    print(r.outcome.a12_rad, r.outcome.symmetric_fraction)
    r.save("runs")                                         # run.csv, run.json, run.edges.csv
    r.to_rerun("runs/run.rrd")                             # or "spawn"

    runs = rosdrill.run_many(offsets=rosdrill.testing.offsets(16), controller__name="pid")

Overrides use the dotted keys of the TOML configuration (``section.key``, and
``controller.params.NAME``); they are checked by the same schema as a config file, so
a bad key or value raises `rosdrill.InputError` naming it. ``controller=`` takes a
controller object instead of a registered name (your own law: the
`rosdrill.sim.control.Controller` protocol; for `run_many`, a vectorised law or a list
with one controller per drill).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rosdrill import case
from rosdrill.analysis.descriptors import CycleDescriptors, RunDescriptors, describe
from rosdrill.analysis.outcome import Outcome, judge
from rosdrill.config import ExperimentConfig, load_config, parse_config
from rosdrill.io.errors import InputError
from rosdrill.io.record import RunRecord
from rosdrill.io.units import deg_to_rad

__all__ = ["Run", "run", "run_many"]


@dataclass
class Run:
    """One drill's run: the record, its configuration and how it ended.

    ``outcome`` is the outcome judge of simulate, montecarlo and sweep (the last
    `rosdrill.case.JUDGE_CYCLES` cycles): stroke, bias, E_b, symmetric reading,
    settling time. ``cycles`` are the per-cycle descriptors of the whole run.
    """

    record: RunRecord
    config: ExperimentConfig
    _outcome: Outcome | None = field(default=None, repr=False)
    _descriptors: RunDescriptors | None = field(default=None, repr=False)

    @property
    def offset_angle_rad(self) -> float:
        return float(np.asarray(self.record.offset_angle_rad))

    @property
    def resolution_rad(self) -> float:
        return 2 * math.pi / self.record.counts_per_rev

    @property
    def frequency_hz(self) -> float:
        return float(self.config.frequency_hz)

    @property
    def desired_a12_rad(self) -> float:
        """The desired peak-to-peak stroke, 2 A_d."""
        return 2 * deg_to_rad(self.config.amplitude_deg)

    @property
    def outcome(self) -> Outcome:
        if self._outcome is None:
            self._outcome = judge(
                self.record,
                self.frequency_hz,
                case.JUDGE_CYCLES,
                frequency_field="reference.frequency_hz",
                duration_field="loop.duration_s",
                descriptors=self._described(),
            )
        return self._outcome

    @property
    def cycles(self) -> list[CycleDescriptors]:
        """Per-cycle descriptors (`rosdrill.analysis.descriptors.describe`) of the run."""
        return self._described().cycles

    def _described(self) -> RunDescriptors:
        """The run described once; the outcome and the cycles both read it."""
        if self._descriptors is None:
            self._descriptors = describe(
                self.record,
                self.frequency_hz,
                frequency_field="reference.frequency_hz",
                duration_field="loop.duration_s",
            )
        return self._descriptors

    def judged_cycles(self) -> list[CycleDescriptors]:
        """The cycles the outcome judges: the last ``outcome.cycles`` of them."""
        return self.cycles[-self.outcome.cycles :]

    def save(self, directory: str | Path, name: str = "run") -> list[Path]:
        """Write the run file ``DIRECTORY/NAME.csv`` (+ ``.json``, ``.edges.csv``), atomically."""
        out = Path(directory)
        out.mkdir(parents=True, exist_ok=True)
        return self.record.save(out / name)

    def to_rerun(self, target: str | Path = "spawn") -> Path | None:
        """Log the run to rerun: a ``.rrd`` path to save to, or ``"spawn"`` for a viewer.

        Returns the file written (``spawn`` without a display saves beside the working
        directory as ``rosdrill.rrd`` and returns that path), or None when a viewer took it.
        """
        from rosdrill.io.rerun_log import RerunSink, ViewWindow, log_record, run_info
        from rosdrill.sim.encoder import Encoder

        mode = "spawn" if str(target) == "spawn" else f"save:{target}"
        duration = float(self.record.time_s[-1] + self.record.sample_period_s)
        sink = RerunSink(
            mode,
            fallback_path="rosdrill.rrd",
            resolution_rad=self.resolution_rad,
            offset_angle_rad=self.offset_angle_rad,
            window=ViewWindow(duration, self.frequency_hz),
        )
        try:
            seed = self.record.metadata.get("seed")
            sink.log_run_info(
                run_info(self.config, Encoder(self.record.counts_per_rev, self.offset_angle_rad), seed)
            )
            log_record(sink, self.record)
            sink.log_cycles(self.cycles, desired_a12_rad=self.desired_a12_rad)
        except BaseException:
            sink.abort()
            raise
        sink.close()
        return sink.path


def _set_dotted(raw: dict[str, Any], key: str, value: Any) -> None:
    parts = key.split(".")
    if len(parts) < 2 or not all(parts):
        raise InputError(key, "a dotted configuration key, section.key (e.g. encoder.offset_angle_deg)")
    table = raw
    for part in parts[:-1]:
        table = table.setdefault(part, {})
        if not isinstance(table, dict):
            raise InputError(key, f"a key inside a table ({part} is a value)")
    table[parts[-1]] = value


def _config(
    config: str | Path | ExperimentConfig | dict[str, Any] | None, overrides: dict[str, Any]
) -> ExperimentConfig:
    """The configuration: a TOML path, an `ExperimentConfig`, a TOML-like dict or the
    Ros-Drill case, with the dotted overrides applied and every key checked."""
    base_dir = None
    if isinstance(config, ExperimentConfig):
        raw = copy.deepcopy(config.as_dict())
        raw = {s: {k: v for k, v in t.items() if v is not None} for s, t in raw.items()}
        if not raw["controller"]["params"]:
            del raw["controller"]["params"]
    elif isinstance(config, dict):
        raw = copy.deepcopy(config)
    elif config is None:
        raw = {}
    else:
        path = Path(config)
        load_config(path)  # checks the file itself (names --config on a bad one)
        import tomllib

        raw = tomllib.loads(path.read_text(encoding="utf-8"))
        base_dir = path.parent
    for key, value in overrides.items():
        _set_dotted(raw, key.replace("__", "."), value)
    return parse_config(raw, base_dir=base_dir)


def run(
    config: str | Path | ExperimentConfig | dict[str, Any] | None = None,
    *,
    controller: Any = None,
    seed: int | None = None,
    **overrides: Any,
) -> Run:
    """Simulate one closed-loop experiment and return its `Run`.

    ``config``: a TOML file, an `ExperimentConfig`, a dict of TOML tables, or None for
    the Ros-Drill case. ``overrides``: dotted keys (``"encoder.offset_angle_deg"``) or
    the same with ``__`` (``encoder__offset_angle_deg``). ``controller``: a controller
    object to use instead of ``controller.name``. ``seed``: draws the offset angle
    where none is given (else ``run.seed``, else 0).
    """
    from rosdrill.experiment import Experiment

    cfg = _config(config, overrides)
    exp = Experiment(cfg, seed=seed)
    if controller is not None:
        exp.controller = controller
        cfg.controller = type(controller).__name__
    return Run(exp.run(), cfg)


def run_many(
    offsets: Sequence[float] | np.ndarray,
    config: str | Path | ExperimentConfig | dict[str, Any] | None = None,
    *,
    controller: Any = None,
    threads: int | None = None,
    **overrides: Any,
) -> list[Run]:
    """N drills through the batched loop, one per offset angle (radians, each in (0, Δ)).

    The same configuration and overrides as `run` (``encoder.offset_angle_deg`` and
    ``encoder.quantizer`` are refused: the offsets are the argument); the runs equal N
    calls of `run` with those offsets, bit for bit, and come back in order.
    """
    from rosdrill.sim.control import make_batch_controller
    from rosdrill.sim.encoder import Encoder
    from rosdrill.sim.loop import run_closed_loop
    from rosdrill.sim.plant import Plant
    from rosdrill.sim.reference import SinusoidReference

    cfg = _config(config, overrides)
    if cfg.offset_angle_deg is not None or cfg.quantizer:
        raise InputError("encoder.offset_angle_deg", "absent in run_many (the offsets argument gives them)")
    a = np.asarray(offsets, dtype=np.float64).ravel()
    delta = 2 * math.pi / cfg.counts_per_rev
    if a.size == 0 or not np.all(np.isfinite(a)) or np.any(a <= 0) or np.any(a >= delta):
        raise InputError(
            "offsets", f"one or more offset angles in (0, {delta:.6g}) rad, i.e. (0, resolution)"
        )
    n = int(a.size)
    plant = Plant(n, cfg.model, overrides=cfg.plant_overrides or None, threads=threads)
    try:
        if controller is None:
            law: Any = make_batch_controller(cfg.controller, n, [dict(cfg.controller_params)] * n)
        else:
            law = controller
            cfg.controller = type(controller[0] if isinstance(controller, list) else controller).__name__
        rec = run_closed_loop(
            plant,
            Encoder(cfg.counts_per_rev, a if n > 1 else float(a[0])),
            law,
            SinusoidReference(deg_to_rad(cfg.amplitude_deg), cfg.frequency_hz),
            control_rate_hz=cfg.control_rate_hz,
            duration_s=cfg.duration_s,
            description=cfg.description,
            metadata={"controller_name": cfg.controller, "config": cfg.as_dict()},
        )
    finally:
        plant.close()
    records = [rec] if n == 1 else list(rec.drills())
    out = []
    for offset, r in zip(a, records, strict=True):
        c = copy.deepcopy(cfg)
        c.offset_angle_deg = math.degrees(float(offset))
        out.append(Run(r, c))
    return out

"""The one outcome judge: how a run ended, from its per-cycle descriptors.

`judge` describes a run (`rosdrill.analysis.descriptors`) and judges its last
``cycles`` whole cycles (at most half of the run's): the true stroke and bias
(eq. (2)) where the run carries the true angle, the bias error E_b where the offset
angle is known, the reading's extremes and its symmetry, the dwell-time
reconstruction, and the settling time. `rosdrill simulate`, `rosdrill montecarlo`
and `rosdrill sweep` all report from it.

Two words for symmetry, kept apart:

- ``symmetric_fraction``: the share of judged cycles whose reading is symmetric,
  c_max = -c_min (the paper's "same number of steps up and down");
- ``symmetric_2n``: every judged cycle symmetric *and* A_enc = 2n counts (the target
  of a 2n-step law, n = ``n_steps``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from rosdrill.analysis.descriptors import CycleDescriptors, RunDescriptors, describe
from rosdrill.io.record import RunRecord

__all__ = ["Outcome", "judge"]


@dataclass(frozen=True)
class Outcome:
    """How a run ended over its judged cycles (means per cycle; radians, seconds)."""

    cycles: int
    a_enc_counts: int
    counts_max: int
    counts_min: int
    symmetric_fraction: float
    symmetric_2n: bool
    a12_rad: float
    bias_rad: float
    bias_min_rad: float
    bias_max_rad: float
    bias_error_rad: float
    bias_error_ripple_rad: float
    a12_reconstructed_rad: float
    settling_time_s: float
    command_peak_V: float

    def stroke_error(self, desired_a12_rad: float) -> float:
        """|A12 - desired| / desired (NaN for a zero desired stroke)."""
        if desired_a12_rad <= 0:
            return math.nan
        return abs(self.a12_rad - desired_a12_rad) / desired_a12_rad

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def _values(cycles: list[CycleDescriptors], key: str) -> np.ndarray:
    return np.array([np.nan if c.values.get(key) is None else c.values[key] for c in cycles], dtype=float)


def _mean(x: np.ndarray) -> float:
    return float(np.nanmean(x)) if np.isfinite(x).any() else math.nan


def _settling_time(cycles: list[CycleDescriptors], final: float, band: float) -> float:
    """Start of the first cycle after which the 5-cycle moving mean of A12 stays within
    +-band of the final stroke (per-cycle A12 ripples by a few percent)."""
    a12 = _values(cycles, "a12_true_rad")
    if not np.isfinite(a12).all() or len(a12) < 5 or not math.isfinite(final):
        return math.nan
    moving = np.convolve(a12, np.ones(5) / 5, mode="valid")  # moving[k]: cycles k..k+4
    outside = np.nonzero(np.abs(moving - final) > band * final)[0]
    if len(outside) == 0:
        return cycles[0].t_start_s
    if outside[-1] + 1 < len(moving):
        return cycles[outside[-1] + 1 + 4].t_start_s
    return math.nan  # never settled within the band


def judge(
    record: RunRecord,
    frequency_hz: float,
    cycles: int = 20,
    *,
    n_steps: int = 2,
    settle_band: float = 0.02,
    tail_only: bool = False,
    frequency_field: str = "--frequency-hz",
    duration_field: str = "run",
    descriptors: RunDescriptors | None = None,
) -> Outcome:
    """Judge the last ``cycles`` whole cycles of a one-drill run.

    ``tail_only``: describe only the last ``cycles + 1.5`` cycles of samples (fast, for
    sweeps; no settling time). ``descriptors``: the run's own `describe` result at this
    frequency, where the caller has it already (not with ``tail_only``).
    """
    total_cycles = int((record.time_s[-1] - record.time_s[0]) * frequency_hz)
    use_n = max(1, min(cycles, total_cycles // 2)) if not tail_only else cycles
    rec = record
    if tail_only:
        samples_per_cycle = 1.0 / (frequency_hz * record.sample_period_s)
        keep = int(min(len(record.time_s), round((cycles + 1.5) * samples_per_cycle)))
        rec = _tail(record, keep)
    if descriptors is not None and not tail_only:
        d = descriptors
    else:
        d = describe(rec, frequency_hz, frequency_field=frequency_field, duration_field=duration_field)
    judged = d.cycles[-use_n:]
    a12 = _values(judged, "a12_true_rad")
    bias = _values(judged, "bias_true_rad")
    eb = _values(judged, "bias_error_true_rad")
    cmax = max(c.values["counts_max"] for c in judged)
    cmin = min(c.values["counts_min"] for c in judged)
    final = _mean(a12)
    symmetric = [bool(c.values["symmetric"]) for c in judged]
    return Outcome(
        cycles=len(judged),
        a_enc_counts=int(cmax - cmin),
        counts_max=int(cmax),
        counts_min=int(cmin),
        symmetric_fraction=float(np.mean(symmetric)),
        symmetric_2n=all(
            s and c.values["a_enc_counts"] == 2 * n_steps for s, c in zip(symmetric, judged, strict=True)
        ),
        a12_rad=final,
        bias_rad=_mean(bias),
        bias_min_rad=float(np.nanmin(bias)) if np.isfinite(bias).any() else math.nan,
        bias_max_rad=float(np.nanmax(bias)) if np.isfinite(bias).any() else math.nan,
        bias_error_rad=_mean(eb),
        bias_error_ripple_rad=float(np.nanmax(np.abs(eb - np.nanmean(eb))))
        if np.isfinite(eb).any()
        else math.nan,
        a12_reconstructed_rad=_mean(_values(judged, "a12_reconstructed_rad")),
        settling_time_s=math.nan if tail_only else _settling_time(d.cycles, final, settle_band),
        command_peak_V=float(np.max(np.abs(record.command_V))),
    )


def _tail(record: RunRecord, keep: int) -> RunRecord:
    from dataclasses import replace

    sl = slice(len(record.time_s) - keep, None)

    def cut(x: Any) -> Any:
        return None if x is None else x[sl]

    return replace(
        record,
        time_s=record.time_s[sl],
        command_V=record.command_V[sl],
        encoder_counts=record.encoder_counts[sl],
        angle_true_rad=cut(record.angle_true_rad),
        angle_ref_rad=cut(record.angle_ref_rad),
        reference_rad=cut(record.reference_rad),
    )

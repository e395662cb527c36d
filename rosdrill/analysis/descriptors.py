"""Descriptors of the motion, per oscillation cycle, on any run (Zhang & Gao, Sec. III).

Works on a run record from any source (this simulator, another, a bench) at any
sample rate above twice the oscillation frequency. The frequency comes from the
caller or is estimated (from the reference where the run has one, else from the
counts). Cycles run between rising zero crossings of the fundamental of the
reading, so each holds one top dwell and one bottom dwell, away from its ends.

Per cycle:
- counts_max, counts_min, a_enc_counts = max - min, n_steps = a_enc_counts / 2,
  symmetric (counts_max == -counts_min, the paper's "same number of steps in the
  positive and negative direction");
- w1_s, w2_s: half the dwell at the top and bottom readings, from edge timestamps
  where the run has them, else from sampled counts; w1_samples_s, w2_samples_s always
  from the samples (resolution one sample period);
- a12_reconstructed_rad (generalised eq. (4)) and bias_error_rad (E_b from the same
  dwell times), see `rosdrill.analysis.closed_forms`;
- where the true (or bench reference) angle is known: a12_true_rad = A1 + A2 and
  bias_true_rad = (A1 - A2)/2, eq. (2), the extremes refined by a parabola through
  the three samples around each;
- where the offset angle is known: ideal_bias_rad, epsilon_rad, in_prop1_interval,
  bias_error_true_rad, and c0_eq20_rad (eq. (20)) beside c0_measured_rad (the mean
  reading over the cycle: the exact integral of the reading between edge timestamps
  where the run has them; the sample mean, resolution delta / samples-per-cycle,
  otherwise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize_scalar

from rosdrill.analysis import closed_forms as analysis
from rosdrill.analysis.dwell import turnarounds
from rosdrill.io.errors import InputError
from rosdrill.io.record import EdgeEvents, RunRecord

__all__ = ["CycleDescriptors", "RunDescriptors", "describe", "estimate_frequency"]

PER_CYCLE_KEYS = (
    "a_enc_counts",
    "n_steps",
    "symmetric",
    "w1_s",
    "w2_s",
    "a12_reconstructed_rad",
    "bias_error_rad",
    "a12_true_rad",
    "bias_true_rad",
)


def _least_squares_peak(t: NDArray[np.float64], y: NDArray[np.float64], f_lo: float, f_hi: float) -> float:
    """Frequency maximising the energy explained by a sin, cos and constant fit.

    Unlike the periodogram peak this is unbiased for a pure sinusoid in a finite window.
    """
    tc = t - t.mean()

    def unexplained(f: float) -> float:
        w = 2 * math.pi * f
        basis = np.column_stack([np.sin(w * tc), np.cos(w * tc), np.ones_like(tc)])
        coef, *_ = np.linalg.lstsq(basis, y, rcond=None)
        r = y - basis @ coef
        return float(np.dot(r, r))

    res = minimize_scalar(unexplained, bounds=(f_lo, f_hi), method="bounded", options={"xatol": 1e-10 * f_hi})
    return float(res.x)


def estimate_frequency(time_s: NDArray[np.float64], signal: NDArray[np.float64]) -> float:
    """Frequency of the dominant oscillation: FFT peak, refined by a least-squares sinusoid fit."""
    n = len(signal)
    if n < 8:
        raise InputError("run", "at least 8 samples to estimate the frequency", n)
    dt = float(time_s[1] - time_s[0])
    y = signal - signal.mean()
    if not np.any(y):
        raise InputError("run", "an oscillating signal to estimate the frequency from (pass --frequency-hz)")
    spec = np.abs(np.fft.rfft(y * np.hanning(n)))
    freqs = np.fft.rfftfreq(n, dt)
    spec[0] = 0.0
    k = int(np.argmax(spec))
    df = freqs[1]
    return _least_squares_peak(time_s, y, max(freqs[k] - df, df / 2), freqs[k] + df)


def _refined_extreme(t: NDArray[np.float64], y: NDArray[np.float64], i: int, sign: float) -> float:
    """Extreme value through a parabola on samples i-1, i, i+1 (sign +1 max, -1 min)."""
    if i <= 0 or i >= len(y) - 1:
        return float(y[i])
    y0, y1, y2 = y[i - 1], y[i], y[i + 1]
    denom = y0 - 2 * y1 + y2
    if denom * sign >= 0:  # not a strict extreme of the parabola
        return float(y1)
    return float(y1 - (y2 - y0) ** 2 / (8 * denom))


def _longest_run(mask: NDArray[np.bool_]) -> int:
    if not mask.any():
        return 0
    padded = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(padded)
    starts, ends = np.nonzero(d == 1)[0], np.nonzero(d == -1)[0]
    return int(np.max(ends - starts))


@dataclass
class CycleDescriptors:
    index: int
    t_start_s: float
    t_end_s: float
    values: dict[str, Any] = field(default_factory=dict)


@dataclass
class RunDescriptors:
    frequency_hz: float
    frequency_source: str
    dwell_source: str
    resolution_rad: float
    cycles: list[CycleDescriptors]
    settled_from_cycle: int

    def mean(self) -> dict[str, Any]:
        """Means over the settled cycles (from `settled_from_cycle` on); NaN-free where possible."""
        use = self.cycles[self.settled_from_cycle :]
        out: dict[str, Any] = {"cycles": len(use)}
        if not use:
            return out
        keys = [k for k in use[0].values if k not in ("counts_max", "counts_min")]
        for key in keys:
            vals = [c.values[key] for c in use]
            if all(isinstance(v, bool) or v is None for v in vals):
                known = [v for v in vals if v is not None]
                out[key] = float(np.mean(known)) if known else None  # fraction true
            else:
                arr = np.array([np.nan if v is None else v for v in vals], dtype=float)
                out[key] = float(np.nanmean(arr)) if np.isfinite(arr).any() else None
        return out

    def as_dict(self) -> dict[str, Any]:
        return {
            "frequency_hz": self.frequency_hz,
            "frequency_source": self.frequency_source,
            "dwell_source": self.dwell_source,
            "resolution_rad": self.resolution_rad,
            "settled_from_cycle": self.settled_from_cycle,
            "mean": self.mean(),
            "cycles": [
                {"index": c.index, "t_start_s": c.t_start_s, "t_end_s": c.t_end_s, **c.values}
                for c in self.cycles
            ],
        }


def _dwells_from_edges(
    edges: EdgeEvents, t0: float, t1: float, c_max: int, c_min: int
) -> tuple[float, float]:
    """Half dwell times at the cycle's top and bottom counts: its turnarounds there
    (`rosdrill.analysis.dwell`; the longest, should the reading turn there twice)."""
    sel = (edges.time_s >= t0) & (edges.time_s < t1)
    turns = turnarounds(EdgeEvents(edges.time_s[sel], edges.counts_after[sel], edges.direction[sel]))
    top = turns.half_dwell_s[turns.top & (turns.level == c_max)]
    bottom = turns.half_dwell_s[~turns.top & (turns.level == c_min)]
    w1 = float(top.max()) if len(top) else math.nan
    w2 = float(bottom.max()) if len(bottom) else math.nan
    return w1, w2


def _mean_counts_from_edges(
    edges: EdgeEvents, t0: float, t1: float, t_sample: float, count_at_sample: int
) -> float:
    """Exact time-average of the piecewise-constant count over [t0, t1), from edge times.

    The count at t0 is the sampled count at t_sample (>= t0) undone by the edges in
    between.
    """
    before = (edges.time_s >= t0) & (edges.time_s < t_sample)
    count = count_at_sample - int(np.sum(edges.direction[before]))
    sel = (edges.time_s >= t0) & (edges.time_s < t1)
    area, t_prev = 0.0, t0
    for t_e, after in zip(edges.time_s[sel], edges.counts_after[sel], strict=True):
        area += count * (t_e - t_prev)
        count, t_prev = int(after), float(t_e)
    area += count * (t1 - t_prev)
    return area / (t1 - t0)


def _fft_peak_hz(time_s: NDArray[np.float64], signal: NDArray[np.float64]) -> tuple[float, float] | None:
    """The FFT peak of a signal and the bin width, or None where it does not oscillate."""
    y = signal - signal.mean()
    n = len(y)
    if n < 8 or not np.any(y):
        return None
    spec = np.abs(np.fft.rfft(y * np.hanning(n)))
    spec[0] = 0.0
    freqs = np.fft.rfftfreq(n, float(time_s[1] - time_s[0]))
    return float(freqs[int(np.argmax(spec))]), float(freqs[1])


def _check_given_frequency(record: RunRecord, freq: float, field: str) -> None:
    """Refuse a given frequency that is not the run's: the reconstruction would be meaningless.

    The run's own frequency is the FFT peak of the reference (else of the counts); the
    given one must lie within 5 % of it, or within two FFT bins for a short run.
    """
    signal = record.reference_rad if record.reference_rad is not None else record.encoder_counts
    peak = _fft_peak_hz(record.time_s, np.asarray(signal, dtype=np.float64))
    if peak is None:
        return
    f_run, df = peak
    if abs(freq - f_run) > max(0.05 * f_run, 2 * df):
        which = "reference" if record.reference_rad is not None else "encoder counts"
        raise InputError(
            field, f"the run's own frequency within 5 % (its {which} peak at about {f_run:.4g} Hz)", freq
        )


def _frequency(record: RunRecord, frequency_hz: float | None, field: str) -> tuple[float, str]:
    """The oscillation frequency: given, else estimated from the reference, else the counts."""
    t, dt = record.time_s, record.sample_period_s
    if frequency_hz is not None:
        if not (math.isfinite(frequency_hz) and frequency_hz > 0):
            raise InputError(field, "> 0", frequency_hz)
        freq, source = float(frequency_hz), "given"
        if freq * dt < 0.5:
            _check_given_frequency(record, freq, field)
    elif record.reference_rad is not None and np.ptp(record.reference_rad) > 0:
        freq, source = estimate_frequency(t, record.reference_rad), "reference"
    else:
        freq, source = estimate_frequency(t, record.encoder_counts.astype(np.float64)), "encoder"
    if freq * dt >= 0.5:
        raise InputError(field, f"below the Nyquist frequency {0.5 / dt:g} Hz of the run", freq)
    return freq, source


def _cycle_starts(t: NDArray[np.float64], counts: NDArray[np.int64], omega: float) -> NDArray[np.float64]:
    """Cycle k starts where omega t + phi = 2 pi k, phi the phase of the reading's fundamental."""
    y = counts - counts.mean()
    phi = math.atan2(float(np.dot(y, np.cos(omega * t))), float(np.dot(y, np.sin(omega * t))))
    k0 = math.ceil((omega * t[0] + phi) / (2 * math.pi))
    k1 = math.floor((omega * t[-1] + phi) / (2 * math.pi))
    return np.asarray((2 * math.pi * np.arange(k0, k1 + 1) - phi) / omega, dtype=np.float64)


def _reading_values(
    record: RunRecord, sl: slice, c_t0: float, c_t1: float, freq: float, edges: EdgeEvents | None
) -> dict[str, Any]:
    """What the reading alone says of one cycle: extremes, dwell times, eq. (4), E_b, c0."""
    t, dt, delta = record.time_s, record.sample_period_s, record.resolution_rad
    c = record.encoder_counts[sl]
    c_max, c_min = int(c.max()), int(c.min())
    if edges is not None:
        sel = (edges.time_s >= c_t0) & (edges.time_s < c_t1)
        if sel.any():
            c_max = max(c_max, int(edges.counts_after[sel].max()))
            c_min = min(c_min, int(edges.counts_after[sel].min()))
    m = c_max - c_min
    w1s = _longest_run(c == c_max) * dt / 2
    w2s = _longest_run(c == c_min) * dt / 2
    w1, w2 = _dwells_from_edges(edges, c_t0, c_t1, c_max, c_min) if edges is not None else (w1s, w2s)
    a12_rec = float(analysis.reconstruct_a12(w1, w2, freq, m, delta)) if m >= 2 else math.nan
    eb_rec = (
        float(analysis.reconstruct_bias_error(w1, w2, freq, a12_rec, c_max + c_min, delta))
        if m >= 2
        else math.nan
    )
    c0 = float(delta * c.mean())
    if edges is not None:
        c0 = delta * _mean_counts_from_edges(edges, c_t0, c_t1, float(t[sl.start]), int(c[0]))
    return {
        "counts_max": c_max,
        "counts_min": c_min,
        "a_enc_counts": m,
        "a_enc_rad": m * delta,
        "n_steps": m / 2,
        "symmetric": c_max == -c_min,
        "w1_s": w1,
        "w2_s": w2,
        "w1_samples_s": w1s,
        "w2_samples_s": w2s,
        "a12_reconstructed_rad": a12_rec,
        "bias_error_rad": eb_rec,
        "c0_measured_rad": c0,
    }


def _motion_values(record: RunRecord, sl: slice, v: dict[str, Any]) -> dict[str, Any]:
    """What the true (or bench) angle and the offset angle add: eq. (2), Prop. 1, eq. (20)."""
    out: dict[str, Any] = {}
    delta = record.resolution_rad
    true_angle = record.angle_true_rad if record.angle_true_rad is not None else record.angle_ref_rad
    if true_angle is not None:
        th, tt = true_angle[sl], record.time_s[sl]
        a1 = _refined_extreme(tt, th, int(np.argmax(th)), +1.0)
        a2 = -_refined_extreme(tt, th, int(np.argmin(th)), -1.0)
        out["a12_true_rad"] = a1 + a2
        out["bias_true_rad"] = (a1 - a2) / 2
    a = record.offset_angle_rad
    if a is None:
        return out
    ideal = float(analysis.ideal_bias(delta, a))
    out["ideal_bias_rad"] = ideal
    if true_angle is not None:
        eps = float(analysis.epsilon(out["a12_true_rad"], delta))
        out["epsilon_rad"] = eps
        out["bias_error_true_rad"] = out["bias_true_rad"] - ideal
        out["in_prop1_interval"] = bool(abs(out["bias_error_true_rad"]) < eps / 2)
        m = v["a_enc_counts"]
        if v["symmetric"] and m >= 2:
            out["c0_eq20_rad"] = float(
                analysis.c0_eq20(out["bias_error_true_rad"], out["a12_true_rad"], delta, n=m // 2)
            )
    return out


def describe(
    record: RunRecord,
    frequency_hz: float | None = None,
    *,
    use_edges: bool = True,
    frequency_field: str = "--frequency-hz",
    duration_field: str = "run",
) -> RunDescriptors:
    """Per-cycle descriptors of a run (see the module docstring).

    ``frequency_field``, ``duration_field``: the names a bad frequency or a run too short
    is reported under (the caller's: a flag, a config key).
    """
    t, dt = record.time_s, record.sample_period_s
    freq, source = _frequency(record, frequency_hz, frequency_field)
    samples_per_cycle = 1.0 / (freq * dt)
    if len(t) < 2 * samples_per_cycle:
        raise InputError(
            duration_field,
            f"at least two cycles at {freq:g} Hz ({int(2 * samples_per_cycle)} samples)",
            len(t),
        )
    starts = _cycle_starts(t, record.encoder_counts, 2 * math.pi * freq)
    edges = record.edges if (use_edges and record.edges is not None and len(record.edges)) else None
    cycles: list[CycleDescriptors] = []
    for idx, (c_t0, c_t1) in enumerate(zip(starts[:-1], starts[1:], strict=True)):
        i0 = int(math.ceil((c_t0 - t[0]) / dt - 1e-9))
        i1 = int(math.ceil((c_t1 - t[0]) / dt - 1e-9))
        if i1 - i0 < 2:
            continue
        v = _reading_values(record, slice(i0, i1), c_t0, c_t1, freq, edges)
        v.update(_motion_values(record, slice(i0, i1), v))
        for key, value in list(v.items()):
            if isinstance(value, float) and not math.isfinite(value):
                v[key] = None
        cycles.append(CycleDescriptors(idx, float(c_t0), float(c_t1), v))
    if not cycles:
        raise InputError(duration_field, "at least one whole cycle")
    # Settled: from the cycle after the last one whose (max, min) reading differs from the final one.
    sig = [(c.values["counts_max"], c.values["counts_min"]) for c in cycles]
    changed = [i for i, s in enumerate(sig) if s != sig[-1]]
    settled = changed[-1] + 1 if changed else 0
    return RunDescriptors(
        freq, source, "edges" if edges is not None else "samples", record.resolution_rad, cycles, settled
    )

"""The IDIM signal chain of a run: the data set, derivatives, the filtered columns.

Step 1 to 3 of the method (`rosdrill.identify.calibration`): the measured position
low-passed forwards and backwards, its derivatives, the held command aligned to the
sample instants, and every column passed through the same decimation filter.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from rosdrill.identify.effects import Effect, Gated, Signals
from rosdrill.identify.encoder_targets import (
    EdgeTargets,
    reconstruct,
    targets_from_counts,
    targets_from_edges,
)
from rosdrill.io.errors import InputError
from rosdrill.sim.encoder import check_record

F64 = NDArray[np.float64]

__all__ = ["Dataset", "Processed", "dither_marks", "load_dataset"]

#: rest detection (`Processed.rest_mask`); tuned on the tuning family only
EFFECT_CACHE_SIZE = 256
REST_SPEED_SHARE = 0.01
REST_NOISE_SIGMAS = 4.0
REST_SHARE = 0.05
REST_SPEED_CAP = 0.2
SIGN_MARGIN = 2.0
#: decimated samples (0.1 s at 2 kHz) a rule must leave in the regression to be used
MIN_KEPT = 200
#: Dither: where the friction velocity reverses more often than this per sample (over
#: windows of two decimation periods), a loop holding position on the encoder hunts
#: between counts (2-3 kHz on step-and-hold runs). Each reversal switches the friction
#: inside a sample interval at a time the sampled velocity does not resolve, so the
#: friction column is wrong there (`scripts/friction_impulses.py`: a clean step-and-hold
#: run's nominal fit has 14.4 % held-out error with the column, 0.36 % with the plant's
#: own friction). A 750 Hz line reverses 0.075 times per sample, the bench families'
#: fastest. `Processed.reliable_mask` marks the samples out of dither.
REVERSAL_RATE_MAX = 0.12
#: cut-off of the velocity that friction columns are functions of (share of the
#: sampling rate; None: the main cut-off). A loop closed on an encoder moves the drill
#: in jerks above the main cut-off; the friction follows the drill's velocity, not a
#: smoothed one. The linear columns are unchanged: the decimation filter removes
#: everything above its own band from them either way.
FRICTION_CUTOFF_FRACTION: float | None = 0.4


@dataclass
class Dataset:
    name: str
    time_s: F64
    command_V: F64
    position: F64
    torque_per_volt: float
    joint: str
    zoh: bool
    counts: NDArray[np.int64] | None = None
    counts_per_rev: int | None = None
    reference: F64 | None = None  # the set-point, where recorded (its lines are excitation)
    #: "central" (the published EMPS recipe) or "five-point": central differences applied
    #: twice scale q'' by (sin x / x)^2, x = omega dt: 0.8 % low at 500 Hz for a 20 kHz run,
    #: a frequency-dependent apparent inertia; the 5-point stencil is good to x^4 / 30.
    differentiator: str = "five-point"
    #: leave the samples at rest (stick) out of the regression: there the friction is
    #: whatever balances the applied torque, not F_c sign(q'). False for EMPS files,
    #: whose published recipe keeps every sample.
    exclude_rest: bool = True
    meta: dict[str, Any] = field(default_factory=dict)
    #: an encoder-only run (no reference sensor): its edge targets; ``position`` is
    #: then their reconstruction (`rosdrill.identify.encoder_targets`)
    targets: EdgeTargets | None = None

    @property
    def dt(self) -> float:
        return float((self.time_s[-1] - self.time_s[0]) / (len(self.time_s) - 1))


def load_dataset(path: str | Path) -> Dataset:
    """A rosdrill run file (with angle_ref_rad) or an EMPS .mat file."""
    path = Path(path)
    if path.suffix.lower() == ".mat":
        from scipy.io import loadmat

        if not path.is_file():
            raise InputError("RUN", "an existing file", str(path))
        try:
            d = loadmat(str(path))
        except Exception as exc:  # scipy raises several types on a bad file
            raise InputError("RUN", f"a readable MATLAB file ({exc})", str(path)) from None
        signals = {key: _mat_signal(path, d, key) for key in ("t", "qm", "vir", "gtau")}
        t = signals["t"]
        for key in ("qm", "vir"):
            if len(signals[key]) != len(t):
                raise InputError(f"{path.name}: {key}", f"as long as t ({len(t)} samples)", len(signals[key]))
        gtau = signals["gtau"]
        if len(gtau) != 1 or not gtau[0] > 0:
            raise InputError(f"{path.name}: gtau", "one drive gain > 0 (N/V)", gtau.tolist()[:3])
        qg = _mat_signal(path, d, "qg") if "qg" in d else None
        ds = Dataset(
            path.name,
            t,
            signals["vir"],
            signals["qm"],
            float(gtau[0]),
            "slide",
            zoh=False,
            reference=qg if qg is not None and len(qg) == len(t) else None,
            differentiator="central",
            exclude_rest=False,
            meta={"source": "EMPS .mat"},
        )
    else:
        from rosdrill.io.record import load_run

        rec = check_record(load_run(path), f"{path.stem}.json")
        targets = None
        position = rec.angle_ref_rad
        if position is None:  # encoder-only: the angle where the encoder knows it
            targets, position = encoder_position(rec, path.name)
        ds = Dataset(
            path.name,
            rec.time_s,
            rec.command_V,
            position,
            rec.torque_per_volt_Nm_per_V,
            str((rec.model or {}).get("joint", "hinge")),
            zoh=True,
            counts=rec.encoder_counts,
            counts_per_rev=rec.counts_per_rev,
            reference=rec.reference_rad,
            meta={
                "source": "rosdrill run",
                "description": rec.description,
                # the physics step a simulated run was made at (a bench's file has none)
                "simulated_step_s": (rec.model or {}).get("timestep_s"),
            },
            targets=targets,
        )
    _check_dataset(ds)
    return ds


#: a capture timer's resolution where the sidecar does not say (s)
DEFAULT_EDGE_RESOLUTION_S = 1e-6


def edge_resolution(rec: Any, name: str) -> float:
    """The capture timer's resolution the run declares (``metadata.edge_resolution_s``),
    else `DEFAULT_EDGE_RESOLUTION_S`."""
    value = (rec.metadata or {}).get("edge_resolution_s", DEFAULT_EDGE_RESOLUTION_S)
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not ok or not (math.isfinite(value) and 0 < value <= rec.sample_period_s):
        raise InputError(
            f"{name}: metadata.edge_resolution_s",
            f"a capture timer's resolution in (0, {rec.sample_period_s:.6g}] s",
            value,
        )
    return float(value)


def encoder_position(rec: Any, name: str) -> tuple[EdgeTargets, F64]:
    """An encoder-only run's edge targets (the capture timer's edges where the run has
    them, else the count changes) and their position reconstruction, with the offset
    angle at half a count (the edge fit estimates it)."""
    if rec.edges is not None and len(rec.edges):
        targets = targets_from_edges(rec.edges, edge_resolution(rec, f"{Path(name).stem}.json"))
    else:
        targets = targets_from_counts(rec.time_s, rec.encoder_counts)
    if len(targets) < 20:
        raise InputError(
            f"{name}: column encoder_counts",
            "an encoder-only run that moves: at least 20 count changes",
            len(targets),
        )
    delta = 2 * math.pi / rec.counts_per_rev
    return targets, reconstruct(targets, rec.time_s, delta, 0.5 * delta)


def _mat_signal(path: Path, d: dict[str, Any], key: str) -> F64:
    """One EMPS signal as a float vector: present, numeric, finite."""
    if key not in d:
        raise InputError(f"{path.name}: {key}", "present (EMPS signals t, qm, vir, gtau)")
    try:
        out = np.ravel(np.asarray(d[key], dtype=np.float64))
    except (TypeError, ValueError):
        raise InputError(f"{path.name}: {key}", "a numeric array") from None
    if not len(out) or not np.all(np.isfinite(out)):
        raise InputError(f"{path.name}: {key}", "a non-empty array of finite numbers")
    return out


def _check_dataset(ds: Dataset) -> None:
    for name, arr in (("time", ds.time_s), ("command", ds.command_V), ("position", ds.position)):
        if not np.all(np.isfinite(arr)):
            raise InputError(f"{ds.name}: {name}", "finite numbers (no NaN)")
    dt = np.diff(ds.time_s)
    # Uniform within 0.1 % of the period (the EMPS files store time in single precision).
    if len(dt) < 2 or not np.all(dt > 0) or np.max(np.abs(dt - dt.mean())) > 1e-3 * dt.mean():
        raise InputError(f"{ds.name}: time", "uniformly sampled and increasing")


def _five_point(x: F64, dt: float) -> F64:
    """First derivative, 5-point central stencil (np.gradient at the two ends)."""
    d = np.gradient(x, dt)
    d[2:-2] = (-x[4:] + 8 * x[3:-1] - 8 * x[1:-3] + x[:-4]) / (12 * dt)
    return d


def _five_point_second(x: F64, dt: float) -> F64:
    """Second derivative, 5-point central stencil."""
    d = np.gradient(np.gradient(x, dt), dt)
    d[2:-2] = (-x[4:] + 16 * x[3:-1] - 30 * x[2:-2] + 16 * x[1:-3] - x[:-4]) / (12 * dt * dt)
    return d


@lru_cache(maxsize=8)
def _decimation_sos(q: int) -> F64:
    """The anti-alias filter `scipy.signal.decimate` designs for ftype="iir"."""
    return np.asarray(signal.cheby1(8, 0.05, 0.8 / q, output="sos"), dtype=np.float64)


@lru_cache(maxsize=8)
def _decimation_filter(q: int) -> tuple[F64, F64, int]:
    """The decimation filter's sections, its steady-state initial conditions and the odd
    extension's length: what `scipy.signal.sosfiltfilt` derives on every call."""
    sos = _decimation_sos(q)
    ntaps = 2 * len(sos) + 1 - min(int((sos[:, 2] == 0).sum()), int((sos[:, 5] == 0).sum()))
    return sos, signal.sosfilt_zi(sos), 3 * ntaps


def zero_phase_decimation_filter(x: F64, q: int) -> F64:
    """`scipy.signal.sosfiltfilt(_decimation_sos(q), x)` (odd extension, default pad
    length), with the initial conditions computed once per factor instead of once per
    call: the same arithmetic in the same order (tests/test_calibrate_input.py checks it equal)."""
    sos, zi, edge = _decimation_filter(q)
    if len(x) <= edge:
        return np.asarray(signal.sosfiltfilt(sos, x), dtype=np.float64)
    ext = np.concatenate([2 * x[0] - x[edge:0:-1], x, 2 * x[-1] - x[-2 : -edge - 2 : -1]])
    y, _ = signal.sosfilt(sos, ext, zi=zi * ext[0])
    y, _ = signal.sosfilt(sos, y[::-1], zi=zi * y[-1])
    return np.asarray(y[::-1][edge:-edge], dtype=np.float64)


def dither_marks(velocity: F64, window: int) -> F64:
    """1 at the samples where the velocity reverses more than REVERSAL_RATE_MAX times per
    sample over ``window`` samples (a centred moving mean of the sign changes), else 0."""
    from scipy.ndimage import uniform_filter1d

    rev = np.zeros(len(velocity))
    rev[1:] = np.sign(velocity[1:]) * np.sign(velocity[:-1]) < 0
    return (uniform_filter1d(rev, window) > REVERSAL_RATE_MAX).astype(np.float64)


class Processed:
    """The IDIM signal chain of one data set (Butterworth, derivatives, decimation)."""

    def __init__(self, ds: Dataset, cutoff_fraction: float = 0.1, decimation: int = 10) -> None:
        self.ds = ds
        dt = ds.dt
        fs = 1.0 / dt
        self.decimation = decimation
        self.cutoff_hz = cutoff_fraction * fs
        self.trim = int(math.ceil(10.0 / self.cutoff_hz * fs / decimation))
        n_dec = len(ds.time_s) // decimation - 2 * self.trim
        if n_dec < 100:
            raise InputError(
                f"{ds.name}",
                "a run long enough to fit and hold out (at least "
                f"{(100 + 2 * self.trim) * decimation} samples)",
                len(ds.time_s),
            )
        b, a = signal.butter(4, self.cutoff_hz / (fs / 2))
        q = signal.filtfilt(b, a, ds.position)
        qd_nl = None
        self.q_nonlinear = q
        if ds.differentiator == "central":
            qd = np.gradient(q, dt)
            qdd = np.gradient(qd, dt)
        else:
            qd = _five_point(q, dt)
            qdd = _five_point_second(q, dt)
            if FRICTION_CUTOFF_FRACTION is not None and FRICTION_CUTOFF_FRACTION > cutoff_fraction:
                bf, af = signal.butter(4, FRICTION_CUTOFF_FRACTION * fs / (fs / 2))
                self.q_nonlinear = signal.filtfilt(bf, af, ds.position)
                qd_nl = _five_point(self.q_nonlinear, dt)
        self.sig = Signals(
            ds.time_s,
            q,
            qd,
            qdd,
            ds.command_V,
            dt,
            ds.torque_per_volt,
            ds.joint,
            float(np.ptp(q)),
            float(np.percentile(np.abs(qd), 90)) or 1e-9,
            interval_average=ds.differentiator != "central",
            encoder_resolution=None if ds.counts_per_rev is None else 2 * math.pi / ds.counts_per_rev,
            qd_nonlinear=qd_nl,
        )
        self._cache: dict[str, F64] = {}
        self._sigma_q: float | None = None
        self._unit: dict[str, float] | None = None
        self._effect_cache: OrderedDict[tuple[str, str, str, str | None], dict[str, F64]] = OrderedDict()
        self.exclusion_ = "not computed"

    def rest_speed(self) -> float:
        """Below this speed a sample may be at rest: the larger of REST_SPEED_SHARE of the
        run's typical speed and REST_NOISE_SIGMAS standard deviations of the velocity
        noise (the position noise through the filter and the differentiator), at most
        REST_SPEED_CAP of its top speed."""
        noise = REST_NOISE_SIGMAS * self.position_noise() * self._unit_noise()["velocity"]
        scale = self.sig.speed_scale
        # the cap refers to the top speed (99th percentile): a run at rest for more than
        # 90 % of the time has a "typical" speed that is noise
        top = float(np.percentile(np.abs(self.sig.qd), 99))
        return min(max(REST_SPEED_SHARE * scale, noise), REST_SPEED_CAP * top)

    def _nonlinear_cutoff_hz(self) -> float:
        if self.sig.qd_nonlinear is None or FRICTION_CUTOFF_FRACTION is None:
            return self.cutoff_hz
        return FRICTION_CUTOFF_FRACTION / self.ds.dt

    def _unit_noise(self) -> dict[str, float]:
        """What unit white position noise gives through this chain, measured on a seeded
        draw: the 2nd percentile of 20-sample window standard deviations of its part
        above the cut-off, that part's rms first difference per sample, and the standard
        deviation of the velocity estimate."""
        if self._unit is None:
            n = 40_000
            x = np.random.default_rng(0).standard_normal(n)
            b, a = signal.butter(4, self._nonlinear_cutoff_hz() / (0.5 / self.ds.dt))
            q = signal.filtfilt(b, a, x)
            hp = x - q
            w = 2 * self.decimation
            qd = (
                np.gradient(q, self.ds.dt)
                if self.ds.differentiator == "central"
                else _five_point(q, self.ds.dt)
            )
            self._unit = {
                "window_p2": float(np.percentile(hp[: n // w * w].reshape(-1, w).std(axis=1), 2)),
                "diff_rms": float(np.sqrt(np.mean(np.diff(hp) ** 2))),
                "velocity": float(np.std(qd[100:-100])),
            }
        return self._unit

    def position_noise(self) -> float:
        """Standard deviation of the measured position's white noise (estimate): what is
        left above the cut-off where the drill does not move, from the 2nd percentile of
        the standard deviations of 20-sample windows. A chattering loop puts real motion
        above the cut-off while it moves, not while it rests; a run that never rests
        overestimates it."""
        if self._sigma_q is None:
            r = self.ds.position - self.q_nonlinear
            w = 2 * self.decimation
            windows = r[: len(r) // w * w].reshape(-1, w)
            self._sigma_q = float(np.percentile(windows.std(axis=1), 2)) / self._unit_noise()["window_p2"]
        return self._sigma_q

    def fast_motion_speed(self) -> F64:
        """Local rms speed of the motion above the cut-off (full rate): what the filtered
        velocity does not see. A loop that chatters on the encoder moves the drill in
        jerks above the cut-off; where they are as fast as the filtered velocity, its
        sign, and so the friction column, is not the drill's. The noise's share of the
        first difference is taken out."""
        from scipy.ndimage import uniform_filter1d

        r = self.ds.position - self.q_nonlinear
        d2 = np.concatenate([[0.0], np.diff(r) / self.ds.dt]) ** 2
        local = uniform_filter1d(d2, 2 * self.decimation)
        noise2 = (self._unit_noise()["diff_rms"] * self.position_noise() / self.ds.dt) ** 2
        return np.sqrt(np.maximum(local - noise2, 0.0))

    def rest_mask(self) -> NDArray[np.bool_]:
        """Decimated samples that hold rest (stick): True where more than REST_SHARE of a
        sample's decimation filter comes from full-rate samples in a rest phase, a run of
        at least one decimation period below `rest_speed`. A turnaround of a moving
        sine crosses zero speed in a few samples and is not rest."""
        n_dec = len(self.dec(self.sig.t))
        if not self.ds.exclude_rest:
            self.exclusion_ = "none (the published recipe keeps every sample)"
            return np.zeros(n_dec, dtype=bool)
        speed = np.abs(self.sig.qd if self.sig.qd_nonlinear is None else self.sig.qd_nonlinear)
        slow = speed < self.rest_speed()
        edges = np.diff(np.concatenate([[0], slow.astype(np.int8), [0]]))
        starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
        rest = np.zeros(len(slow))
        for a, b in zip(starts, ends, strict=True):
            if b - a >= self.decimation:
                rest[a:b] = 1.0
        unsure = rest.copy()
        unsure[speed < SIGN_MARGIN * self.fast_motion_speed()] = 1.0
        # Strictest first; relaxed where it would leave fewer than MIN_KEPT samples (a
        # loop that chatters all the time): the level used is in `exclusion_`.
        levels = [("rest and unsure sign", unsure, REST_SHARE), ("rest and unsure sign", unsure, 0.5)]
        levels += [("rest only", rest, REST_SHARE), ("rest only", rest, 0.5)]
        for what, marks, share in levels:
            mask = np.abs(self.dec(marks)) > share if marks.any() else np.zeros(n_dec, dtype=bool)
            if int((~mask).sum()) >= MIN_KEPT:
                self.exclusion_ = f"{what} (a sample out where over {share:g} of it is)"
                return mask
        self.exclusion_ = "none: the run is at rest or unsure almost everywhere"
        return np.zeros(n_dec, dtype=bool)

    def reliable_mask(self) -> NDArray[np.bool_]:
        """Decimated samples out of dither: at most REST_SHARE of the sample's decimation
        filter comes from full-rate samples in dither (`dither_marks` of the friction
        velocity over two decimation periods), the rule `rest_mask` applies to rest."""
        v = self.sig.qd if self.sig.qd_nonlinear is None else self.sig.qd_nonlinear
        marks = dither_marks(v, 2 * self.decimation)
        if not marks.any():
            return np.ones(len(self.dec(self.sig.t)), dtype=bool)
        return np.abs(self.dec(marks)) <= REST_SHARE

    def dec(self, x: F64) -> F64:
        """Decimated and trimmed: `scipy.signal.decimate` (order-8 Chebyshev I, zero
        phase), with the filter designed once per decimation factor instead of once per
        call (half the cost of a column, measured), and its initial conditions once too."""
        y = zero_phase_decimation_filter(x, self.decimation)[:: self.decimation]
        return y[self.trim : len(y) - self.trim]

    def column(self, key: str, values: F64, cache: bool) -> F64:
        if cache and key in self._cache:
            return self._cache[key]
        out = self.dec(values)
        if cache:
            self._cache[key] = out
        return out

    def effect_columns(self, e: Effect, v: float | None) -> dict[str, F64]:
        """An effect's decimated columns at nonlinear value v, from a bounded cache (a
        search holds every other effect's value fixed, so their columns repeat)."""
        key = (type(e).__name__, e.name, getattr(e, "suffix", ""), None if v is None else f"{v:.12g}")
        hit = self._effect_cache.get(key)
        if hit is not None:
            self._effect_cache.move_to_end(key)
            return hit
        out = {k: self.dec(values) for k, values in e.columns(self.sig, v).items()}
        self._effect_cache[key] = out
        if len(self._effect_cache) > EFFECT_CACHE_SIZE:
            self._effect_cache.popitem(last=False)
        return out

    def torque(self, inputs: list[tuple[Effect, float]]) -> F64:
        """Effective torque samples for the given input effects, in their chain order.

        A held command is aligned to the sample instants (the mean of the two holds
        around each) at position 1 of the chain, unless an effect there replaces the
        alignment with its own exact response to the held command (a lag). A lag in a
        window of the run (`Gated`) replaces it inside the window only: outside, the
        command is aligned as without it. (Until 2026-12-23 it was the held command
        there, half a sample off: on `heldout22`'s chirp `motor_inductance-2`, a lag in
        0.17-1.04 s, the lag fitted in its true window left 2.95 % held out against the
        nominal model's 1.38 %.)
        """
        sig = self.sig
        x = sig.u
        aligned = False
        for e, v in sorted(inputs, key=lambda ev: ev[0].regression_order):
            if not aligned and e.regression_order >= 1:
                aligned = True
                if e.replaces_hold_alignment:
                    response = e.apply_input(x, sig, v)
                    if isinstance(e, Gated):
                        response = np.where(e.window(sig.t) > 0, response, self._aligned(x))
                    x = response
                    continue
                x = self._aligned(x)
            x = e.apply_input(x, sig, v)
        if not aligned:
            x = self._aligned(x)
        key = "torque:" + ",".join(f"{e.name}={v:.6g}" for e, v in sorted(inputs, key=lambda ev: ev[0].name))
        return self.column(key, sig.torque_per_volt * x, cache=not inputs)

    def _aligned(self, u: F64) -> F64:
        """A held command at the sample instants: the mean of the holds around each."""
        if not self.ds.zoh:
            return u
        return 0.5 * (np.concatenate([[u[0]], u[:-1]]) + u)

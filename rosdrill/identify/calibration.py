"""Calibration against measured data: fit, residual, trace, add, report.

Method: the inverse dynamic model identified by least squares (IDIM-LS), the EMPS
benchmark's published recipe (Janot, Gautier, Brunot 2019):

1. the measured position (bench reference angle, or the EMPS motor position) is
   low-passed by a 4th-order Butterworth run forwards and backwards (cut-off 0.1 fs);
   velocity and acceleration by central differences;
2. the torque side is torque_per_volt x command. A held command (the rosdrill run
   format says so) is aligned to the sample instants by averaging the two holds
   around each instant (half a sample of timing); the published EMPS recipe does not
   align, and neither does this code for EMPS files;
3. every regressor column and the torque pass through the same decimation filter
   (Chebyshev, zero-phase, decimation by 10: parallel filtering); 10/cut-off seconds
   at each end (the filters' transients) are dropped;
4. ordinary least squares; nonlinear parameters (a Stribeck velocity, a delay, a
   lag, a clip level, a cogging period, a disturbance frequency) by a bounded 1-D
   search around the linear solve.

Metric: relative error of the filtered torque, 100 ||y - y_hat|| / ||y|| (percent),
always on data not used for fitting: ``--validate OTHER``, else the last 30 % of the
run. Selection: starting from the nominal set, each candidate of the library is fitted
in turn; the best is added if it lowers the held-out error by at least 3 % of its
value and lowers the BIC on the estimation data; repeat until none does.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import signal
from scipy.optimize import minimize_scalar
from scipy.stats import chi2

from rosdrill.identify.effects import (
    EFFECTS,
    NOMINAL,
    Effect,
    Signals,
    describe_units,
    library,
)
from rosdrill.io.errors import InputError
from rosdrill.sim.encoder import Encoder

F64 = NDArray[np.float64]

__all__ = ["Dataset", "calibrate", "load_dataset"]

MIN_RELATIVE_DROP = 0.03
#: Practical significance, percentage points of the relative torque error: an effect
#: whose torque is below ~0.1 % of the drive torque is not added (it also keeps the
#: small structure of a clean simulated run, from friction switching between samples,
#: out of the model).
MIN_ABSOLUTE_DROP = 0.1
PARSIMONY_SHARE = 0.5
MAX_STEPS = 6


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
    meta: dict[str, Any] = field(default_factory=dict)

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
        for key in ("t", "qm", "vir", "gtau"):
            if key not in d:
                raise InputError(f"{path.name}: {key}", "present (EMPS signals t, qm, vir, gtau)")
        t = np.ravel(d["t"]).astype(float)
        ds = Dataset(
            path.name,
            t,
            np.ravel(d["vir"]).astype(float),
            np.ravel(d["qm"]).astype(float),
            float(np.ravel(d["gtau"])[0]),
            "slide",
            zoh=False,
            reference=np.ravel(d["qg"]).astype(float) if "qg" in d else None,
            differentiator="central",
            meta={"source": "EMPS .mat"},
        )
    else:
        from rosdrill.io.record import load_run

        rec = load_run(path)
        if rec.angle_ref_rad is None:
            raise InputError(
                f"{path.name}: column angle_ref_rad",
                "present: calibration needs the bench reference angle (encoder-only runs are not supported yet)",
            )
        ds = Dataset(
            path.name,
            rec.time_s,
            rec.command_V,
            rec.angle_ref_rad,
            rec.torque_per_volt_Nm_per_V,
            str((rec.model or {}).get("joint", "hinge")),
            zoh=True,
            counts=rec.encoder_counts,
            counts_per_rev=rec.counts_per_rev,
            reference=rec.reference_rad,
            meta={"source": "rosdrill run", "description": rec.description},
        )
    _check_dataset(ds)
    return ds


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
                f"a run long enough to fit and hold out (at least {(100 + 2 * self.trim) * decimation} samples)",
                len(ds.time_s),
            )
        b, a = signal.butter(4, self.cutoff_hz / (fs / 2))
        q = signal.filtfilt(b, a, ds.position)
        if ds.differentiator == "central":
            qd = np.gradient(q, dt)
            qdd = np.gradient(qd, dt)
        else:
            qd = _five_point(q, dt)
            qdd = _five_point_second(q, dt)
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
        )
        self._cache: dict[str, F64] = {}

    def dec(self, x: F64) -> F64:
        y = signal.decimate(x, self.decimation, ftype="iir", zero_phase=True)
        return y[self.trim : len(y) - self.trim]

    def column(self, key: str, values: F64, cache: bool) -> F64:
        if cache and key in self._cache:
            return self._cache[key]
        out = self.dec(values)
        if cache:
            self._cache[key] = out
        return out

    def torque(self, inputs: list[tuple[Effect, float]]) -> F64:
        """Effective torque samples for the given input effects (saturation, lag, delay)."""
        sig = self.sig
        u = sig.u
        names = {e.name: (e, v) for e, v in inputs}
        if "command_saturation" in names:
            e, v = names["command_saturation"]
            u = e.apply_input(u, sig, v)
        if "motor_inductance" in names:
            e, v = names["motor_inductance"]
            x = e.apply_input(u, sig, v)  # exact lag response at the sample instants
        elif self.ds.zoh:
            x = 0.5 * (np.concatenate([[u[0]], u[:-1]]) + u)  # the hold around each instant
        else:
            x = u
        if "input_delay" in names:
            e, v = names["input_delay"]
            x = e.apply_input(x, sig, v)
        key = "torque:" + ",".join(f"{k}={names[k][1]:.6g}" for k in sorted(names))
        return self.column(key, sig.torque_per_volt * x, cache=not names)


@dataclass
class Fit:
    effects: list[str]
    nonlinear: dict[str, float]
    coef: dict[str, float]
    coef_std: dict[str, float]
    error_est: float
    error_held: float
    bic: float
    residual_est: F64
    residual_held: F64
    y_held: F64
    rank_deficient: bool


def _design(p: Processed, effects: list[Effect], nl: dict[str, float]) -> tuple[list[str], F64, F64]:
    cols: dict[str, F64] = {}
    inputs = []
    for e in effects:
        if e.kind == "input":
            inputs.append((e, nl[e.name]))
            continue
        if e.kind != "torque":
            continue
        v = nl.get(e.name)
        for key, values in e.columns(p.sig, v).items():
            if key not in cols:
                cache_key = key if e.nonlinear is None else f"{key}@{v:.9g}"
                cols[key] = p.column(cache_key, values, cache=e.nonlinear is None)
    names = list(cols)
    x = np.column_stack([cols[k] for k in names]) if names else np.zeros((len(p.dec(p.sig.t)), 0))
    return names, x, p.torque(inputs)


def _relerr(y: F64, r: F64) -> float:
    return float(100.0 * np.linalg.norm(r) / np.linalg.norm(y))


class Problem:
    """Estimation and held-out parts, each a `Processed` and a sample selection."""

    def __init__(self, est: Processed, held: Processed, est_sel: slice, held_sel: slice) -> None:
        self.est, self.held, self.est_sel, self.held_sel = est, held, est_sel, held_sel
        self.excitation_lines = _lines(est.ds)

    def solve(self, effects: list[Effect], nl: dict[str, float]) -> Fit:
        names, x, y = _design(self.est, effects, nl)
        x, y = x[self.est_sel], y[self.est_sel]
        coef, _, rank, _ = np.linalg.lstsq(x, y, rcond=None)
        r = y - x @ coef
        n, k = x.shape
        sigma2 = float(r @ r) / max(n - k, 1)
        try:
            cov = sigma2 * np.linalg.inv(x.T @ x)
            std = np.sqrt(np.maximum(np.diag(cov), 0.0))
        except np.linalg.LinAlgError:
            std = np.full(k, np.nan)
        names_h, xh, yh = _design(self.held, effects, nl)
        xh, yh = xh[self.held_sel], yh[self.held_sel]
        rh = yh - xh @ coef
        n_params = k + len(nl)
        bic = n * math.log(max(float(r @ r), 1e-300) / n) + n_params * math.log(n)
        return Fit(
            effects=[e.name for e in effects],
            nonlinear=dict(nl),
            coef=dict(zip(names, coef.tolist(), strict=True)),
            coef_std=dict(zip(names, std.tolist(), strict=True)),
            error_est=_relerr(y, r),
            error_held=_relerr(yh, rh),
            bic=bic,
            residual_est=r,
            residual_held=rh,
            y_held=yh,
            rank_deficient=bool(rank < k),
        )

    def fit(
        self, effects: list[Effect], start: dict[str, float] | None = None, only: str | None = None
    ) -> Fit:
        """Linear LS inside a coordinate search over the nonlinear parameters.

        ``only``: search that effect's parameter alone, the others held at ``start``
        (how a candidate is scored); otherwise every nonlinear parameter is searched
        (how an accepted model is refitted).
        """
        nl = dict(start or {})
        searchable = [e for e in effects if e.nonlinear is not None and e.kind != "encoder"]
        for e in searchable:
            if e.name not in nl:
                lo, hi, _ = e.bounds(self.est.sig)
                nl[e.name] = lo if e.name != "command_saturation" else hi
        if only is not None:
            searchable = [e for e in searchable if e.name == only]
        for _ in range(2 if len(searchable) > 1 else 1):
            for e in searchable:
                nl[e.name] = self._search(effects, nl, e)
        return self.solve(effects, nl)

    def _search(self, effects: list[Effect], nl: dict[str, float], e: Effect) -> float:
        lo, hi, log = e.bounds(self.est.sig)
        if e.name == "periodic_disturbance":
            base = self.solve(
                [x for x in effects if x.name != e.name], {k: v for k, v in nl.items() if k != e.name}
            )
            f0 = _spectral_peak(
                base.residual_est,
                self.est.sig.dt * self.est.decimation,
                lo,
                hi,
                exclude=self.excitation_lines,
            )
            bin_hz = 1.0 / (len(base.residual_est) * self.est.sig.dt * self.est.decimation)
            lo, hi, log = f0 - 1.5 * bin_hz, f0 + 1.5 * bin_hz, False

        def cost(v: float) -> float:
            trial = dict(nl)
            trial[e.name] = math.exp(v) if log else v
            names, x, y = _design(self.est, effects, trial)
            x, y = x[self.est_sel], y[self.est_sel]
            coef, *_ = np.linalg.lstsq(x, y, rcond=None)
            r = y - x @ coef
            return float(r @ r)

        a, b = (math.log(lo), math.log(hi)) if log else (lo, hi)
        grid = np.linspace(a, b, 13)
        costs = [cost(g) for g in grid]
        i = int(np.argmin(costs))
        lo_g, hi_g = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
        res = minimize_scalar(cost, bounds=(lo_g, hi_g), method="bounded", options={"xatol": (b - a) * 1e-4})
        best = float(res.x) if res.fun <= costs[i] else float(grid[i])
        return math.exp(best) if log else best


def _spectral_peak(r: F64, dt: float, f_lo: float, f_hi: float, exclude: list[float] | None = None) -> float:
    """Frequency of the residual's strongest line in [f_lo, f_hi], away from ``exclude``.

    A "disturbance" exactly on an excitation line cannot be told from a dynamics error
    at that frequency, so the reference's own lines are excluded (within 2 %).
    """
    n = len(r)
    spec = np.abs(np.fft.rfft((r - r.mean()) * np.hanning(n))) ** 2
    freqs = np.fft.rfftfreq(n, dt)
    band = (freqs >= f_lo) & (freqs <= f_hi)
    for f in exclude or []:
        band &= np.abs(freqs - f) > 0.02 * f + 2 * freqs[1]
    if not band.any():
        return float(0.5 * (f_lo + f_hi))
    return float(freqs[band][np.argmax(spec[band])])


def _lines(ds: Dataset) -> list[float]:
    """The reference's spectral lines (power above 1e-4 of its peak), Hz."""
    if ds.reference is None or np.ptp(ds.reference) == 0:
        return []
    x = ds.reference - ds.reference.mean()
    spec = np.abs(np.fft.rfft(x * np.hanning(len(x)))) ** 2
    freqs = np.fft.rfftfreq(len(x), ds.dt)
    peaks, _ = signal.find_peaks(spec, height=1e-4 * spec.max())
    return [float(freqs[i]) for i in peaks if freqs[i] > 0]


# -- residual tests ------------------------------------------------------------------
def ljung_box(r: F64, lags: int = 20) -> float:
    """p-value of the Ljung-Box test that r is white."""
    r = r - r.mean()
    n = len(r)
    denom = float(r @ r)
    q = 0.0
    for k in range(1, lags + 1):
        rho = float(r[k:] @ r[:-k]) / denom
        q += rho * rho / (n - k)
    q *= n * (n + 2)
    return float(chi2.sf(q, lags))


def _ar_whiten(r_fit: F64, r_apply: F64, order: int = 8) -> F64:
    """Prewhiten r_apply with an AR(order) model fitted (least squares) on r_fit."""
    x = np.column_stack([r_fit[order - k - 1 : len(r_fit) - k - 1] for k in range(order)])
    a, *_ = np.linalg.lstsq(x, r_fit[order:], rcond=None)
    xa = np.column_stack([r_apply[order - k - 1 : len(r_apply) - k - 1] for k in range(order)])
    return r_apply[order:] - xa @ a


def _structure_features(p: Processed) -> F64:
    """State and input features a missing effect would be a function of (decimated)."""
    s = p.sig
    feats = [s.q, s.qd, s.qdd, np.sign(s.qd), np.abs(s.qd), s.qd * np.abs(s.qd), s.q**2, s.u]
    step = p.decimation
    for lag in (1, 2, 4, 8):
        feats.append(np.concatenate([np.full(lag * step, s.u[0]), s.u[: -lag * step]]))
        feats.append(np.concatenate([np.full(lag * step, s.qdd[0]), s.qdd[: -lag * step]]))
    cols = [p.column(f"feat{i}", f, cache=True) for i, f in enumerate(feats)]
    x = np.column_stack(cols)
    return (x - x.mean(axis=0)) / (x.std(axis=0) + 1e-300)


def structure_test(prob: Problem, fit: Fit) -> dict[str, Any]:
    """Is the held-out residual white, and is it predictable from state and input?"""
    white_p = ljung_box(_ar_whiten(fit.residual_est, fit.residual_held))
    fe = _structure_features(prob.est)[prob.est_sel]
    fh = _structure_features(prob.held)[prob.held_sel]
    coef, *_ = np.linalg.lstsq(fe, fit.residual_est - fit.residual_est.mean(), rcond=None)
    rh = fit.residual_held - fit.residual_held.mean()
    pred = fh @ coef
    r2 = 1.0 - float(((rh - pred) ** 2).sum()) / float((rh**2).sum())
    # Where: the frequency band with most excess residual power, and the speed range
    # with the largest mean residual relative to its standard error.
    dt = prob.held.sig.dt * prob.held.decimation
    n = len(rh)
    spec = np.abs(np.fft.rfft(rh * np.hanning(n))) ** 2
    freqs = np.fft.rfftfreq(n, dt)
    edges = np.geomspace(max(freqs[1], 1e-3), freqs[-1], 9)
    band_power = [
        float(spec[(freqs >= a) & (freqs < b)].mean()) if np.any((freqs >= a) & (freqs < b)) else 0.0
        for a, b in zip(edges[:-1], edges[1:], strict=True)
    ]
    ib = int(np.argmax(band_power))
    qd = prob.held.column("qd_plain", prob.held.sig.qd, cache=True)[prob.held_sel]
    qbins = np.quantile(qd, np.linspace(0, 1, 9))
    worst, worst_range = 0.0, (0.0, 0.0)
    for a, b in zip(qbins[:-1], qbins[1:], strict=True):
        m = (qd >= a) & (qd <= b)
        if m.sum() > 10:
            z = abs(float(rh[m].mean())) / (float(rh[m].std()) / math.sqrt(m.sum()) + 1e-300)
            if z > worst:
                worst, worst_range = z, (float(a), float(b))
    return {
        "ljung_box_p_prewhitened": white_p,
        "predictable_r2": r2,
        "band_hz": [float(edges[ib]), float(edges[ib + 1])],
        "band_share": band_power[ib] / (sum(band_power) + 1e-300),
        "velocity_range": list(worst_range),
        "velocity_z": worst,
    }


# -- encoder sub-model ----------------------------------------------------------------
def _transition_midpoints(theta: F64, counts: NDArray[np.int64], delta: float) -> tuple[F64, F64]:
    """a estimates from upward and downward count changes: k delta - (theta_i + theta_i+1)/2."""
    dc = np.diff(counts)
    mid = 0.5 * (theta[1:] + theta[:-1])
    up = np.nonzero(dc == 1)[0]
    down = np.nonzero(dc == -1)[0]
    # Upward into count k: edge at k delta - a (+ h/2); downward from k: edge at k delta - a (- h/2).
    a_up = counts[up + 1] * delta - mid[up]
    a_down = counts[down] * delta - mid[down]
    return a_up, a_down


def _mismatch(theta: F64, counts: NDArray[np.int64], a: float, h: float, delta: float) -> float:
    a_open = min(max(a % delta, 1e-300), delta * (1 - 1e-15))  # the encoder takes a in (0, delta)
    model = Encoder(round(2 * math.pi / delta), a_open, h).count_sequence(theta)
    shift = int(np.round(np.median(counts - model)))
    return float(np.mean(counts != model + shift))


def fit_encoder(ds: Dataset, est: slice, held: slice, hysteresis: bool) -> dict[str, Any] | None:
    """Offset angle (and hysteresis) from counts against the reference angle.

    Each count change puts the edge between the two reference-angle samples around it;
    averaged over thousands of changes the midpoints give the edge angles: a from
    their mean, and the hysteresis h from the gap between upward and downward edges
    (the reference angle's noise and the sample spacing average out).
    """
    if ds.counts is None or ds.counts_per_rev is None:
        return None
    delta = 2 * math.pi / ds.counts_per_rev
    th, c = ds.position[est], ds.counts[est]
    a_up, a_down = _transition_midpoints(th, c, delta)
    if len(a_up) < 5 or len(a_down) < 5:
        return None
    wrap = lambda x: float(np.angle(np.mean(np.exp(2j * np.pi * x / delta))) / (2 * np.pi) * delta % delta)  # noqa: E731
    a0 = wrap(np.concatenate([a_up, a_down]))
    out: dict[str, Any] = {
        "offset_angle_rad": a0,
        "hysteresis_rad": 0.0,
        "mismatch_est": _mismatch(th, c, a0, 0.0, delta),
        "mismatch_held": _mismatch(ds.position[held], ds.counts[held], a0, 0.0, delta),
    }
    if hysteresis:
        au, ad = wrap(a_up), wrap(a_down)
        gap = ((ad - au + delta / 2) % delta) - delta / 2  # a_down - a_up = h
        h = max(float(gap), 0.0)
        a_h = wrap(np.array([au + h / 2]))
        out.update(
            {
                "hyst_offset_angle_rad": a_h,
                "hysteresis_rad": h,
                "hyst_mismatch_est": _mismatch(th, c, a_h, h, delta),
                "hyst_mismatch_held": _mismatch(ds.position[held], ds.counts[held], a_h, h, delta),
            }
        )
    return out


# -- the loop -------------------------------------------------------------------------
def _params(fit: Fit, units: dict[str, str]) -> dict[str, float]:
    out: dict[str, float] = {}
    for name in fit.effects:
        out.update(EFFECTS[name]().parameters(fit.coef, fit.nonlinear.get(name), units))
    return out


def _params_std(fit: Fit, units: dict[str, str]) -> dict[str, float]:
    std: dict[str, float] = {}
    for name in fit.effects:
        e = EFFECTS[name]()
        base = e.parameters(fit.coef, fit.nonlinear.get(name), units)
        for key in base:
            # Linear parameters map one-to-one onto a column for the main effects.
            col = {
                "inertia": "qdd",
                "viscous_damping": "qd",
                "coulomb_friction": "sign_qd",
                "torque_bias": "const",
            }.get(name)
            if col and len(base) == 1:
                std[key] = fit.coef_std.get(col, math.nan)
    return std


def calibrate(
    run: str | Path,
    validate: str | Path | None = None,
    nominal: list[str] | None = None,
    candidates: list[str] | None = None,
    holdout_fraction: float = 0.3,
) -> dict[str, Any]:
    """The whole loop; returns the report as a dict (see `write_report`)."""
    ds = load_dataset(run)
    nominal = list(nominal or NOMINAL)
    for name in nominal + list(candidates or []):
        if name not in EFFECTS or EFFECTS[name].kind == "encoder" and name in nominal:
            raise InputError("--nominal", f"effect names from: {', '.join(EFFECTS)}", name)
    est = Processed(ds)
    n_est = len(est.dec(est.sig.t))
    if validate is not None:
        vds = load_dataset(validate)
        if vds.joint != ds.joint or abs(vds.torque_per_volt - ds.torque_per_volt) > 1e-9 * abs(
            ds.torque_per_volt
        ):
            raise InputError(
                "--validate", "a run of the same machine (same joint type and torque per volt)", str(validate)
            )
        held = Processed(vds)
        prob = Problem(est, held, slice(0, n_est), slice(0, len(held.dec(held.sig.t))))
        holdout_desc = f"the validation run {vds.name}"
        raw_est, raw_held = slice(0, len(ds.time_s)), slice(0, len(vds.time_s))
    else:
        cut = int(round((1 - holdout_fraction) * n_est))
        if n_est - cut < 50 or cut < 50:
            raise InputError(
                f"{ds.name}", "a run long enough to hold out 30 % (at least 50 decimated samples each side)"
            )
        prob = Problem(est, est, slice(0, cut), slice(cut, n_est))
        holdout_desc = f"the last {100 * holdout_fraction:.0f} % of {ds.name}"
        raw_cut = (cut + est.trim) * est.decimation
        raw_est, raw_held = slice(0, raw_cut), slice(raw_cut, len(ds.time_s))
    units = describe_units(ds.joint)
    lib = library()
    pool = [n for n in (candidates or list(EFFECTS)) if n not in nominal and lib[n].kind != "encoder"]
    current = [lib[n] for n in nominal]
    fit = prob.fit(current)
    first = fit
    steps: list[dict[str, Any]] = []
    cand_scores: dict[str, list[float | None]] = {n: [] for n in pool}
    cand_est: dict[str, list[float | None]] = {n: [] for n in pool}
    lookalikes: list[str] = []
    history = [fit]
    for _ in range(MAX_STEPS):
        remaining = [
            n for n in pool if n not in fit.effects and all(r in fit.effects for r in lib[n].requires)
        ]
        if not remaining:
            break
        trials = {}
        for n in remaining:
            trials[n] = prob.fit(current + [lib[n]], start=fit.nonlinear, only=n)
        for n in pool:
            cand_scores[n].append(trials[n].error_held if n in trials else None)
            cand_est[n].append(trials[n].error_est if n in trials else None)
        best = min(trials, key=lambda n: trials[n].error_held)
        # Parsimony: of the candidates reaching half the best improvement, those with the
        # fewest parameters come first (Coulomb friction before a Stribeck curve that
        # mimics it; a torque bias before an asymmetric friction whose direction term
        # contains one); then the rest by held-out error. The first that passes both
        # tests is added.
        gain = fit.error_held - trials[best].error_held
        near = sorted(
            (n for n in trials if fit.error_held - trials[n].error_held >= PARSIMONY_SHARE * gain),
            key=lambda n: (lib[n].n_params, trials[n].error_held),
        )
        order = near + sorted((n for n in trials if n not in near), key=lambda n: trials[n].error_held)

        accepted = [
            n
            for n in order
            if (fit.error_held - trials[n].error_held) / fit.error_held >= MIN_RELATIVE_DROP
            and fit.error_held - trials[n].error_held >= MIN_ABSOLUTE_DROP
            and trials[n].bic < fit.bic
        ]
        if not accepted:
            break
        best = accepted[0]
        bt = trials[best]
        drop = (fit.error_held - bt.error_held) / fit.error_held
        gain_b = fit.error_held - bt.error_held
        close = [n for n in trials if n != best and (fit.error_held - trials[n].error_held) > 0.8 * gain_b]
        if close:
            lookalikes.append(
                f"{best} and {', '.join(close)} explain the residual about as well at step {len(steps) + 1} "
                f"(held-out {bt.error_held:.3f} % vs "
                + ", ".join(f"{trials[n].error_held:.3f} %" for n in close)
                + "): the data cannot tell them apart well"
            )
        if bt.rank_deficient:
            lookalikes.append(
                f"{best}: its columns are collinear with the model's on this data (rank-deficient fit)"
            )
        current.append(lib[best])
        fit = prob.fit(current, start=bt.nonlinear) if len(bt.nonlinear) > 1 else bt
        history.append(fit)
        steps.append(
            {
                "effect": best,
                "action": "added",
                "model": _params(fit, units),
                "parameters": EFFECTS[best]().parameters(fit.coef, fit.nonlinear.get(best), units),
                "held_out_error": fit.error_held,
                "estimation_error": fit.error_est,
                "relative_drop": drop,
                "bic": fit.bic,
            }
        )
    # Backward pass: an effect added early whose work a later one took over (a torque bias
    # before an asymmetric friction) is removed if the held-out error does not rise by the
    # acceptance margins without it.
    removed: list[str] = []
    changed = True
    while changed:
        changed = False
        for name in [e.name for e in current if e.name not in nominal]:
            trial_effects = [e for e in current if e.name != name]
            if any(r == name for e in trial_effects for r in e.requires):
                continue
            trial = prob.fit(trial_effects, start={k: v for k, v in fit.nonlinear.items() if k != name})
            rise = trial.error_held - fit.error_held
            if rise < MIN_ABSOLUTE_DROP or rise / trial.error_held < MIN_RELATIVE_DROP:
                current = trial_effects
                fit = trial
                history.append(fit)
                removed.append(name)
                steps.append(
                    {
                        "effect": name,
                        "action": "removed",
                        "parameters": {},
                        "held_out_error": fit.error_held,
                        "estimation_error": fit.error_est,
                        "relative_drop": -rise / trial.error_held,
                        "bic": fit.bic,
                    }
                )
                lookalikes.append(
                    f"{name} was removed again: the later effects explain what it did "
                    f"(held-out {trial.error_held:.3f} % without it)"
                )
                changed = True
                break
    # Encoder sub-model: offset angle, and hysteresis if it clearly helps.
    enc = fit_encoder(ds, raw_est, raw_est, hysteresis=True) if ds.counts is not None else None
    enc_before = enc_after = None
    hyst_added = False
    if enc is not None:
        if validate is None:
            enc = fit_encoder(ds, raw_est, raw_held, hysteresis=True)
        assert enc is not None
        enc_before = enc["mismatch_held"]
        enc_after = enc_before
        if (
            enc.get("hyst_mismatch_held", 1.0) < 0.5 * enc_before
            and enc_before - enc["hyst_mismatch_held"] > 0.002
        ):
            hyst_added = True
            enc_after = enc["hyst_mismatch_held"]
            steps.append(
                {
                    "effect": "encoder_hysteresis",
                    "action": "added",
                    "parameters": {
                        "hysteresis_rad": enc["hysteresis_rad"],
                        "offset_angle_rad": enc["hyst_offset_angle_rad"],
                    },
                    "held_out_error": fit.error_held,
                    "encoder_mismatch": enc_after,
                    "relative_drop": 0.0,
                }
            )
    st = structure_test(prob, fit)
    white = bool(st["ljung_box_p_prewhitened"] > 0.01)
    # Practical: how much lower the error would be if the residual's predictable part
    # (from state and input) were modelled.
    r2 = max(st["predictable_r2"], 0.0)
    st["predictable_drop_pp"] = fit.error_held * (1.0 - math.sqrt(1.0 - min(r2, 1.0)))
    structured = st["predictable_drop_pp"] >= MIN_ABSOLUTE_DROP or (
        not white and st["predictable_r2"] < 0 and validate is not None and fit.error_held > 1.0
    )
    unexplained = None
    note = None
    if structured:
        how = (
            f"{100 * st['predictable_r2']:.1f} % of the held-out residual is predictable from state and input "
            f"(modelling it would lower the error by {st['predictable_drop_pp']:.2f} points)"
            if st["predictable_r2"] >= 0.0
            else "the held-out residual is not white, though a linear map of state and input fitted on the estimation "
            "residual does not predict it (the structure differs between the two data sets)"
        )
        unexplained = (
            f"structure remains that no candidate explains: {how} "
            f"(Ljung-Box p = {st['ljung_box_p_prewhitened']:.2g} after prewhitening); "
            f"most residual power in {st['band_hz'][0]:.3g}-{st['band_hz'][1]:.3g} Hz "
            f"({100 * st['band_share']:.0f} % of it), largest mean residual at velocities "
            f"{st['velocity_range'][0]:.3g} to {st['velocity_range'][1]:.3g} {units['speed'].replace('_', '/')}"
        )
    elif not white:
        note = (
            f"the residual is not white (Ljung-Box p = {st['ljung_box_p_prewhitened']:.2g}), but its part predictable "
            f"from state and input is below the practical floor ({st['predictable_drop_pp']:.3f} of "
            f"{MIN_ABSOLUTE_DROP} points): consistent with noise at the level that matters"
        )
    params = _params(fit, units)
    if enc is not None:
        params["offset_angle_rad"] = enc["hyst_offset_angle_rad"] if hyst_added else enc["offset_angle_rad"]
        if hyst_added:
            params["encoder_hysteresis_rad"] = enc["hysteresis_rad"]
    report = {
        "run": str(run),
        "validate": str(validate) if validate else None,
        "joint": ds.joint,
        "metric": "relative error of the filtered torque (IDIM, parallel Butterworth/decimation filtering), "
        f"100 ||y - y_hat|| / ||y|| in percent, on {holdout_desc}",
        "held_out": holdout_desc,
        "error_before": first.error_held,
        "error_after": fit.error_held,
        "error_before_estimation": first.error_est,
        "error_after_estimation": fit.error_est,
        "nominal": nominal,
        "effects_added": [
            s["effect"] for s in steps if s["action"] == "added" and s["effect"] not in removed
        ],
        "effects_removed": removed,
        "steps": steps,
        "parameters": params,
        "uncertainty": _params_std(fit, units),
        "nonlinear": fit.nonlinear,
        "candidates": cand_scores,
        "candidates_estimation_error": cand_est,
        "encoder_mismatch_before": enc_before,
        "encoder_mismatch_after": enc_after,
        "encoder": enc,
        "residual_white": bool(white),
        "residual_tests": st,
        "unexplained": unexplained,
        "residual_note": note,
        "look_alike": lookalikes,
        "criterion": f"add the best candidate while it lowers the held-out error by >= {100 * MIN_RELATIVE_DROP:.0f} % "
        "of its value and lowers the BIC on the estimation data; encoder hysteresis when it halves the "
        "held-out count mismatch",
        "processing": {
            "cutoff_hz": est.cutoff_hz,
            "decimation": est.decimation,
            "trim_decimated_samples": est.trim,
            "zoh_alignment": ds.zoh,
        },
        "_history": history,
        "_problem": prob,
        "_dataset": ds,
    }
    return report


def _figures(report: dict[str, Any], out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    prob: Problem = report["_problem"]
    hist: list[Fit] = report["_history"]
    names = []
    fig, axes = plt.subplots(2, 1, figsize=(9, 6))
    t = np.arange(len(hist[0].y_held))
    axes[0].plot(t, hist[0].y_held, "k", lw=0.6, label="measured torque (filtered)")
    axes[0].plot(
        t, hist[0].y_held - hist[0].residual_held, lw=0.6, label=f"nominal model ({hist[0].error_held:.2f} %)"
    )
    axes[0].plot(
        t, hist[-1].y_held - hist[-1].residual_held, lw=0.6, label=f"calibrated ({hist[-1].error_held:.2f} %)"
    )
    axes[0].legend(fontsize=8)
    axes[0].set_title("held-out data")
    axes[1].plot(t, hist[0].residual_held, lw=0.5, label="residual, nominal")
    axes[1].plot(t, hist[-1].residual_held, lw=0.5, label="residual, calibrated")
    axes[1].set_xlabel("decimated sample")
    axes[1].legend(fontsize=8)
    p = out / "residual.png"
    fig.savefig(p, dpi=100, bbox_inches="tight")
    plt.close(fig)
    names.append(p.name)
    # Evidence: residual of the model before each step against the added effect's signature.
    for k, step in enumerate(report["steps"]):
        if step["effect"] == "encoder_hysteresis" or step.get("action") == "removed" or k + 1 >= len(hist):
            continue
        before = hist[k]
        e = EFFECTS[step["effect"]]()
        sig_dec = prob.held.column(f"signature:{e.name}", e.signature(prob.held.sig), cache=True)[
            prob.held_sel
        ]
        fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
        axes[0].plot(sig_dec, before.residual_held, ".", ms=1, alpha=0.4)
        axes[0].set_xlabel(f"signature: {e.doc_signature}")
        axes[0].set_ylabel("residual before this step")
        dt = prob.held.sig.dt * prob.held.decimation
        f, pxx = signal.welch(before.residual_held, fs=1 / dt, nperseg=min(512, len(before.residual_held)))
        f2, pxx2 = signal.welch(
            hist[k + 1].residual_held, fs=1 / dt, nperseg=min(512, len(before.residual_held))
        )
        axes[1].semilogy(f, pxx, label="before")
        axes[1].semilogy(f2, pxx2, label="after")
        axes[1].set_xlabel("Hz")
        axes[1].legend(fontsize=8)
        fig.suptitle(
            f"step {k + 1}: {step['effect']} (held-out error {before.error_held:.3f} % -> {step['held_out_error']:.3f} %)"
        )
        p = out / f"step{k + 1}_{step['effect']}.png"
        fig.savefig(p, dpi=100, bbox_inches="tight")
        plt.close(fig)
        names.append(p.name)
    return names


def calibrated_mjcf(report: dict[str, Any]) -> str:
    """The calibrated model as MJCF, each fitted value marked as calibrated from RUN."""
    ds: Dataset = report["_dataset"]
    p = report["parameters"]
    u = describe_units(ds.joint)
    src = f"calibrated from {report['run']} by rosdrill calibrate"
    inertia = p[u["inertia"]]
    damping = p.get(u["viscous"], 0.0)
    fc = p.get(u["coulomb"], 0.0)
    joint_type = "slide" if ds.joint == "slide" else "hinge"
    axis = "1 0 0" if joint_type == "slide" else "0 0 1"
    if joint_type == "slide":
        inertial = f'<inertial pos="0 0 0" mass="{inertia:.9g}" diaginertia="1e-3 1e-3 1e-3"/>'
    else:
        inertial = f'<inertial pos="0 0 0" mass="0.05" diaginertia="{max(inertia, 1e-12):.9g} {max(inertia, 1e-12):.9g} {inertia:.9g}"/>'
    stiff = p.get(f"stiffness_{u['stiffness']}")
    bias_terms = p.get(f"torque_bias_{u['torque']}", 0.0)
    extra_attr = ""
    if stiff is not None:
        extra_attr = f' stiffness="{stiff:.9g}" springref="{p.get("neutral_" + u["position"], 0.0):.9g}"'
    unsupported = [
        e
        for e in report["effects_added"]
        if e not in ("torque_bias", "torsional_stiffness", "coulomb_friction", "viscous_damping", "inertia")
    ]
    notes = "\n".join(
        f"       {e}: {json.dumps(s['parameters'])}"
        for s in report["steps"]
        for e in [s["effect"]]
        if e in unsupported
    )
    timestep = min(1e-5, ds.dt / 10) if joint_type == "hinge" else ds.dt / 10
    bias_actuator = ""
    if bias_terms:
        # A constant generalized force: an affine-bias actuator whose control does nothing.
        bias_actuator = (
            f'\n    <!-- {src} -->\n    <general name="torque_bias" joint="drive" gainprm="0" '
            f'biastype="affine" biasprm="{-bias_terms:.9g} 0 0"/>'
        )
    return f"""<!-- Calibrated model written by `rosdrill calibrate`; {src}.
     Metric: {report["metric"]}; error before {report["error_before"]:.4g} %, after {report["error_after"]:.4g} %.
     Effects the MJCF cannot express (kept here for the record, not simulated):
{notes or "       none"}
-->
<mujoco model="calibrated">
  <compiler angle="radian" autolimits="true" inertiafromgeom="false"/>
  <option timestep="{timestep:.3g}" integrator="RK4" solver="PGS" gravity="0 0 0">
    <flag contact="disable"/>
  </option>
  <worldbody>
    <body name="rotor">
      <!-- {src}: inertia {inertia:.9g} -->
      {inertial}
      <!-- {src}: damping, frictionloss -->
      <joint name="drive" type="{joint_type}" axis="{axis}" damping="{damping:.9g}" frictionloss="{max(fc, 0.0):.9g}"
             solreffriction="{2 * timestep:.3g} 1" solimpfriction="0.9999 0.9999 0.001 0.5 2"{extra_attr}/>
    </body>
  </worldbody>
  <actuator>
    <!-- torque per volt from the run's sidecar (not fitted) -->
    <motor name="amplifier" joint="drive" gear="{ds.torque_per_volt:.9g}" ctrlrange="-10 10"/>{bias_actuator}
  </actuator>
</mujoco>
"""


def public_report(report: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in report.items() if not k.startswith("_")}


def write_report(report: dict[str, Any], out: Path) -> list[Path]:
    """report.json, report.md, figures and calibrated.xml into out (atomically per file)."""
    from rosdrill.io.record import write_files_atomically

    out.mkdir(parents=True, exist_ok=True)
    tmpdir = out / ".figures.partial"
    tmpdir.mkdir(exist_ok=True)
    figs = _figures(report, tmpdir)
    pub = public_report(report)
    pub["figures"] = figs
    md = _markdown(pub)
    files = {
        out / "report.json": json.dumps(pub, indent=2, default=float) + "\n",
        out / "report.md": md,
        out / "calibrated.xml": calibrated_mjcf(report),
    }
    write_files_atomically(files)
    for f in figs:
        os.replace(tmpdir / f, out / f)
    tmpdir.rmdir()
    return list(files) + [out / f for f in figs]


def _markdown(r: dict[str, Any]) -> str:
    lines = [
        f"# Calibration of {r['run']}",
        "",
        f"Metric: {r['metric']}.",
        "",
        f"- error before (nominal: {', '.join(r['nominal'])}): **{r['error_before']:.3f} %** held out, "
        f"{r['error_before_estimation']:.3f} % on the estimation data",
        f"- error after: **{r['error_after']:.3f} %** held out, {r['error_after_estimation']:.3f} % on the estimation data",
        f"- effects added, in order: {', '.join(r['effects_added']) or 'none'}",
        f"- criterion: {r['criterion']}",
        "",
        "## Steps",
        "",
        "| step | effect | held-out error | relative drop | parameters |",
        "|---|---|---|---|---|",
    ]
    for i, s in enumerate(r["steps"], 1):
        ps = ", ".join(f"{k} = {v:.6g}" for k, v in s["parameters"].items())
        lines.append(
            f"| {i} | {s['effect']} | {s['held_out_error']:.3f} % | {100 * s['relative_drop']:.1f} % | {ps} |"
        )
    lines += ["", "## Final parameters (SI)", "", "| parameter | value | std |", "|---|---|---|"]
    for k, v in r["parameters"].items():
        sd = r["uncertainty"].get(k)
        lines.append(f"| {k} | {v:.6g} | {'' if sd is None else f'{sd:.3g}'} |")
    lines += [
        "",
        "## Candidates (held-out error at each step, %)",
        "",
        "| candidate | "
        + " | ".join(
            f"step {i + 1}" for i in range(max((len(v) for v in r["candidates"].values()), default=0))
        )
        + " |",
    ]
    lines.append("|---|" + "---|" * max((len(v) for v in r["candidates"].values()), default=0))
    for k, v in r["candidates"].items():
        lines.append(f"| {k} | " + " | ".join("-" if x is None else f"{x:.3f}" for x in v) + " |")
    lines += [
        "",
        "## Residual",
        "",
        f"- white: {'yes' if r['residual_white'] else 'no'} (Ljung-Box p = {r['residual_tests']['ljung_box_p_prewhitened']:.3g} "
        f"after AR prewhitening; {100 * r['residual_tests']['predictable_r2']:.2f} % predictable from state and input)",
        f"- unexplained: {r['unexplained'] or 'nothing: the residual is consistent with noise'}",
    ]
    if r["look_alike"]:
        lines += ["", "## Effects the data cannot tell apart", ""] + [f"- {x}" for x in r["look_alike"]]
    if r["encoder_mismatch_before"] is not None:
        lines += [
            "",
            "## Encoder",
            "",
            f"- count mismatch before: {100 * r['encoder_mismatch_before']:.3f} %, "
            f"after: {100 * r['encoder_mismatch_after']:.3f} % (held out)",
        ]
    lines += ["", "## Figures", ""] + [f"![{f}]({f})" for f in r.get("figures", [])]
    return "\n".join(lines) + "\n"

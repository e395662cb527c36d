"""Residual tests: is the held-out residual white, and is it predictable from state and input?"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2

from rosdrill.identify.problem import Fit, Problem
from rosdrill.identify.signals import Processed

F64 = NDArray[np.float64]

__all__ = ["ljung_box", "structure_test"]


def ljung_box(r: F64, lags: int = 20) -> float:
    """p-value of the Ljung-Box test that r is white, with at most n // 3 lags: an
    encoder-only run's IDIM start may hold out as few as 10 samples
    (`ENCODER_START_MIN_MOVING_SAMPLES`), where 20 lags divided by zero."""
    r = r - r.mean()
    n = len(r)
    lags = max(1, min(lags, n // 3))
    denom = float(r @ r)
    q = 0.0
    for k in range(1, lags + 1):
        rho = float(r[k:] @ r[:-k]) / denom
        q += rho * rho / (n - k)
    q *= n * (n + 2)
    return float(chi2.sf(q, lags))


def _ar_whiten(r_fit: F64, r_apply: F64, order: int = 8) -> F64:
    """Prewhiten r_apply with an AR(order) model fitted (least squares) on r_fit (at most
    a quarter as many lags as either has samples)."""
    order = max(1, min(order, len(r_fit) // 4, len(r_apply) // 4))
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
    # the spectrum of an unbroken residual: the held-out run's, or (interleaved blocks of
    # one run) the estimation data set's residual at every sample
    spec_r = rh if prob.held is not prob.est or fit.residual_full is None else fit.residual_full
    n = len(spec_r)
    spec = np.abs(np.fft.rfft((spec_r - spec_r.mean()) * np.hanning(n))) ** 2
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

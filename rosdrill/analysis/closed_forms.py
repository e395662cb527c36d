"""The paper's analysis as closed forms (Zhang & Gao, Sec. III), radians throughout.

Notation: delta resolution, a offset angle in (0, delta), A12 peak-to-peak stroke,
A12-b bias (eq. (2)), E_b = A12-b - (delta - 2a)/2 (eq. (12a)), w1 and w2 half the
dwell times at the top and bottom readings, omega = 2 pi f.

Derivation used for the general forms (checked in tests against densely sampled
readings). For theta = c + A sin(omega t) read by an encoder whose top reading is
count c_max (entered at eta_top = c_max delta - a) and bottom reading c_min (left at
eta_bot = (c_min + 1) delta - a):

    A cos(omega w1) = eta_top - c,      A cos(omega w2) = c - eta_bot

Adding gives A12 = 2 (m - 1) delta / (cos omega w1 + cos omega w2) with
m = c_max - c_min the reading's peak-to-peak in counts; for m = 2n this is the
generalised eq. (4) (the paper prints n = 2: 6 delta). Subtracting gives
c - (eta_top + eta_bot)/2 = A12 (cos omega w2 - cos omega w1) / 4, and since
(eta_top + eta_bot)/2 = (delta - 2a)/2 + (c_max + c_min) delta / 2,

    E_b = c - (delta - 2a)/2 = A12 (cos omega w2 - cos omega w1) / 4 + (c_max + c_min) delta / 2

which for a symmetric reading (c_max = -c_min) is the form in the paper's README. The
offset angle a cancels: E_b is observable from the reading and its timing alone.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "c0_eq20",
    "epsilon",
    "ideal_bias",
    "prop1_holds",
    "reconstruct_a12",
    "reconstruct_bias_error",
    "stroke_band",
]

FloatArray = NDArray[np.float64]


def ideal_bias(resolution_rad: float, offset_angle_rad: ArrayLike) -> FloatArray:
    """Ideal bias (delta - 2a)/2, eq. (8)."""
    return (resolution_rad - 2.0 * np.asarray(offset_angle_rad, dtype=np.float64)) / 2.0


def stroke_band(a12_rad: ArrayLike, resolution_rad: float) -> NDArray[np.int64]:
    """n with (2n - 1) delta < A12 < (2n + 1) delta (eq. (6))."""
    x = np.asarray(a12_rad, dtype=np.float64) / resolution_rad
    return np.floor((x + 1.0) / 2.0).astype(np.int64)


def epsilon(a12_rad: ArrayLike, resolution_rad: float) -> FloatArray:
    """Distance of A12 from its nearest odd multiple of delta, eq. (7), in [0, delta]."""
    x = np.asarray(a12_rad, dtype=np.float64) / resolution_rad
    nearest_odd = 2.0 * np.floor(x / 2.0) + 1.0
    return np.abs(x - nearest_odd) * resolution_rad


def prop1_holds(
    a12_rad: ArrayLike, bias_rad: ArrayLike, offset_angle_rad: ArrayLike, resolution_rad: float
) -> NDArray[np.bool_]:
    """Proposition 1's condition (9): |A12-b - (delta - 2a)/2| < epsilon/2.

    By the proposition this holds if and only if the reading is symmetric with
    A_enc = 2n delta, n from `stroke_band`.
    """
    eps = epsilon(a12_rad, resolution_rad)
    return np.abs(np.asarray(bias_rad) - ideal_bias(resolution_rad, offset_angle_rad)) < eps / 2.0


def reconstruct_a12(
    w1_s: ArrayLike, w2_s: ArrayLike, frequency_hz: float, a_enc_counts: ArrayLike, resolution_rad: float
) -> FloatArray:
    """Stroke from dwell times: A12 = 2 (m - 1) delta / (cos omega w1 + cos omega w2).

    ``m`` is the reading's peak-to-peak in counts (m = 2n gives the generalised eq. (4);
    the paper's eq. (4) is m = 4). NaN where m < 2.
    """
    omega = 2.0 * math.pi * frequency_hz
    m = np.asarray(a_enc_counts, dtype=np.float64)
    denom = np.cos(omega * np.asarray(w1_s, dtype=np.float64)) + np.cos(
        omega * np.asarray(w2_s, dtype=np.float64)
    )
    with np.errstate(invalid="ignore", divide="ignore"):
        out = 2.0 * (m - 1.0) * resolution_rad / denom
    return np.where(m >= 2, out, np.nan)


def reconstruct_bias_error(
    w1_s: ArrayLike,
    w2_s: ArrayLike,
    frequency_hz: float,
    a12_rad: ArrayLike,
    counts_sum: ArrayLike = 0,
    resolution_rad: float = 0.0,
) -> FloatArray:
    """E_b = A12 (cos omega w2 - cos omega w1) / 4 + (c_max + c_min) delta / 2.

    From the same dwell times (not in the paper). ``counts_sum`` is c_max + c_min; it is
    0 for a symmetric reading, where the second term vanishes.
    """
    omega = 2.0 * math.pi * frequency_hz
    cos2 = np.cos(omega * np.asarray(w2_s, dtype=np.float64))
    cos1 = np.cos(omega * np.asarray(w1_s, dtype=np.float64))
    return np.asarray(a12_rad, dtype=np.float64) * (cos2 - cos1) / 4.0 + (
        np.asarray(counts_sum, dtype=np.float64) * resolution_rad / 2.0
    )


def c0_eq20(bias_error_rad: ArrayLike, a12_rad: ArrayLike, resolution_rad: float, n: int = 2) -> FloatArray:
    """DC component of theta_enc, eq. (20) with the errata, in radians.

    c0 = (delta / pi) sum_i asin((lambda_i delta + 2 E_b) / A12),
    lambda = +-1, +-3, ..., +-(2n - 1) (the paper: 1, -1, 3, -3 for n = 2).
    """
    eb = np.asarray(bias_error_rad, dtype=np.float64)
    a12 = np.asarray(a12_rad, dtype=np.float64)
    total = np.zeros(np.broadcast(eb, a12).shape)
    with np.errstate(invalid="ignore"):  # NaN where no such reading exists (|x| > 1)
        for j in range(1, n + 1):
            lam = 2 * j - 1
            total = total + np.arcsin((lam * resolution_rad + 2 * eb) / a12)
            total = total + np.arcsin((-lam * resolution_rad + 2 * eb) / a12)
    return resolution_rad / math.pi * total

"""The encoder sub-model: offset angle and hysteresis from counts against the reference angle."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rosdrill.identify.signals import Dataset
from rosdrill.sim.encoder import Encoder

F64 = NDArray[np.float64]

__all__ = ["fit_encoder", "offset_from_counts"]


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


def _wrap(x: F64, delta: float) -> float:
    """Circular mean of angles modulo delta, in [0, delta)."""
    return float(np.angle(np.mean(np.exp(2j * np.pi * x / delta))) / (2 * np.pi) * delta % delta)


def _offset_and_hysteresis(
    theta: F64, counts: NDArray[np.int64], delta: float
) -> tuple[float, float, float] | None:
    """(a without hysteresis, a with hysteresis h, h) from the count changes of one run."""
    a_up, a_down = _transition_midpoints(theta, counts, delta)
    if len(a_up) < 5 or len(a_down) < 5:
        return None
    au, ad = _wrap(a_up, delta), _wrap(a_down, delta)
    gap = ((ad - au + delta / 2) % delta) - delta / 2  # a_down - a_up = h
    h = max(float(gap), 0.0)
    return _wrap(np.concatenate([a_up, a_down]), delta), _wrap(np.array([au + h / 2]), delta), h


def fit_encoder(
    est: Dataset, est_sel: slice, held: Dataset, held_sel: slice, hysteresis: bool
) -> dict[str, Any] | None:
    """Offset angle (and hysteresis) from counts against the reference angle.

    Each count change puts the edge between the two reference-angle samples around it;
    averaged over thousands of changes the midpoints give the edge angles: a from
    their mean, and the hysteresis h from the gap between upward and downward edges
    (the reference angle's noise and the sample spacing average out).

    The mismatch (share of samples whose counts the model gets wrong) is reported on
    the estimation part and on the held-out part. The offset angle belongs to a run
    (it is where the count origin fell at power-up), so on another run (``held`` a
    different data set) it is re-estimated there and only h is carried over.
    """
    if est.counts is None or est.counts_per_rev is None:
        return None
    delta = 2 * math.pi / est.counts_per_rev
    th, c = est.position[est_sel], est.counts[est_sel]
    fitted = _offset_and_hysteresis(th, c, delta)
    if fitted is None:
        return None
    a0, a_h, h = fitted
    same_run = held is est
    if held.counts is None:
        held, held_sel, same_run = est, est_sel, True
    assert held.counts is not None
    th_h, c_h = held.position[held_sel], held.counts[held_sel]
    a0_held, a_h_held = a0, a_h
    if not same_run:
        refit = _offset_and_hysteresis(th_h, c_h, delta)
        if refit is not None:
            a0_held, a_h_held = refit[0], _wrap(np.array([refit[1] - refit[2] / 2 + h / 2]), delta)
    out: dict[str, Any] = {
        "offset_angle_rad": a0,
        "hysteresis_rad": 0.0,
        "held_out": "the held-out part of the run"
        if same_run
        else "the validation run (its own offset angle)",
        "mismatch_est": _mismatch(th, c, a0, 0.0, delta),
        "mismatch_held": _mismatch(th_h, c_h, a0_held, 0.0, delta),
    }
    if hysteresis:
        out.update(
            {
                "hyst_offset_angle_rad": a_h,
                "hysteresis_rad": h,
                "hyst_mismatch_est": _mismatch(th, c, a_h, h, delta),
                "hyst_mismatch_held": _mismatch(th_h, c_h, a_h_held, h, delta),
            }
        )
    return out


def offset_from_counts(theta: F64, counts: NDArray[np.int64], delta: float) -> float | None:
    """The offset angle a in (0, delta) from count changes against an angle (None where
    the counts change fewer than 5 times each way)."""
    fitted = _offset_and_hysteresis(theta, counts, delta)
    if fitted is None:
        return None
    return min(max(fitted[0], 1e-12 * delta), delta * (1 - 1e-12))

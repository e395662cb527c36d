"""What an encoder-only run says about the angle: edge targets and a position reconstruction.

An edge is the one instant an incremental encoder knows the angle: the reading
Delta floor((theta + a)/Delta) changes where theta + a crosses k Delta, so at an edge into
count k (upward) or out of count k (downward) the angle is exactly k Delta - a (plus or
minus h/2 with a hysteresis h). `EdgeTargets` lists those instants and their boundary
indices k:

- from a capture timer's edge events (``NAME.edges.csv``): a timer of resolution r
  latches each edge at the first tick at or after it, so the edge lies in (t - r, t]
  and its best estimate is t - r/2;
- from the counts alone: a count that changed between samples j-1 and j changed
  somewhere in that sample period; n changes in one period are spread evenly over it.
  The timing uncertainty is then the sample period, not the timer's tick.

`reconstruct` turns the targets into a position on the sample grid (for the inverse
dynamic model's first fit, never the reported error): the edge points, plus at every
turnaround (two edges of opposite direction at one boundary) the extremum the paper's
dwell-time reconstruction gives. Near a turnaround the angle is a parabola
theta_peak - c (t - t_peak)^2 / 2 centred between the two edges; the neighbouring
edge one boundary away fixes its curvature c (Delta = c ((t_peak - t_n)^2 - (tau/2)^2) / 2
with tau the dwell), hence the peak's height c (tau/2)^2 / 2 beyond the boundary. A
shape-preserving cubic (PCHIP) through these knots, with the run's start at rest at
the angle origin, is the reconstruction. A C2 spline was tried and dropped: through
a step-and-hold run's long holds it swings by 250 counts; PCHIP stays within one
count of the true angle (0.08-0.25 count rms on the tuning family's clean runs).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import PchipInterpolator

from rosdrill.io.errors import InputError
from rosdrill.io.record import EdgeEvents

__all__ = ["EdgeTargets", "reconstruct", "targets_from_counts", "targets_from_edges"]

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


@dataclass(frozen=True)
class EdgeTargets:
    """Edge instants of one run: at ``time_s[i]`` the angle is ``boundary[i] Delta - a``
    (``+ direction[i] h / 2`` with a hysteresis h)."""

    time_s: F64
    boundary: I64
    direction: I64
    #: "edges" (a capture timer) or "counts" (count changes between samples)
    source: str
    #: the width of the interval each edge is known to lie in (s)
    resolution_s: float

    def __len__(self) -> int:
        return int(self.time_s.shape[0])

    def between(self, t0: float, t1: float) -> NDArray[np.int64]:
        """Indices of the targets in [t0, t1)."""
        lo, hi = np.searchsorted(self.time_s, [t0, t1], side="left")
        return np.arange(int(lo), int(hi))


def targets_from_edges(edges: EdgeEvents, resolution_s: float) -> EdgeTargets:
    """Targets from a capture timer's edge events (latched at the first tick at or
    after the edge: the estimate is half a tick earlier)."""
    if not resolution_s > 0 or not math.isfinite(resolution_s):
        raise InputError("edge_resolution_s", "a capture timer's resolution > 0 (s)", resolution_s)
    direction = np.asarray(edges.direction, dtype=np.int64)
    after = np.asarray(edges.counts_after, dtype=np.int64)
    boundary = np.where(direction > 0, after, after + 1)
    t = np.asarray(edges.time_s, dtype=np.float64) - 0.5 * resolution_s
    return EdgeTargets(t, boundary, direction, "edges", float(resolution_s))


def targets_from_counts(time_s: F64, counts: I64) -> EdgeTargets:
    """Targets from the counts alone: each change between two samples, spread evenly
    over that sample period."""
    dt = float((time_s[-1] - time_s[0]) / (len(time_s) - 1))
    dc = np.diff(np.asarray(counts, dtype=np.int64))
    idx = np.flatnonzero(dc)
    n = np.abs(dc[idx])
    reps = np.repeat(idx, n)
    # position of each change within its sample: (i + 1/2) / n, i = 0 .. n-1
    first = np.repeat(np.cumsum(n) - n, n)
    within = (np.arange(len(reps)) - first + 0.5) / np.repeat(n, n)
    step = np.sign(dc[reps]).astype(np.int64)
    # the count before the i-th change of a sample, then the boundary it crosses
    before = counts[reps] + step * (np.arange(len(reps)) - first)
    boundary = np.where(step > 0, before + 1, before)
    return EdgeTargets(time_s[reps] + within * dt, boundary.astype(np.int64), step, "counts", dt)


def _peaks(tg: EdgeTargets, delta: float) -> tuple[F64, F64]:
    """(time, height beyond the boundary, signed) of the extremum at each turnaround."""
    t, k, d = tg.time_s, tg.boundary, tg.direction
    turn = np.flatnonzero((d[1:] != d[:-1]) & (k[1:] == k[:-1]))
    times, heights = [], []
    n = len(t)
    for i in turn:
        tp = 0.5 * (t[i] + t[i + 1])
        half = 0.5 * (t[i + 1] - t[i])
        s = float(d[i])  # +1: a top (up then down)
        curv = []
        # the edge one boundary back on the way in, and on the way out
        if i >= 1 and k[i - 1] == k[i] - d[i] and d[i - 1] == d[i]:
            curv.append(2 * delta / max((tp - t[i - 1]) ** 2 - half**2, 1e-18))
        if i + 2 < n and k[i + 2] == k[i] - d[i] and d[i + 2] == d[i + 1]:
            curv.append(2 * delta / max((t[i + 2] - tp) ** 2 - half**2, 1e-18))
        if curv:
            h = 0.5 * float(np.mean(curv)) * half**2
        else:  # a stroke inside one count: the peak is somewhere in the next half count
            h = 0.25 * delta
        times.append(tp)
        heights.append(s * min(h, 0.95 * delta))
    return np.array(times), np.array(heights)


def reconstruct(tg: EdgeTargets, time_s: F64, delta: float, offset_rad: float) -> F64:
    """The angle on the sample grid from the edge targets (see the module): the edge
    points k Delta - a, the dwell-time extrema, and the start at rest at 0."""
    if len(tg) == 0:
        return np.zeros_like(time_s)
    level = tg.boundary * delta - offset_rad
    tp, hp = _peaks(tg, delta)
    turn = np.flatnonzero((tg.direction[1:] != tg.direction[:-1]) & (tg.boundary[1:] == tg.boundary[:-1]))
    peak_level = level[turn] + hp
    kt = np.concatenate([[time_s[0]], tg.time_s, tp])
    kq = np.concatenate([[0.0], level, peak_level])
    order = np.argsort(kt, kind="stable")
    kt, kq = kt[order], kq[order]
    keep = np.concatenate([[True], np.diff(kt) > 1e-12])
    kt, kq = kt[keep], kq[keep]
    if len(kt) < 2:
        return np.full_like(time_s, kq[0])
    spline = PchipInterpolator(kt, kq)
    out = spline(np.clip(time_s, kt[0], kt[-1]))
    out[time_s > kt[-1]] = kq[-1]
    return np.asarray(out, dtype=np.float64)

"""The edge solver: counts after each physics step and the edges crossed inside it.

One kernel serves one drill or N (a loop over drills and steps, compiled by numba),
so the law is written once: for each step the angle is the cubic Hermite through the
angles and speeds at its ends (error O(h^4), against O(h^2) for linear
interpolation), split where it turns into monotone pieces; the count follows each
piece, ``c' = clip(c, floor((theta + a - h/2)/delta), floor((theta + a + h/2)/delta))``
(the offset-angle encoder, with hysteresis h; h = 0 is the plain reading), and every
edge crossed is timed by a safeguarded Newton iteration on its monotone piece. An
edge crossed and recrossed within one step is reported twice, as a capture timer
would.
"""

from __future__ import annotations

import math
import threading

import numba
import numpy as np
from numpy.typing import NDArray

__all__ = ["hermite", "step_edges", "warm_up"]


@numba.njit(cache=True, inline="always")
def hermite(s: float, theta0: float, theta1: float, m0: float, m1: float) -> tuple[float, float]:
    """Cubic Hermite value and derivative (per unit s) on s in [0, 1]."""
    s2 = s * s
    s3 = s2 * s
    value = (
        (2 * s3 - 3 * s2 + 1) * theta0 + (s3 - 2 * s2 + s) * m0 + (-2 * s3 + 3 * s2) * theta1 + (s3 - s2) * m1
    )
    slope = (
        (6 * s2 - 6 * s) * theta0
        + (3 * s2 - 4 * s + 1) * m0
        + (-6 * s2 + 6 * s) * theta1
        + (3 * s2 - 2 * s) * m1
    )
    return value, slope


@numba.njit(cache=True)
def _root(target: float, lo: float, hi: float, p0: float, p1: float, m0: float, m1: float) -> float:
    """hermite(s) = target on a monotone bracket [lo, hi]: safeguarded Newton."""
    f_lo = hermite(lo, p0, p1, m0, m1)[0] - target
    s = 0.5 * (lo + hi)
    for _ in range(60):
        f, df = hermite(s, p0, p1, m0, m1)
        f -= target
        if f == 0.0:
            return s
        if (f > 0) == (f_lo > 0):
            lo, f_lo = s, f
        else:
            hi = s
        step = s - f / df if df != 0.0 else -1.0
        s = step if lo < step < hi else 0.5 * (lo + hi)
        if hi - lo < 1e-15 or abs(f) <= 1e-15:
            break
    return s


@numba.njit(cache=True)
def _turns(p0: float, p1: float, m0: float, m1: float) -> tuple[float, float]:
    """Where the cubic turns inside (0, 1), sorted; 1.0 stands for none."""
    a = 6 * p0 + 3 * m0 - 6 * p1 + 3 * m1  # p'(s) = a s^2 + b s + c
    b = -6 * p0 - 4 * m0 + 6 * p1 - 2 * m1
    c = m0
    r1, r2 = 1.0, 1.0
    if abs(a) > 1e-300:
        disc = b * b - 4 * a * c
        if disc > 0:
            root = math.sqrt(disc)
            r1, r2 = (-b - root) / (2 * a), (-b + root) / (2 * a)
    elif abs(b) > 1e-300:
        r1 = -c / b
    r1 = r1 if 0.0 < r1 < 1.0 else 1.0
    r2 = r2 if 0.0 < r2 < 1.0 else 1.0
    return min(r1, r2), max(r1, r2)


@numba.njit(cache=True)
def _follow(c: int, theta: float, a: float, half: float, delta: float) -> int:
    up = math.floor((theta + a - half) / delta)
    down = math.floor((theta + a + half) / delta)
    return int(min(max(c, up), down))


@numba.njit(cache=True)
def _kernel(
    t0, h, theta, omega, count0, a, half, delta, want_edges, counts, e_time, e_after, e_dir, e_drill
) -> int:
    """Follow every drill through the steps; write the final counts and the edges.

    t0, h: time of the first step end and the step (s); theta, omega: (k + 1, n) float
    arrays; count0: (n,) int counts at t0; a, half: (n,) offset angles and half
    hystereses; delta: the resolution; want_edges: time the edges (a capture timer);
    counts: (n,) int out; e_time, e_after, e_dir, e_drill: edge buffers out. Returns
    the number of edges, which may exceed the buffers' length (then call again with
    larger ones).
    """
    steps, drills = theta.shape[0] - 1, theta.shape[1]
    cap = e_time.shape[0]
    written = 0
    knots = np.empty(4)
    for r in range(drills):
        c = count0[r]
        for j in range(steps):
            p0, p1 = theta[j, r], theta[j + 1, r]
            turning = omega[j, r] * omega[j + 1, r] <= 0.0
            c_end = _follow(c, p1, a[r], half[r], delta)
            if c_end == c and not turning:
                continue
            m0, m1 = omega[j, r] * h, omega[j + 1, r] * h
            knots[0] = 0.0
            knots[1], knots[2] = _turns(p0, p1, m0, m1)
            knots[3] = 1.0
            for p in range(3):
                s_lo, s_hi = knots[p], knots[p + 1]
                if s_hi <= s_lo:
                    continue
                v = hermite(s_hi, p0, p1, m0, m1)[0] if s_hi < 1.0 else p1
                c_next = _follow(c, v, a[r], half[r], delta)
                step = 1 if c_next > c else -1
                k = c + 1 if step > 0 else c
                while c != c_next:
                    if want_edges:
                        if written < cap:
                            target = k * delta - a[r] + (half[r] if step > 0 else -half[r])
                            s = _root(target, s_lo, s_hi, p0, p1, m0, m1)
                            e_time[written] = t0 + j * h + s * h
                            e_after[written] = k if step > 0 else k - 1
                            e_dir[written] = step
                            e_drill[written] = r
                        written += 1
                    c += step
                    k += step
        counts[r] = c
    return written


_EMPTY_F = np.zeros(0)
_EMPTY_I = np.zeros(0, dtype=np.int64)
_SCRATCH = threading.local()


def step_edges(
    t0_s: float,
    h_s: float,
    theta: NDArray[np.float64],
    omega: NDArray[np.float64],
    count0: NDArray[np.int64],
    encoder: tuple[NDArray[np.float64], NDArray[np.float64], float],
    want_edges: bool,
) -> tuple[
    NDArray[np.int64], tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]
]:
    """The (n,) counts after the last of k steps, and the edges crossed in them (time,
    count after, direction, drill), ordered by drill and time.

    ``theta``, ``omega``: (k + 1, n) angles and speeds at the step ends; ``count0``:
    (n,) counts at the first; ``encoder``: (offset angles (n,), half hystereses (n,),
    resolution).
    """
    counts = np.empty(theta.shape[1], dtype=np.int64)
    cap = 8 * theta.shape[1] + 16
    while True:
        bufs = _buffers(cap)
        written = _kernel(t0_s, h_s, theta, omega, count0, *encoder, want_edges, counts, *bufs)
        if written == 0:
            return counts, (_EMPTY_F, _EMPTY_I, _EMPTY_I, _EMPTY_I)
        if written <= cap:
            t, after, direction, drill = bufs
            return counts, (
                t[:written].copy(),
                after[:written].copy(),
                direction[:written].copy(),
                drill[:written].copy(),
            )
        cap = written


def _buffers(cap: int) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """Scratch space for the edges of one call, reused (per thread: the drills' chunks
    may run in threads)."""
    store = getattr(_SCRATCH, "buffers", None)
    if store is None or store[0].shape[0] < cap:
        store = (np.empty(cap), np.empty(cap, np.int64), np.empty(cap, np.int64), np.empty(cap, np.int64))
        _SCRATCH.buffers = store
    return store


def warm_up() -> None:
    """Load the compiled kernel (numba's one-time start, about 0.4 s) before a timed run."""
    theta = np.array([[0.0], [1e-3]])
    omega = np.array([[1.0], [1.0]])
    step_edges(
        0.0, 1e-5, theta, omega, np.zeros(1, dtype=np.int64), (np.full(1, 1e-4), np.zeros(1), 1e-3), True
    )

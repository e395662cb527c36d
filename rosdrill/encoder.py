"""The incremental encoder with an unknown offset angle (Zhang & Gao, Sec. II).

The encoder is a pure sensor block: it maps the true angle to counts and finds the
times at which the count changes. It knows nothing of the plant or the loop.

Reading (Zhang & Gao, Sec. II-A and Fig. 3(b))::

    counts(theta)  = floor((theta + a) / delta)
    reading(theta) = delta * counts(theta)

with ``delta = 2 pi / counts_per_rev`` and the offset angle ``a`` in (0, delta).
Edge ``k`` (the count goes from ``k - 1`` to ``k`` upwards, or from ``k`` to ``k - 1``
downwards) lies at ``theta = k delta - a``. The symmetric quantizer is ``a = delta/2``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rosdrill.errors import InputError

__all__ = ["EdgeEvents", "Encoder", "hermite", "hermite_edge_times"]


@dataclass
class EdgeEvents:
    """Count changes with their times, as a capture timer records them.

    Attributes
    ----------
    time_s : (M,) float array
        Time of each edge, interpolated inside the physics step.
    counts_after : (M,) int array
        Count just after the edge.
    direction : (M,) int array
        +1 for an upward edge (count rose), -1 for a downward one.
    """

    time_s: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    counts_after: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    direction: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    def __len__(self) -> int:
        return int(self.time_s.shape[0])

    @classmethod
    def concatenate(cls, parts: list[EdgeEvents]) -> EdgeEvents:
        if not parts:
            return cls()
        return cls(
            np.concatenate([p.time_s for p in parts]),
            np.concatenate([p.counts_after for p in parts]).astype(np.int64),
            np.concatenate([p.direction for p in parts]).astype(np.int64),
        )


def hermite(s: Any, theta0: Any, theta1: Any, m0: Any, m1: Any) -> tuple[Any, Any]:
    """Cubic Hermite value and derivative (per unit s) on s in [0, 1].

    Arithmetic only, so it takes floats (the scalar loop) and numpy arrays (the batch)
    alike, with the same operations in the same order in both.
    """
    s2 = s * s
    s3 = s2 * s
    h00 = 2 * s3 - 3 * s2 + 1
    h10 = s3 - 2 * s2 + s
    h01 = -2 * s3 + 3 * s2
    h11 = s3 - s2
    value = h00 * theta0 + h10 * m0 + h01 * theta1 + h11 * m1
    d00 = 6 * s2 - 6 * s
    d10 = 3 * s2 - 4 * s + 1
    d01 = -6 * s2 + 6 * s
    d11 = 3 * s2 - 2 * s
    return value, d00 * theta0 + d10 * m0 + d01 * theta1 + d11 * m1


def _solve_on_monotone(
    target: float,
    s_lo: float,
    s_hi: float,
    theta0: float,
    theta1: float,
    m0: float,
    m1: float,
) -> float:
    """Root of hermite(s) = target on a monotone bracket, safeguarded Newton."""
    f_lo = hermite(s_lo, theta0, theta1, m0, m1)[0] - target
    s = 0.5 * (s_lo + s_hi)
    for _ in range(60):
        f, df = hermite(s, theta0, theta1, m0, m1)
        f -= target
        if f == 0.0:
            return s
        if (f > 0) == (f_lo > 0):
            s_lo, f_lo = s, f
        else:
            s_hi = s
        step = s - f / df if df != 0.0 else -1.0
        s = step if s_lo < step < s_hi else 0.5 * (s_lo + s_hi)
        if s_hi - s_lo < 1e-15:
            break
    return s


def hermite_edge_times(
    t0_s: float,
    t1_s: float,
    theta0_rad: float,
    theta1_rad: float,
    omega0_rad_s: float,
    omega1_rad_s: float,
    resolution_rad: float,
    offset_angle_rad: float,
) -> EdgeEvents:
    """Edges crossed in one physics step, timed on the cubic Hermite interpolant.

    The angle over the step is the cubic through the angles and speeds at both ends
    (its error is O(h^4), against O(h^2) for linear interpolation). The interval is
    split where the cubic turns, so an edge crossed and recrossed within one step is
    reported twice, as a capture timer would.
    """
    h = t1_s - t0_s
    m0 = omega0_rad_s * h
    m1 = omega1_rad_s * h
    # Derivative coefficients: p'(s) = A s^2 + B s + C.
    a_coef = 6 * theta0_rad + 3 * m0 - 6 * theta1_rad + 3 * m1
    b_coef = -6 * theta0_rad - 4 * m0 + 6 * theta1_rad - 2 * m1
    c_coef = m0
    turns: list[float] = []
    if abs(a_coef) > 1e-300:
        disc = b_coef * b_coef - 4 * a_coef * c_coef
        if disc > 0:
            r = math.sqrt(disc)
            turns = sorted(((-b_coef - r) / (2 * a_coef), (-b_coef + r) / (2 * a_coef)))
    elif abs(b_coef) > 1e-300:
        turns = [-c_coef / b_coef]
    knots = [0.0, *[s for s in turns if 0.0 < s < 1.0], 1.0]

    times: list[float] = []
    counts_after: list[int] = []
    directions: list[int] = []
    for s_lo, s_hi in zip(knots[:-1], knots[1:], strict=True):
        v_lo = hermite(s_lo, theta0_rad, theta1_rad, m0, m1)[0]
        v_hi = hermite(s_hi, theta0_rad, theta1_rad, m0, m1)[0]
        c_lo = math.floor((v_lo + offset_angle_rad) / resolution_rad)
        c_hi = math.floor((v_hi + offset_angle_rad) / resolution_rad)
        if c_hi == c_lo:
            continue
        step = 1 if c_hi > c_lo else -1
        # Upward: edges k = c_lo+1 .. c_hi; downward: edges k = c_lo .. c_hi+1.
        edges = range(c_lo + 1, c_hi + 1) if step > 0 else range(c_lo, c_hi, -1)
        for k in edges:
            target = k * resolution_rad - offset_angle_rad
            s = _solve_on_monotone(target, s_lo, s_hi, theta0_rad, theta1_rad, m0, m1)
            times.append(t0_s + s * h)
            counts_after.append(k if step > 0 else k - 1)
            directions.append(step)
    return EdgeEvents(
        np.asarray(times, dtype=np.float64),
        np.asarray(counts_after, dtype=np.int64),
        np.asarray(directions, dtype=np.int64),
    )


class Encoder:
    """Incremental encoder with offset angle (eq. (1b) and Fig. 3(b) of Zhang & Gao).

    Parameters
    ----------
    counts_per_rev : int
        Counts per revolution after quadrature decoding (4000 for 1000 lines x4).
    offset_angle_rad : float
        Offset angle ``a`` in (0, delta): the rotation needed for the first downward
        count. ``delta / 2`` is the symmetric quantizer.
    """

    def __init__(self, counts_per_rev: int, offset_angle_rad: float) -> None:
        if not isinstance(counts_per_rev, (int, np.integer)) or counts_per_rev <= 0:
            raise InputError("encoder.counts_per_rev", "a positive integer", counts_per_rev)
        self.counts_per_rev = int(counts_per_rev)
        self.resolution_rad = 2.0 * math.pi / self.counts_per_rev
        if not (0.0 < offset_angle_rad < self.resolution_rad):
            raise InputError(
                "encoder.offset_angle",
                f"in (0, {self.resolution_rad:.6g}) rad, i.e. (0, resolution)",
                offset_angle_rad,
            )
        self.offset_angle_rad = float(offset_angle_rad)

    @classmethod
    def with_random_offset(cls, counts_per_rev: int, rng: np.random.Generator) -> Encoder:
        """Offset angle drawn uniformly in (0, delta) from the given generator."""
        delta = 2.0 * math.pi / counts_per_rev
        a = 0.0
        while not 0.0 < a < delta:  # uniform on [0, delta); 0 itself is excluded
            a = float(rng.uniform(0.0, delta))
        return cls(counts_per_rev, a)

    @classmethod
    def quantizer(cls, counts_per_rev: int) -> Encoder:
        """The symmetric quantizer, a = delta / 2."""
        return cls(counts_per_rev, math.pi / counts_per_rev)

    def counts(self, angle_rad: NDArray[np.float64] | float) -> NDArray[np.int64]:
        """Counts floor((theta + a) / delta), elementwise."""
        return np.floor(
            (np.asarray(angle_rad, dtype=np.float64) + self.offset_angle_rad) / self.resolution_rad
        ).astype(np.int64)

    def count(self, angle_rad: float) -> int:
        """Scalar counts (fast path for the loop)."""
        return math.floor((angle_rad + self.offset_angle_rad) / self.resolution_rad)

    def reading(self, angle_rad: NDArray[np.float64] | float) -> NDArray[np.float64]:
        """Reading delta * floor((theta + a) / delta) in rad."""
        return (self.resolution_rad * self.counts(angle_rad)).astype(np.float64)

    def edge_angle(self, k: int) -> float:
        """Angle of edge k, k delta - a (between counts k - 1 and k)."""
        return k * self.resolution_rad - self.offset_angle_rad

    def edges_in_step(
        self,
        t0_s: float,
        t1_s: float,
        theta0_rad: float,
        theta1_rad: float,
        omega0_rad_s: float,
        omega1_rad_s: float,
    ) -> EdgeEvents:
        """Edges in one physics step, timed inside it (see `hermite_edge_times`)."""
        return hermite_edge_times(
            t0_s,
            t1_s,
            theta0_rad,
            theta1_rad,
            omega0_rad_s,
            omega1_rad_s,
            self.resolution_rad,
            self.offset_angle_rad,
        )

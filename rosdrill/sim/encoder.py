"""The incremental encoder with an unknown offset angle (Zhang & Gao, Sec. II).

The encoder is a pure sensor block: it maps the true angle to counts and finds the
times at which the count changes. It knows nothing of the plant or the loop. It is
the package's only place that computes the reading; one `Encoder` serves one drill
or N (offset angle and hysteresis scalar or one per drill, as Drake's
``RotaryEncoders`` takes vectors of ticks and offsets).

Reading (Zhang & Gao, Sec. II-A and Fig. 3(b))::

    counts(theta)  = floor((theta + a) / delta)
    reading(theta) = delta * counts(theta)

with ``delta = 2 pi / counts_per_rev`` and the offset angle ``a`` in (0, delta).
Edge ``k`` (the count goes from ``k - 1`` to ``k`` upwards, or from ``k`` to ``k - 1``
downwards) lies at ``theta = k delta - a``. The symmetric quantizer is ``a = delta/2``.

Hysteresis ``h`` in [0, delta) (a Schmitt trigger on the photodetector) moves the
upward edges to ``k delta - a + h/2`` and the downward ones to ``k delta - a - h/2``;
the count then depends on the way the angle came, ``c' = clip(c, c_up, c_down)``
with ``c_up = floor((theta + a - h/2)/delta)`` and ``c_down = floor((theta + a +
h/2)/delta)``. With ``h = 0`` both are the reading above.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rosdrill.io.errors import InputError
from rosdrill.io.record import NO_EDGES, EdgeEvents, RunRecord
from rosdrill.sim.edges import step_edges

__all__ = ["Encoder", "check_record"]

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


class Encoder:
    """Incremental encoder with offset angle (eq. (1b) and Fig. 3(b) of Zhang & Gao).

    Parameters
    ----------
    counts_per_rev : int
        Counts per revolution after quadrature decoding (4000 for 1000 lines x4).
    offset_angle_rad : float or (n,) array
        Offset angle ``a`` in (0, delta): the rotation needed for the first downward
        count. ``delta / 2`` is the symmetric quantizer. An array: one per drill.
    hysteresis_rad : float or (n,) array, optional
        Edge hysteresis ``h`` in [0, delta) (0: the ideal encoder).
    """

    def __init__(
        self, counts_per_rev: int, offset_angle_rad: ArrayLike, hysteresis_rad: ArrayLike = 0.0
    ) -> None:
        if (
            isinstance(counts_per_rev, bool)
            or not isinstance(counts_per_rev, (int, np.integer))
            or counts_per_rev <= 0
        ):
            raise InputError("encoder.counts_per_rev", "a positive integer", counts_per_rev)
        self.counts_per_rev = int(counts_per_rev)
        self.resolution_rad = 2.0 * math.pi / self.counts_per_rev
        a = self._checked("encoder.offset_angle", offset_angle_rad, strict_low=True)
        h = self._checked("encoder.hysteresis_rad", hysteresis_rad, strict_low=False)
        self.n: int | None = None if a.ndim == 0 and h.ndim == 0 else int(np.broadcast(a, h).size)
        self.offset_angle_rad: Any = float(a) if a.ndim == 0 else a
        self.hysteresis_rad: Any = float(h) if h.ndim == 0 else h
        self._hysteresis = bool(np.any(h > 0))
        self._per_drill: tuple[F64, F64] | None = None

    def _checked(self, field: str, value: ArrayLike, strict_low: bool) -> F64:
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError(
                field, f"a number in {'(' if strict_low else '['}0, {self.resolution_rad:.6g}) rad", value
            ) from None
        low_ok = arr > 0.0 if strict_low else arr >= 0.0
        if arr.ndim > 1 or not np.all(low_ok & (arr < self.resolution_rad)):
            bad = value if arr.ndim == 0 else "an entry out of range"
            low = "(" if strict_low else "["
            interval = f"{low}0, {self.resolution_rad:.6g}) rad, i.e. {low}0, resolution)"
            raise InputError(field, f"in {interval}{'' if arr.ndim == 0 else ' for every drill'}", bad)
        return arr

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

    # -- the reading --------------------------------------------------------------
    def counts(self, angle_rad: ArrayLike) -> I64:
        """Counts floor((theta + a) / delta), elementwise (per drill on the last axis).

        With hysteresis this is the count of an angle approached from the middle of
        its band; use `count_sequence` for a trajectory.
        """
        return np.floor(
            (np.asarray(angle_rad, dtype=np.float64) + self.offset_angle_rad) / self.resolution_rad
        ).astype(np.int64)

    def count(self, angle_rad: float) -> int:
        """Scalar counts of a one-drill encoder."""
        return int(self.counts(angle_rad))

    def reading(self, angle_rad: ArrayLike) -> F64:
        """Reading delta * counts in rad."""
        return (self.resolution_rad * self.counts(angle_rad)).astype(np.float64)

    def edge_angle(self, k: int) -> Any:
        """Angle of edge k, k delta - a (between counts k - 1 and k)."""
        return k * self.resolution_rad - self.offset_angle_rad

    def _bounds(self, theta: F64, a: Any, half: Any) -> tuple[I64, I64]:
        delta = self.resolution_rad
        up = np.floor((theta + a - half) / delta).astype(np.int64)
        down = np.floor((theta + a + half) / delta).astype(np.int64)
        return up, down

    def count_sequence(self, angle_rad: ArrayLike, start: ArrayLike | None = None) -> I64:
        """Counts along a trajectory (time on axis 0), with the hysteresis state carried.

        ``start``: the count before the first sample (default: `counts` of it).
        Without hysteresis this is `counts`.
        """
        theta = np.asarray(angle_rad, dtype=np.float64)
        if not self._hysteresis:
            return self.counts(theta)
        half = np.asarray(self.hysteresis_rad) / 2
        up, down = self._bounds(theta, self.offset_angle_rad, half)
        out = np.empty(theta.shape, dtype=np.int64)
        c = self.counts(theta[0]) if start is None else np.asarray(start, dtype=np.int64)
        for i in range(theta.shape[0]):
            c = np.minimum(np.maximum(c, up[i]), down[i])
            out[i] = c
        return out

    # -- edges ------------------------------------------------------------------------
    def advance(
        self, t0_s: float, h_s: float, theta: F64, omega: F64, count0: I64, edges: bool = True
    ) -> tuple[I64, EdgeEvents]:
        """The counts after k physics steps and the edges crossed, timed inside the steps.

        ``theta``, ``omega``: (k + 1, n) angles and speeds at t0, t0 + h, ..., t0 + k h;
        ``count0``: (n,) counts at t0. The solver is `rosdrill.sim.edges`: the angle over
        each step is the cubic Hermite through the angles and speeds at its ends, split
        where it turns, so an edge crossed and recrossed within one step is reported
        twice, as a capture timer would. Returns (k + 1, n) counts and the
        edges, ordered by drill and time (none where ``edges`` is False: no capture timer).
        """
        n = theta.shape[1]
        if n == 1 and self._quiet_step(theta, omega, int(count0[0])):
            return count0, NO_EDGES
        if self._per_drill is None or self._per_drill[0].shape[0] != n:
            a = np.ascontiguousarray(
                np.broadcast_to(np.asarray(self.offset_angle_rad, dtype=np.float64), (n,))
            )
            half = np.ascontiguousarray(
                np.broadcast_to(np.asarray(self.hysteresis_rad, dtype=np.float64) / 2, (n,))
            )
            self._per_drill = (a, half)
        a, half = self._per_drill
        count0 = np.asarray(count0, dtype=np.int64)
        counts, (t, after, direction, drill) = step_edges(
            t0_s, h_s, theta, omega, count0, (a, half, self.resolution_rad), edges
        )
        if not len(t):
            return counts, NO_EDGES
        return counts, EdgeEvents(t, after, direction, drill=drill)

    def _quiet_step(self, theta: F64, omega: F64, count0: int) -> bool:
        """One drill, no turn and no count change in any of the steps: nothing to time.

        The common case of a period (about three in four at 500 Hz), decided in plain
        floats before the edge kernel is called; the same test the kernel starts with.
        """
        a = float(self.offset_angle_rad)
        half = float(self.hysteresis_rad) / 2
        delta = self.resolution_rad
        w = omega[:, 0].tolist()
        for j in range(len(w) - 1):
            if w[j] * w[j + 1] <= 0.0:
                return False
        end = float(theta[-1, 0])
        up = math.floor((end + a - half) / delta)
        down = math.floor((end + a + half) / delta)
        return min(max(count0, up), down) == count0

    def edges_in_step(
        self,
        t0_s: float,
        t1_s: float,
        theta0_rad: float,
        theta1_rad: float,
        omega0_rad_s: float,
        omega1_rad_s: float,
    ) -> EdgeEvents:
        """Edges of a one-drill encoder in one step from t0 to t1 (see `advance`)."""
        theta = np.array([[theta0_rad], [theta1_rad]], dtype=np.float64)
        omega = np.array([[omega0_rad_s], [omega1_rad_s]], dtype=np.float64)
        _, ev = self.advance(t0_s, t1_s - t0_s, theta, omega, self.counts(theta[0]))
        return EdgeEvents(ev.time_s, ev.counts_after, ev.direction)


def check_record(record: RunRecord, name: str = "run") -> RunRecord:
    """Refuse a run whose sidecar disagrees with its counts; return it otherwise.

    Where the run carries the true angle and the offset angle, the counts its sidecar
    declares (counts_per_rev, offset_angle_rad) must reproduce the recorded counts. A
    wrong counts_per_rev or offset disagrees on most samples; an encoder effect the
    sidecar does not declare (hysteresis) on some: only the first is refused (more than
    30 % of samples).
    """
    if record.offset_angle_rad is None or record.angle_true_rad is None or record.n_drills is not None:
        return record
    expected = Encoder(record.counts_per_rev, record.offset_angle_rad).counts(record.angle_true_rad)
    mismatch = float(np.mean(expected != record.encoder_counts))
    if mismatch > 0.3:
        raise InputError(
            name,
            "consistent with the CSV (counts_per_rev and offset_angle_rad reproduce encoder_counts "
            "from angle_true_rad)",
            f"{100 * mismatch:.1f} % of samples disagree",
        )
    return record

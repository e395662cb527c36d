"""Dwell times of the reading at its turning points, from capture-timer edge events.

One definition serves the descriptors of a whole run (`rosdrill.analysis.descriptors`)
and a controller that sees the edges as they come (`controllers.turnarounds`):

A *turnaround* is two consecutive edges of opposite direction: the reading entered a
count and left it back the way it came. Going up then down marks a top dwell at that
count, down then up a bottom dwell; the half dwell time is half the time between the
two edges (w1 at the top, w2 at the bottom: eq. (4) of Zhang & Gao).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rosdrill.io.record import EdgeEvents

__all__ = ["Turnarounds", "turnarounds"]


@dataclass(frozen=True)
class Turnarounds:
    """Turnarounds in time order: when the reading left the count, which count, the half
    dwell time there, and whether it was a top (up then down) or a bottom."""

    time_s: NDArray[np.float64]
    level: NDArray[np.int64]
    half_dwell_s: NDArray[np.float64]
    top: NDArray[np.bool_]

    def __len__(self) -> int:
        return int(self.time_s.shape[0])


def turnarounds(edges: EdgeEvents) -> Turnarounds:
    """Every turnaround of a sequence of one drill's edges (see the module docstring)."""
    t, after, direction = edges.time_s, edges.counts_after, edges.direction
    turn = np.nonzero(direction[1:] != direction[:-1])[0]
    return Turnarounds(
        time_s=t[turn + 1],
        level=after[turn].astype(np.int64),
        half_dwell_s=(t[turn + 1] - t[turn]) / 2.0,
        top=direction[turn] > 0,
    )

"""Dwell times at the reading's turning points, from capture-timer edge events.

A turnaround is two consecutive edges of opposite direction: the reading entered a
count and left it back the way it came. Going up then down marks a top dwell at that
count; down then up a bottom dwell. Each top dwell followed by a bottom dwell closes
one cycle with (c_top, 2 w1, c_bot, 2 w2): exactly what the generalised eq. (4)
needs (`rosdrill.analysis.reconstruct_a12`).
"""

from __future__ import annotations

from dataclasses import dataclass

from rosdrill.io.record import EdgeEvents

__all__ = ["DwellCycle", "TurnaroundTracker"]


@dataclass(frozen=True)
class DwellCycle:
    """One completed cycle: top and bottom counts and half dwell times (s)."""

    time_s: float
    counts_top: int
    counts_bottom: int
    w1_s: float
    w2_s: float

    @property
    def a_enc_counts(self) -> int:
        return self.counts_top - self.counts_bottom


class TurnaroundTracker:
    """Feeds on edge events, returns completed dwell cycles."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self._last_time: float | None = None
        self._last_after = 0
        self._last_dir = 0
        self._top: tuple[int, float] | None = None

    def update(self, edges: EdgeEvents) -> list[DwellCycle]:
        done: list[DwellCycle] = []
        for t, after, direction in zip(
            edges.time_s.tolist(), edges.counts_after.tolist(), edges.direction.tolist(), strict=True
        ):
            if self._last_time is not None and direction != self._last_dir:
                level = self._last_after
                half = (t - self._last_time) / 2.0
                if self._last_dir > 0:  # up into `level`, now down out of it: top
                    self._top = (level, half)
                elif self._top is not None:  # down into `level`, now up: bottom closes a cycle
                    done.append(DwellCycle(t, self._top[0], level, self._top[1], half))
                    self._top = None
            self._last_time, self._last_after, self._last_dir = t, int(after), int(direction)
        return done

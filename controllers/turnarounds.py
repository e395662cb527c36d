"""Dwell cycles from capture-timer edge events, as a controller receives them.

A turnaround (`rosdrill.analysis.dwell`) is two consecutive edges of opposite
direction. Each top turnaround followed by a bottom one closes one cycle with
(c_top, w1, c_bot, w2): exactly what the generalised eq. (4) needs
(`rosdrill.analysis.closed_forms.reconstruct_a12`).
"""

from __future__ import annotations

from dataclasses import dataclass

from rosdrill.analysis.dwell import turnarounds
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
    """Feeds on edge events as they come, returns completed dwell cycles.

    The turnarounds are `rosdrill.analysis.dwell.turnarounds` (the descriptors' own
    definition); the last edge of one call is kept, so a turnaround across two control
    periods is found.
    """

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self._last: EdgeEvents | None = None
        self._top: tuple[int, float] | None = None

    def update(self, edges: EdgeEvents) -> list[DwellCycle]:
        if not len(edges):
            return []
        seq = edges if self._last is None else EdgeEvents.concatenate([self._last, edges])
        self._last = EdgeEvents(seq.time_s[-1:], seq.counts_after[-1:], seq.direction[-1:])
        turns = turnarounds(seq)
        done: list[DwellCycle] = []
        for t, level, half, top in zip(
            turns.time_s.tolist(),
            turns.level.tolist(),
            turns.half_dwell_s.tolist(),
            turns.top.tolist(),
            strict=True,
        ):
            if top:
                self._top = (level, half)
            elif self._top is not None:  # a bottom after a top closes a cycle
                done.append(DwellCycle(t, self._top[0], level, self._top[1], half))
                self._top = None
        return done

"""The controller interface of the closed loop.

A controller is sampled: at each control instant t_k the loop calls
``step(t_k, measured_angle_rad, reference_rad, edges)`` and holds the returned
command (volts) until t_{k+1}. ``edges`` holds the encoder edge events (capture-timer
times) that occurred in (t_{k-1}, t_k]. ``reset(context)`` is called once before the
first step with what the loop knows of itself.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from rosdrill.encoder import EdgeEvents

__all__ = ["Controller", "LoopContext"]


@dataclass(frozen=True)
class LoopContext:
    """What a controller may know about the loop it runs in.

    Attributes
    ----------
    control_period_s : sampling period of the controller.
    resolution_rad : encoder resolution delta.
    command_limit_V : amplifier range (symmetric), volts.
    reference_amplitude_rad, reference_frequency_hz : the sinusoidal set-point
        theta_d = A_d sin(2 pi f_d t).
    """

    control_period_s: float
    resolution_rad: float
    command_limit_V: float
    reference_amplitude_rad: float
    reference_frequency_hz: float


@runtime_checkable
class Controller(Protocol):
    """Anything with ``reset`` and ``step`` of these signatures is a controller."""

    def reset(self, context: LoopContext) -> None: ...

    def step(
        self,
        time_s: float,
        measured_angle_rad: float,
        reference_rad: float,
        edges: EdgeEvents,
    ) -> float: ...

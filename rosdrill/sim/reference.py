"""Set-points theta_d(t) for the loop: the operating sine and identification signals.

A reference is a callable of time (s) returning an angle (rad), with the amplitude
and frequency of its main line (what a controller's `LoopContext` reports).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rosdrill.io.errors import InputError

__all__ = ["MultisineReference", "Reference", "SinusoidReference"]


def _finite(field: str, value: float, low: float, strict: bool) -> None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or (value <= low if strict else value < low):
        raise InputError(field, f"a finite number {'>' if strict else '>='} {low:g}", value)


@dataclass(frozen=True)
class SinusoidReference:
    """theta_d(t) = amplitude_rad sin(2 pi frequency_hz t)."""

    amplitude_rad: float
    frequency_hz: float

    def __post_init__(self) -> None:
        _finite("reference.amplitude", self.amplitude_rad, 0.0, strict=False)
        _finite("reference.frequency_hz", self.frequency_hz, 0.0, strict=True)

    def __call__(self, time_s: float) -> float:
        return self.amplitude_rad * math.sin(2.0 * math.pi * self.frequency_hz * time_s)

    def describe(self) -> dict[str, object]:
        return {"kind": "sine", "amplitude_rad": self.amplitude_rad, "frequency_hz": self.frequency_hz}


@dataclass(frozen=True)
class MultisineReference:
    """theta_d(t) = sum_i A_i sin(2 pi f_i t); the main line is ``main`` (an index)."""

    components: tuple[tuple[float, float], ...]  # (amplitude_rad, frequency_hz)
    main: int = 0

    def __post_init__(self) -> None:
        if not self.components:
            raise InputError("reference.components", "at least one (amplitude, frequency) line")
        for amp, freq in self.components:
            _finite("reference.components amplitude", amp, 0.0, strict=False)
            _finite("reference.components frequency_hz", freq, 0.0, strict=True)
        if not 0 <= self.main < len(self.components):
            raise InputError("reference.main", f"an index in [0, {len(self.components)})", self.main)

    @property
    def amplitude_rad(self) -> float:
        return self.components[self.main][0]

    @property
    def frequency_hz(self) -> float:
        return self.components[self.main][1]

    def __call__(self, time_s: float) -> float:
        return sum(a * math.sin(2 * math.pi * f * time_s) for a, f in self.components)

    def describe(self) -> dict[str, object]:
        return {"kind": "multisine", "components": [list(c) for c in self.components], "main": self.main}


Reference = SinusoidReference | MultisineReference

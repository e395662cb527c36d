"""Set-points theta_d(t) for the loop: the operating sine and identification signals.

A reference is a callable of time (s) returning an angle (rad), with the amplitude
and frequency of its main line (what a controller's `LoopContext` reports).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from rosdrill.io.errors import InputError

__all__ = [
    "ChirpReference",
    "MultisineReference",
    "RampedSineReference",
    "Reference",
    "SampledReference",
    "SinusoidReference",
    "StepHoldReference",
]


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
    #: one phase per line (rad), sin(2 pi f_i t + phi_i); empty: all zero
    phases_rad: tuple[float, ...] = ()
    #: raised-cosine fade-in (s): with phases the sum does not start at 0, and a loop
    #: that starts at rest would otherwise see a step
    fade_s: float = 0.0

    def __post_init__(self) -> None:
        if not self.components:
            raise InputError("reference.components", "at least one (amplitude, frequency) line")
        for amp, freq in self.components:
            _finite("reference.components amplitude", amp, 0.0, strict=False)
            _finite("reference.components frequency_hz", freq, 0.0, strict=True)
        if self.phases_rad and len(self.phases_rad) != len(self.components):
            raise InputError(
                "reference.phases", f"one phase per line ({len(self.components)})", len(self.phases_rad)
            )
        _finite("reference.fade_s", self.fade_s, 0.0, strict=False)
        if not 0 <= self.main < len(self.components):
            raise InputError("reference.main", f"an index in [0, {len(self.components)})", self.main)

    @property
    def amplitude_rad(self) -> float:
        return self.components[self.main][0]

    @property
    def frequency_hz(self) -> float:
        return self.components[self.main][1]

    def __call__(self, time_s: float) -> float:
        if not self.phases_rad:
            value = sum(a * math.sin(2 * math.pi * f * time_s) for a, f in self.components)
        else:
            value = sum(
                a * math.sin(2 * math.pi * f * time_s + ph)
                for (a, f), ph in zip(self.components, self.phases_rad, strict=True)
            )
        if 0.0 <= time_s < self.fade_s:
            value *= 0.5 * (1.0 - math.cos(math.pi * time_s / self.fade_s))
        return value

    def describe(self) -> dict[str, object]:
        out: dict[str, object] = {
            "kind": "multisine",
            "components": [list(c) for c in self.components],
            "main": self.main,
        }
        if self.phases_rad:
            out["phases_rad"] = list(self.phases_rad)
        if self.fade_s:
            out["fade_s"] = self.fade_s
        return out


@dataclass(frozen=True)
class ChirpReference:
    """A logarithmic chirp from f0 to f1 over ``duration_s``, then held at f1.

    theta_d(t) = A sin(phi(t)), phi(t) = 2 pi f0 T / ln(f1/f0) ((f1/f0)^(t/T) - 1), so the
    instantaneous frequency phi'(t) / 2 pi = f0 (f1/f0)^(t/T) sweeps each decade in the
    same time. The main line (for a controller's context) is the end frequency.
    """

    amplitude_rad: float
    start_hz: float
    end_hz: float
    duration_s: float

    def __post_init__(self) -> None:
        _finite("reference.amplitude", self.amplitude_rad, 0.0, strict=False)
        _finite("reference.start_hz", self.start_hz, 0.0, strict=True)
        _finite("reference.end_hz", self.end_hz, 0.0, strict=True)
        _finite("reference.duration_s", self.duration_s, 0.0, strict=True)
        if self.end_hz == self.start_hz:
            raise InputError("reference.end_hz", "a frequency other than start_hz", self.end_hz)

    @property
    def frequency_hz(self) -> float:
        return self.end_hz

    def phase_rad(self, time_s: float) -> float:
        k = math.log(self.end_hz / self.start_hz) / self.duration_s
        t = min(time_s, self.duration_s)
        phase = 2 * math.pi * self.start_hz * math.expm1(k * t) / k
        return phase + 2 * math.pi * self.end_hz * max(time_s - self.duration_s, 0.0)

    def __call__(self, time_s: float) -> float:
        return self.amplitude_rad * math.sin(self.phase_rad(time_s))

    def describe(self) -> dict[str, object]:
        return {
            "kind": "chirp",
            "amplitude_rad": self.amplitude_rad,
            "start_hz": self.start_hz,
            "end_hz": self.end_hz,
            "duration_s": self.duration_s,
        }


@dataclass(frozen=True)
class StepHoldReference:
    """Steps between held levels: level i on [i hold_s, (i + 1) hold_s), the last held on.

    Each step is smoothed by a raised-cosine ramp of ``ramp_s`` (0: a true step), so a
    user can choose how hard it kicks the loop. The rest phases are the holds.
    """

    levels_rad: tuple[float, ...]
    hold_s: float
    ramp_s: float = 0.0

    def __post_init__(self) -> None:
        if not self.levels_rad:
            raise InputError("reference.levels", "at least one level")
        for v in self.levels_rad:
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            if not ok:
                raise InputError("reference.levels", "finite angles (rad)", v)
        _finite("reference.hold_s", self.hold_s, 0.0, strict=True)
        _finite("reference.ramp_s", self.ramp_s, 0.0, strict=False)
        if self.ramp_s >= self.hold_s:
            raise InputError(
                "reference.ramp_s", f"a ramp shorter than the hold ({self.hold_s:g} s)", self.ramp_s
            )

    @property
    def amplitude_rad(self) -> float:
        return max(abs(v) for v in self.levels_rad)

    @property
    def frequency_hz(self) -> float:
        return 1.0 / (2.0 * self.hold_s)

    def __call__(self, time_s: float) -> float:
        i = min(max(int(math.floor(time_s / self.hold_s)), 0), len(self.levels_rad) - 1)
        level = self.levels_rad[i]
        if i == 0 or self.ramp_s == 0.0:
            return level
        into = time_s - i * self.hold_s
        if into >= self.ramp_s:
            return level
        before = self.levels_rad[i - 1]
        return before + (level - before) * 0.5 * (1.0 - math.cos(math.pi * into / self.ramp_s))

    def describe(self) -> dict[str, object]:
        return {
            "kind": "step-hold",
            "levels_rad": list(self.levels_rad),
            "hold_s": self.hold_s,
            "ramp_s": self.ramp_s,
        }


@dataclass(frozen=True)
class RampedSineReference:
    """The operating sine with an amplitude ramp: A(t) sin(2 pi f t), A linear from
    ``start_amplitude_rad`` to ``end_amplitude_rad`` over ``duration_s``, then held."""

    start_amplitude_rad: float
    end_amplitude_rad: float
    frequency_hz: float
    duration_s: float

    def __post_init__(self) -> None:
        _finite("reference.start_amplitude", self.start_amplitude_rad, 0.0, strict=False)
        _finite("reference.end_amplitude", self.end_amplitude_rad, 0.0, strict=False)
        _finite("reference.frequency_hz", self.frequency_hz, 0.0, strict=True)
        _finite("reference.duration_s", self.duration_s, 0.0, strict=True)

    @property
    def amplitude_rad(self) -> float:
        return self.end_amplitude_rad

    def __call__(self, time_s: float) -> float:
        share = min(max(time_s / self.duration_s, 0.0), 1.0)
        amp = self.start_amplitude_rad + (self.end_amplitude_rad - self.start_amplitude_rad) * share
        return amp * math.sin(2.0 * math.pi * self.frequency_hz * time_s)

    def describe(self) -> dict[str, object]:
        return {
            "kind": "ramped-sine",
            "start_amplitude_rad": self.start_amplitude_rad,
            "end_amplitude_rad": self.end_amplitude_rad,
            "frequency_hz": self.frequency_hz,
            "duration_s": self.duration_s,
        }


class SampledReference:
    """The run's recorded reference at the control instants (held between them)."""

    def __init__(self, values: Any, period_s: float, description: dict[str, Any] | None = None) -> None:
        description = description or {}
        self.values, self.period_s = values, period_s
        self.amplitude_rad = float(
            description.get("amplitude_rad", np.max(np.abs(values)) if len(values) else 0.0)
        )
        self.frequency_hz = float(description.get("frequency_hz", 0.0))

    def describe(self) -> dict[str, object]:
        return {"kind": "sampled", "samples": len(self.values), "period_s": self.period_s}

    def __call__(self, t: float) -> float:
        k = min(max(int(round(t / self.period_s)), 0), len(self.values) - 1)
        return float(self.values[k])


Reference = (
    SinusoidReference
    | MultisineReference
    | ChirpReference
    | StepHoldReference
    | RampedSineReference
    | SampledReference
)

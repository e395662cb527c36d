"""An identification trajectory for an encoder-only calibration (issue 14): ``rosdrill excite``.

A multisine reference, sum_i A_i sin(2 pi f_i t + phi_i), with lines log-spaced over
[f_min, f_max] on the run's frequency grid (whole periods in the run), chosen so that
the library's linear parameters can be told apart from the encoder:

- every line asks the drill for the same share of the inertial torque
  (A_i proportional to 1 / f_i^2 above the friction corner), then the whole is scaled
  so the command the nominal model needs, (J q'' + b q' + F_c sign q') / K_t, stays
  within ``max_volts`` and the stroke within ``stroke_rad`` (at least
  `MIN_STROKE_COUNTS` counts: the edges are the only measurement);
- the phases are drawn (seeded) and the draw with the smallest condition number of
  the column-scaled regressor is kept. The regressor holds, sampled on the trajectory,
  the columns of inertia (q''), viscous damping (q'), Coulomb friction (sign q'), a
  torque bias (1), a torsional stiffness (q), an asymmetric viscous friction (the
  positive half of q'; its Coulomb half, (1 + sign q') / 2, is the bias and the Coulomb
  column together on any trajectory) and a Stribeck term (sign q' exp(-(q'/v_s)^2), v_s at a
  tenth of the peak speed): the inverse dynamic model's columns, so its condition
  number is the one the calibration meets.

The condition number of a single 500 Hz sine is reported beside it: there the inertia
and stiffness columns are collinear (q'' = -w^2 q).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rosdrill.io.errors import InputError

__all__ = ["Excitation", "MIN_STROKE_COUNTS", "condition_number", "design"]

F64 = NDArray[np.float64]
MIN_STROKE_COUNTS = 8
#: each line's amplitude at least (counts), where the limits allow
LINE_COUNTS = 1.5
#: peak speed (rad/s) at most: the counts may change by one per sample at 20 kHz up to
#: 31 rad/s; half of that
MAX_SPEED_RAD_S = 15.0
COLUMNS = (
    "inertia",
    "viscous_damping",
    "coulomb_friction",
    "torque_bias",
    "torsional_stiffness",
    "asymmetric_viscous",
    "stribeck_friction",
)


def _regressor(q: F64, qd: F64, qdd: F64) -> F64:
    s = np.sign(qd)
    vs = 0.1 * max(float(np.max(np.abs(qd))), 1e-12)
    cols = [qdd, qd, s, np.ones_like(q), q, np.maximum(qd, 0.0), s * np.exp(-((qd / vs) ** 2))]
    return np.column_stack(cols)


def condition_number(q: F64, qd: F64, qdd: F64) -> float:
    """Condition number of the regressor with unit-norm columns (see the module)."""
    w = _regressor(q, qd, qdd)
    norms = np.linalg.norm(w, axis=0)
    if np.any(norms == 0):
        return math.inf
    s = np.linalg.svd(w / norms, compute_uv=False)
    return float(s[0] / s[-1]) if s[-1] > 0 else math.inf


@dataclass
class Excitation:
    """A designed multisine and what it reaches."""

    components: list[tuple[float, float]]  # (amplitude_rad, frequency_hz)
    phases_rad: list[float]
    fade_s: float
    duration_s: float
    sample_rate_hz: float
    condition: float
    single_sine_condition: float
    peak_command_V: float
    stroke_rad: float
    peak_speed_rad_s: float
    counts_per_rev: int
    draws: int
    notes: list[str] = field(default_factory=list)

    def trajectory(self) -> tuple[F64, F64, F64, F64]:
        t = np.arange(int(round(self.duration_s * self.sample_rate_hz))) / self.sample_rate_hz
        return (t, *_signals(t, self.components, self.phases_rad, self.fade_s))

    def toml(self) -> str:
        comps = ", ".join(f"[{math.degrees(a):.6g}, {f:.6g}]" for a, f in self.components)
        phases = ", ".join(f"{math.degrees(p):.6g}" for p in self.phases_rad)
        return (
            "[reference]\n"
            'kind = "multisine"\n'
            f"components = [{comps}]   # [amplitude_deg, frequency_hz]\n"
            f"phases_deg = [{phases}]\n"
            f"fade_s = {self.fade_s:g}\n"
            "[loop]\n"
            f"duration_s = {self.duration_s:g}\n"
        )

    def public(self) -> dict[str, Any]:
        return {
            "components_deg_hz": [[math.degrees(a), f] for a, f in self.components],
            "phases_deg": [math.degrees(p) for p in self.phases_rad],
            "fade_s": self.fade_s,
            "duration_s": self.duration_s,
            "condition_number": self.condition,
            "single_sine_condition_number": self.single_sine_condition,
            "peak_command_V": self.peak_command_V,
            "stroke_deg": math.degrees(self.stroke_rad),
            "stroke_counts": self.stroke_rad / (2 * math.pi / self.counts_per_rev),
            "peak_speed_rad_s": self.peak_speed_rad_s,
            "draws": self.draws,
            "notes": self.notes,
        }


def _signals(
    t: F64, comps: list[tuple[float, float]], phases: list[float], fade_s: float
) -> tuple[F64, F64, F64]:
    q, qd, qdd = np.zeros_like(t), np.zeros_like(t), np.zeros_like(t)
    for (a, f), ph in zip(comps, phases, strict=True):
        w = 2 * math.pi * f
        q += a * np.sin(w * t + ph)
        qd += a * w * np.cos(w * t + ph)
        qdd -= a * w * w * np.sin(w * t + ph)
    if fade_s > 0:  # raised-cosine fade-in (MultisineReference's): product rule
        inside = t < fade_s
        x = np.pi * t[inside] / fade_s
        g, gd, gdd = (
            0.5 * (1 - np.cos(x)),
            0.5 * np.sin(x) * np.pi / fade_s,
            0.5 * np.cos(x) * (np.pi / fade_s) ** 2,
        )
        q0, qd0, qdd0 = q[inside].copy(), qd[inside].copy(), qdd[inside].copy()
        q[inside] = g * q0
        qd[inside] = gd * q0 + g * qd0
        qdd[inside] = gdd * q0 + 2 * gd * qd0 + g * qdd0
    return q, qd, qdd


def _check(name: str, value: float, lo: float, hi: float, unit: str) -> None:
    if not (math.isfinite(value) and lo < value <= hi):
        raise InputError(name, f"a number in ({lo:g}, {hi:g}] {unit}", value)


def design(
    inertia_kg_m2: float,
    viscous_Nm_s_per_rad: float,
    coulomb_Nm: float,
    torque_per_volt_Nm_per_V: float,
    *,
    counts_per_rev: int = 4000,
    max_volts: float = 10.0,
    stroke_rad: float = math.radians(2.0),
    f_min_hz: float = 20.0,
    f_max_hz: float = 600.0,
    lines: int = 8,
    duration_s: float = 2.0,
    sample_rate_hz: float = 20_000.0,
    draws: int = 64,
    seed: int = 0,
) -> Excitation:
    """The multisine of the module for the nominal model given (SI)."""
    _check("--max-volts", max_volts, 0.0, 10.0, "V")
    delta = 2 * math.pi / counts_per_rev
    _check("--stroke-deg", stroke_rad, MIN_STROKE_COUNTS * delta, math.pi, "rad (as degrees at the edge)")
    _check("--f-min", f_min_hz, 0.0, 0.25 * sample_rate_hz, "Hz")
    _check("--f-max", f_max_hz, f_min_hz, 0.25 * sample_rate_hz, "Hz")
    if not (isinstance(lines, int) and 2 <= lines <= 64):
        raise InputError("--lines", "an integer in [2, 64]", lines)
    if not (
        math.isfinite(duration_s) and 10.0 / f_min_hz <= duration_s <= 60.0
    ):  # 10 periods of the lowest line
        raise InputError("--duration-s", f"a length in [{10.0 / f_min_hz:g}, 60] s", duration_s)
    for name, v in (("inertia", inertia_kg_m2), ("torque_per_volt", torque_per_volt_Nm_per_V)):
        if not (math.isfinite(v) and v > 0):
            raise InputError(f"plant.{name}", "a finite number > 0", v)
    df = 1.0 / duration_s
    freqs = np.unique(np.round(np.geomspace(f_min_hz, f_max_hz, lines) / df) * df)
    notes = []
    if len(freqs) < lines:
        notes.append(f"{lines - len(freqs)} lines fell on the same bin of the {df:g} Hz grid")
    corner = max(viscous_Nm_s_per_rad / (2 * math.pi * inertia_kg_m2), f_min_hz)
    shape = 1.0 / np.maximum(freqs, corner) ** 2
    rng = np.random.default_rng(seed)
    t = np.arange(int(round(duration_s * sample_rate_hz))) / sample_rate_hz
    fade = min(0.05, 2.0 / f_min_hz)
    best: tuple[float, list[float], F64, float, float, float] | None = None
    friction_V = coulomb_Nm / torque_per_volt_Nm_per_V
    room = max_volts - friction_V
    if room <= 0:
        raise InputError(
            "--max-volts",
            f"more than the Coulomb friction's {friction_V:.3g} V (the drill would not move)",
            max_volts,
        )

    def limited(amps: F64, phases: list[float]) -> tuple[F64, F64, F64, F64, float]:
        """The largest multiple of amps within the command, stroke and speed limits."""
        q, qd, qdd = _signals(
            t, [(float(a), float(f)) for a, f in zip(amps, freqs, strict=True)], phases, fade
        )
        u = (inertia_kg_m2 * qdd + viscous_Nm_s_per_rad * qd) / torque_per_volt_Nm_per_V
        k = min(
            room / float(np.max(np.abs(u))),
            0.5 * stroke_rad / float(np.max(np.abs(q))),
            MAX_SPEED_RAD_S / float(np.max(np.abs(qd))),
        )
        return k * q, k * qd, k * qdd, k * u, k

    for _ in range(draws):
        phases = list(rng.uniform(0, 2 * math.pi, len(freqs)))
        # equal inertial torque per line, then every line raised to LINE_COUNTS of
        # amplitude (a line below a count is invisible to the encoder), then the
        # whole scaled into the limits again
        *_, k = limited(shape, phases)
        amps = np.maximum(k * shape, LINE_COUNTS * delta)
        *_, k2 = limited(amps, phases)
        amps = amps * min(k2, 1.0)
        q, qd, qdd = _signals(
            t, [(float(a), float(f)) for a, f in zip(amps, freqs, strict=True)], phases, fade
        )
        u = (inertia_kg_m2 * qdd + viscous_Nm_s_per_rad * qd) / torque_per_volt_Nm_per_V
        c = condition_number(q, qd, qdd)
        if best is None or c < best[0]:
            peak_u = float(np.max(np.abs(u + friction_V * np.sign(qd))))
            best = (c, phases, amps, peak_u, float(np.ptp(q)), float(np.max(np.abs(qd))))
    assert best is not None
    c, phases, amps, peak_u, stroke, speed = best
    if float(np.min(amps)) < 0.99 * LINE_COUNTS * delta:
        notes.append(
            f"the limits hold the highest lines below {LINE_COUNTS:g} counts of amplitude "
            f"(smallest {float(np.min(amps)) / delta:.2f}): the encoder sees them only as dwell-time changes"
        )
    if stroke < MIN_STROKE_COUNTS * delta:
        notes.append(
            f"the stroke reaches {stroke / delta:.1f} counts only (the command limit binds): the edges say "
            "little; raise --max-volts or lower --f-max"
        )
    w = 2 * math.pi * 500.0
    ts = t[: int(sample_rate_hz * 0.2)]
    single = condition_number(
        1e-3 * np.sin(w * ts), 1e-3 * w * np.cos(w * ts), -1e-3 * w * w * np.sin(w * ts)
    )
    return Excitation(
        [(float(a), float(f)) for a, f in zip(amps, freqs, strict=True)],
        [float(p) for p in phases],
        fade,
        duration_s,
        sample_rate_hz,
        c,
        single,
        peak_u,
        stroke,
        speed,
        counts_per_rev,
        draws,
        notes,
    )

"""What an effect is, for calibration and for simulation (the classes: `rosdrill.identify.library`).

Every effect enters the inverse dynamic model (IDIM)

    kt u_eff(t) = J q'' + b q' + Fc sign(q') + sum_effects columns . coefficients

in one of three ways:

- ``torque``: it adds regressor columns (functions of the measured motion or of time),
  linear in its coefficients, possibly with one nonlinear parameter found by a
  bounded 1-D search (a Stribeck velocity, a cogging period, a disturbance frequency);
- ``input``: it changes the torque the command produces (a transport delay, a
  first-order lag, a clip), with one nonlinear parameter;
- ``encoder``: it changes how the counts follow the angle (hysteresis), fitted on the
  counts against the reference angle, not on the torque.

Each class also says how to read its parameters from the fitted coefficients (SI),
how it acts in simulation (`Effect.block`: a joint term or a command stage on the loop,
`rosdrill.sim.blocks`), and what its signature is: the signal a person would plot the residual
against to see it.

Columns with the same key are shared: the constant column of `TorqueBias` and of
`TorsionalStiffness` (its neutral angle) is one column, so the two are not separable
on their own; the report says so.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
#: inner column sets a run's `Signals` keeps for windowed effects
GATED_MEMO_SIZE = 8
#: fewest nonzero residual samples a line (a cogging's period, a disturbance's
#: frequency) is located from; fewer: a window at rest throughout
MIN_LINE_SAMPLES = 10

__all__ = ["Effect", "Gated", "InputEffect", "JointTermOf", "OneColumn", "Signals", "describe_units"]


@dataclass
class Signals:
    """Full-rate signals of a run: position (filtered), its derivatives, the command."""

    t: F64
    q: F64
    qd: F64
    qdd: F64
    u: F64  # command, V (held over each sample)
    dt: float
    torque_per_volt: float
    joint: str  # "hinge" or "slide"
    stroke: float  # peak-to-peak of q
    speed_scale: float  # typical |q'| (90th percentile)
    #: average discontinuous functions of q' over each sample interval (True for the
    #: rosdrill recipe; the published EMPS recipe samples them at the instants)
    interval_average: bool = False
    #: the encoder's resolution where the run has counts (rad or m), else None
    encoder_resolution: float | None = None
    #: the velocity the nonlinear (friction) columns are functions of, where it differs
    #: from qd (filtered at a higher cut-off: `rosdrill.identify.signals.Processed`)
    qd_nonlinear: F64 | None = None
    #: full-rate columns of effects tried in many windows (`Gated.columns`), a few kept
    memo: OrderedDict[Any, dict[str, F64]] = field(default_factory=OrderedDict, repr=False, compare=False)

    def of_speed(self, fn: Any) -> F64:
        """fn(q') at the samples, or its mean over each sample interval.

        A friction law jumps where q' changes sign, between two samples; sampled at the
        instants the jump lands up to half a sample off, an error of up to 2 F T_s per
        reversal that the decimation filter does not remove. The interval mean (8
        sub-samples, q' interpolated linearly) is what the filtered torque sees.
        """
        v = self.qd if self.qd_nonlinear is None else self.qd_nonlinear
        if not self.interval_average:
            return np.asarray(fn(v), dtype=np.float64)
        k = 8
        n = len(v)
        offsets = (np.arange(k) + 0.5) / k - 0.5  # sub-sample positions in (-1/2, 1/2)
        idx = np.arange(n)[:, None] + offsets[None, :]
        fine = np.interp(idx.ravel(), np.arange(n), v)
        return np.asarray(fn(fine), dtype=np.float64).reshape(n, k).mean(axis=1)


class Effect:
    """Base class: an effect with regressor columns and/or an input transform."""

    name: ClassVar[str] = ""
    kind: ClassVar[str] = "torque"
    #: nonlinear parameter: (name, unit) or None
    nonlinear: ClassVar[tuple[str, str] | None] = None
    #: effects that must be in the model first (this one is defined relative to them)
    requires: ClassVar[tuple[str, ...]] = ()
    #: number of parameters (linear coefficients + nonlinear), for parsimony
    n_params: ClassVar[int] = 1
    doc_signature: ClassVar[str] = ""
    #: the regressor column whose coefficient is this effect's one parameter (its
    #: standard deviation is the parameter's), or None
    std_column: ClassVar[str | None] = None
    #: input effects: order in the regression's command chain (a clip before the hold
    #: or lag, a delay after; the hold alignment of a held command sits at 1)
    regression_order: ClassVar[int] = 0
    #: an input effect whose transform replaces the hold alignment (a lag's exact
    #: response to the held command)
    replaces_hold_alignment: ClassVar[bool] = False
    #: a nonlinear parameter first located from the residual's spectrum (`refine_bounds`)
    refines_from_residual: ClassVar[bool] = False

    def initial_nonlinear(self, sig: Signals) -> float:
        """Where the search of the nonlinear parameter starts (the low bound)."""
        return self.bounds(sig)[0]

    def refine_bounds(
        self,
        residual: F64,
        dt: float,
        lo: float,
        hi: float,
        exclude: list[float],
        position: F64 | None = None,
        barred: list[tuple[float, float]] | None = None,
    ) -> tuple[float, float, bool]:
        """Narrower search bounds from the residual of the model without this effect."""
        return lo, hi, False

    def apply_to_spec(
        self, spec: Any, joint: Any, params: dict[str, float] | None, units: dict[str, str]
    ) -> bool:
        """Write the fitted effect into the MJCF (an `mujoco.MjSpec`); ``params`` None:
        the fitted model lacks it, so its neutral value is written. False where the MJCF
        cannot express it (the effect is then kept in the report only)."""
        return False

    def bounds(self, sig: Signals) -> tuple[float, float, bool]:
        """(lo, hi, log-scale) of the nonlinear parameter on this data."""
        raise NotImplementedError

    def excluded(self, sig: Signals) -> list[tuple[float, float]]:
        """Intervals of the nonlinear parameter the search must not land in."""
        return []

    def applicable(self, sig: Signals) -> bool:
        """Whether this run can identify the effect at all (a cogging period needs a
        stroke that covers it); a candidate that is not is not tried."""
        return True

    def physical(self, coef: dict[str, float], nl: float | None) -> bool:
        """Whether fitted coefficients describe the effect physically (a Stribeck rise
        above Coulomb is >= 0, a spring's stiffness >= 0); an unphysical fit is a
        look-alike of something else and is not added."""
        return True

    def columns(self, sig: Signals, nl: float | None) -> dict[str, F64]:
        return {}

    def apply_input(self, u: F64, sig: Signals, nl: float) -> F64:
        return u

    def parameters(self, coef: dict[str, float], nl: float | None, units: dict[str, str]) -> dict[str, float]:
        return {}

    def signature(self, sig: Signals) -> F64:
        """The signal to plot the residual against (same length as sig.t)."""
        return np.zeros_like(sig.t)

    # -- simulation: the effect as a block on the loop (`rosdrill.sim.blocks`) ----------
    #: where the effect acts in simulation: "joint" (a torque or a friction level),
    #: "command" (a stage between controller and amplifier), "encoder", or "" (none:
    #: the nominal terms, which are the MJCF's own)
    acts_on: ClassVar[str] = ""
    #: order of command stages between controller and amplifier (lower first)
    stage_order: ClassVar[int] = 0

    def torque(self, q: Any, qd: Any, t: float, p: dict[str, Any]) -> Any:
        """Torque the effect applies to the joint (vectorised over drills)."""
        return 0.0

    def friction_level(self, qd: Any, p: dict[str, Any]) -> Any:
        """Extra dry-friction level (>= 0 added to F_c) at speed qd; the simulator's
        friction constraint then does the switching, as for F_c itself."""
        return 0.0

    def stage(self, p: dict[str, Any]) -> Any:
        """The command stage of an effect that acts on the command."""
        raise NotImplementedError

    def block(self, p: dict[str, Any]) -> Any:
        """This effect with parameters ``p`` (scalars or one per drill) as a loop block."""
        if self.acts_on == "command":
            return self.stage(p)
        if self.acts_on == "joint":
            return JointTermOf(self, p)
        raise ValueError(f"{self.name} is not simulated as a loop block")


class OneColumn(Effect):
    """An effect that is one regressor column times one coefficient (its parameter).

    ``std_column`` names the column; ``parameter`` is the parameter's name, a template
    filled from the joint's units (`describe_units`).
    """

    parameter: ClassVar[str] = ""

    def values(self, sig: Signals) -> F64:
        raise NotImplementedError

    def columns(self, sig: Signals, nl: float | None) -> dict[str, F64]:
        assert self.std_column is not None
        return {self.std_column: self.values(sig)}

    def parameters(self, coef: dict[str, float], nl: float | None, units: dict[str, str]) -> dict[str, float]:
        assert self.std_column is not None
        return {self.parameter.format(**units): coef[self.std_column]}

    def signature(self, sig: Signals) -> F64:
        return self.values(sig)


class InputEffect(Effect):
    """An effect on the command (a delay, a lag, a clip): one nonlinear parameter, no
    regressor column; simulated as a command stage. ``parameter`` names the parameter."""

    kind = "input"
    acts_on = "command"
    parameter: ClassVar[str] = ""

    def parameters(self, coef: dict[str, float], nl: float | None, units: dict[str, str]) -> dict[str, float]:
        return {self.parameter: float(nl or 0.0)}

    def signature(self, sig: Signals) -> F64:
        """The command's rate of change: what a delay or a lag leaves in the residual."""
        return np.gradient(sig.u, sig.dt) * sig.dt


class JointTermOf:
    """An effect's torque and friction level as a `rosdrill.sim.blocks.JointTerm`."""

    def __init__(self, effect: Effect, params: dict[str, Any]) -> None:
        self.effect = effect
        self.params = {k: np.asarray(v, dtype=np.float64) for k, v in params.items()}
        self._by_chunk: dict[tuple[int, int], dict[str, Any]] = {}

    def _of(self, sl: slice) -> dict[str, Any]:
        key = (sl.start, sl.stop)
        if key not in self._by_chunk:
            self._by_chunk[key] = {k: (float(v) if v.ndim == 0 else v[sl]) for k, v in self.params.items()}
        return self._by_chunk[key]

    def torque(self, q: Any, qd: Any, t: float, sl: slice) -> Any:
        return self.effect.torque(q, qd, t, self._of(sl))

    def friction_level(self, qd: Any, sl: slice) -> Any:
        return self.effect.friction_level(qd, self._of(sl))


def describe_units(joint: str) -> dict[str, str]:
    if joint == "slide":
        return {
            "inertia": "mass_kg",
            "viscous": "viscous_N_s_per_m",
            "coulomb": "coulomb_N",
            "torque": "N",
            "stiffness": "N_per_m",
            "position": "m",
            "speed": "m_s",
        }
    return {
        "inertia": "inertia_kg_m2",
        "viscous": "viscous_Nm_s_per_rad",
        "coulomb": "coulomb_Nm",
        "torque": "Nm",
        "stiffness": "Nm_per_rad",
        "position": "rad",
        "speed": "rad_s",
    }


class Gated(Effect):
    """An effect of the library present only for start_s <= t < end_s (a load put on part
    way through a run, a clip reached in one phase): the inner effect's columns times
    the window, or its input transform inside the window and the plain command outside.
    Its coefficients carry a suffix; `parameters` reports the inner effect's plus the
    window's two ends."""

    def __init__(self, inner: Effect, start_s: float, end_s: float) -> None:
        self.inner, self.start_s, self.end_s = inner, float(start_s), float(end_s)
        self.name = inner.name  # type: ignore[misc]
        self.kind = inner.kind  # type: ignore[misc]
        self.nonlinear = inner.nonlinear  # type: ignore[misc]
        self.requires = inner.requires  # type: ignore[misc]
        self.n_params = inner.n_params + 2  # type: ignore[misc]
        self.regression_order = inner.regression_order  # type: ignore[misc]
        self.replaces_hold_alignment = inner.replaces_hold_alignment  # type: ignore[misc]
        self.refines_from_residual = inner.refines_from_residual  # type: ignore[misc]
        self.std_column = None  # type: ignore[misc]
        self.suffix = f"@{self.start_s:.6g}-{self.end_s:.6g}"

    def window(self, t: F64) -> F64:
        return ((t >= self.start_s) & (t < self.end_s)).astype(np.float64)

    def initial_nonlinear(self, sig: Signals) -> float:
        return self.inner.initial_nonlinear(sig)

    def bounds(self, sig: Signals) -> tuple[float, float, bool]:
        return self.inner.bounds(sig)

    def excluded(self, sig: Signals) -> list[tuple[float, float]]:
        return self.inner.excluded(sig)

    def applicable(self, sig: Signals) -> bool:
        return self.inner.applicable(sig)

    def refine_bounds(self, *args: Any, **kwargs: Any) -> tuple[float, float, bool]:
        return self.inner.refine_bounds(*args, **kwargs)

    def columns(self, sig: Signals, nl: float | None) -> dict[str, F64]:
        # the inner columns do not depend on the window, which a search moves many times
        key = (type(self.inner).__name__, self.inner.name, nl)
        inner = sig.memo.get(key)
        if inner is None:
            inner = sig.memo[key] = self.inner.columns(sig, nl)
            if len(sig.memo) > GATED_MEMO_SIZE:
                sig.memo.popitem(last=False)
        else:
            sig.memo.move_to_end(key)
        w = self.window(sig.t)
        return {k + self.suffix: v * w for k, v in inner.items()}

    def _inner_coef(self, coef: dict[str, float]) -> dict[str, float]:
        out = {k: v for k, v in coef.items() if "@" not in k}
        out.update({k[: -len(self.suffix)]: v for k, v in coef.items() if k.endswith(self.suffix)})
        return out

    def parameters(self, coef: dict[str, float], nl: float | None, units: dict[str, str]) -> dict[str, float]:
        out = self.inner.parameters(self._inner_coef(coef), nl, units)
        out[f"{self.name}_start_s"] = self.start_s
        out[f"{self.name}_end_s"] = self.end_s
        return out

    def physical(self, coef: dict[str, float], nl: float | None) -> bool:
        return self.inner.physical(self._inner_coef(coef), nl)

    def apply_input(self, u: F64, sig: Signals, nl: float) -> F64:
        inside = self.window(sig.t) > 0
        return np.where(inside, self.inner.apply_input(u, sig, nl), u)

    def signature(self, sig: Signals) -> F64:
        return self.inner.signature(sig) * self.window(sig.t)

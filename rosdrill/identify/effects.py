"""The library of candidate effects for calibration, one small class each.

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

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]

__all__ = ["EFFECTS", "Effect", "Signals", "library"]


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

    def of_speed(self, fn: Any) -> F64:
        """fn(q') at the samples, or its mean over each sample interval.

        A friction law jumps where q' changes sign, between two samples; sampled at the
        instants the jump lands up to half a sample off, an error of up to 2 F T_s per
        reversal that the decimation filter does not remove. The interval mean (8
        sub-samples, q' interpolated linearly) is what the filtered torque sees.
        """
        if not self.interval_average:
            return np.asarray(fn(self.qd), dtype=np.float64)
        k = 8
        n = len(self.qd)
        offsets = (np.arange(k) + 0.5) / k - 0.5  # sub-sample positions in (-1/2, 1/2)
        idx = np.arange(n)[:, None] + offsets[None, :]
        fine = np.interp(idx.ravel(), np.arange(n), self.qd)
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
        self, residual: F64, dt: float, lo: float, hi: float, exclude: list[float]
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


def _per_drill(value: Any, n: int) -> NDArray[np.float64]:
    return np.array(np.broadcast_to(np.asarray(value, dtype=np.float64), (n,)))


class DelayStage:
    """u(t - tau), tau a whole number of physics steps (a ring buffer per drill)."""

    def __init__(self, delay_s: Any) -> None:
        self.delay_s = delay_s

    def reset(self, n: int, timestep_s: float) -> None:
        self.steps = np.round(_per_drill(self.delay_s, n) / timestep_s).astype(np.int64)
        self.buffer = np.zeros((n, int(self.steps.max()) + 1))
        self.position: dict[int, int] = {}

    def apply(self, command_V: Any, sl: slice) -> Any:
        length = self.buffer.shape[1]
        p = self.position.get(sl.start, 0)
        self.buffer[sl, p] = command_V
        rows = np.arange(sl.start, sl.stop)
        self.position[sl.start] = (p + 1) % length
        return self.buffer[rows, (p - self.steps[sl]) % length]


class ClipStage:
    """The amplifier's clip at +-level."""

    def __init__(self, level_V: Any) -> None:
        self.level_V = level_V

    def reset(self, n: int, timestep_s: float) -> None:
        self.level = _per_drill(self.level_V, n)

    def apply(self, command_V: Any, sl: slice) -> Any:
        level = self.level[sl]
        return np.minimum(np.maximum(command_V, -level), level)


class LagStage:
    """First-order lag tau x' + x = u, exact over each held physics step.

    The amplifier sees the lag's mean over the step (what a held control must be), and
    the state moves to the lag's end value.
    """

    def __init__(self, time_constant_s: Any) -> None:
        self.time_constant_s = time_constant_s

    def reset(self, n: int, timestep_s: float) -> None:
        self.tau = _per_drill(self.time_constant_s, n)
        self.h = timestep_s
        self.decay = np.array([math.exp(-timestep_s / x) for x in self.tau])
        self.state = np.zeros(n)

    def apply(self, command_V: Any, sl: slice) -> Any:
        state, decay, tau = self.state[sl], self.decay[sl], self.tau[sl]
        mean = command_V + (state - command_V) * tau / self.h * (1.0 - decay)
        self.state[sl] = command_V + (state - command_V) * decay
        return mean


class Inertia(Effect):
    name = "inertia"
    doc_signature = "acceleration"
    std_column = "qdd"

    def apply_to_spec(
        self, spec: Any, joint: Any, params: dict[str, float] | None, units: dict[str, str]
    ) -> bool:
        """Every body's mass and inertia and the joint armature scaled by one factor, so
        the joint-space inertia is the fitted one and the mass distribution keeps its shape."""
        import mujoco

        model = spec.compile()
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        full = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, full)
        dof = int(model.jnt_dofadr[model.joint(joint.name).id])
        if params is None:
            return True  # the asset's inertia stands
        scale = params[units["inertia"]] / full[dof, dof]
        for body in spec.bodies[1:]:
            body.mass = body.mass * scale
            body.inertia = np.asarray(body.inertia) * scale
        for j in spec.joints:
            j.armature = j.armature * scale
        return True

    def columns(self, sig: Signals, nl: float | None) -> dict[str, F64]:
        return {"qdd": sig.qdd}

    def parameters(self, coef: dict[str, float], nl: float | None, units: dict[str, str]) -> dict[str, float]:
        return {units["inertia"]: coef["qdd"]}

    def signature(self, sig: Signals) -> F64:
        return sig.qdd


class ViscousDamping(Effect):
    name = "viscous_damping"
    doc_signature = "velocity"
    std_column = "qd"

    def apply_to_spec(
        self, spec: Any, joint: Any, params: dict[str, float] | None, units: dict[str, str]
    ) -> bool:
        value = 0.0 if params is None else params[units["viscous"]]
        joint.damping = [value, 0.0, 0.0]  # MuJoCo 4: (linear, 0, 0)
        return True

    def columns(self, sig: Signals, nl: float | None) -> dict[str, F64]:
        return {"qd": sig.qd}

    def parameters(self, coef: dict[str, float], nl: float | None, units: dict[str, str]) -> dict[str, float]:
        return {units["viscous"]: coef["qd"]}

    def signature(self, sig: Signals) -> F64:
        return sig.qd


class CoulombFriction(Effect):
    name = "coulomb_friction"
    doc_signature = "sign of velocity"
    std_column = "sign_qd"

    def apply_to_spec(
        self, spec: Any, joint: Any, params: dict[str, float] | None, units: dict[str, str]
    ) -> bool:
        joint.frictionloss = 0.0 if params is None else max(params[units["coulomb"]], 0.0)
        return True

    def columns(self, sig: Signals, nl: float | None) -> dict[str, F64]:
        return {"sign_qd": sig.of_speed(np.sign)}

    def parameters(self, coef: dict[str, float], nl: float | None, units: dict[str, str]) -> dict[str, float]:
        return {units["coulomb"]: coef["sign_qd"]}

    def signature(self, sig: Signals) -> F64:
        return np.sign(sig.qd)


class TorqueBias(Effect):
    """A constant torque (gravity imbalance, amplifier offset)."""

    name = "torque_bias"
    doc_signature = "constant (mean of the residual)"
    std_column = "const"

    def apply_to_spec(
        self, spec: Any, joint: Any, params: dict[str, float] | None, units: dict[str, str]
    ) -> bool:
        """A constant generalized force: an affine-bias actuator whose control does nothing."""
        import mujoco

        for a in list(spec.actuators):  # the asset's own offset is replaced by the fitted one
            if a.name in ("torque_bias", "force_offset"):
                spec.delete(a)
        if params is None:
            return True
        bias = params[f"torque_bias_{units['torque']}"]
        act = spec.add_actuator()
        act.name = "torque_bias"
        act.target = joint.name
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.gainprm[0] = 0.0
        act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        act.biasprm[:3] = [-bias, 0.0, 0.0]
        return True

    def columns(self, sig: Signals, nl: float | None) -> dict[str, F64]:
        return {"const": np.ones_like(sig.t)}

    def parameters(self, coef: dict[str, float], nl: float | None, units: dict[str, str]) -> dict[str, float]:
        return {f"torque_bias_{units['torque']}": coef["const"]}

    def signature(self, sig: Signals) -> F64:
        return np.ones_like(sig.t)

    acts_on = "joint"

    def torque(self, q: Any, qd: Any, t: float, p: dict[str, Any]) -> Any:
        return -p["torque_bias"]  # the motor must supply it: the joint sees -bias


class TorsionalStiffness(Effect):
    """A spring to a neutral angle: k (q - q0)."""

    name = "torsional_stiffness"
    n_params = 2
    doc_signature = "position"

    def apply_to_spec(
        self, spec: Any, joint: Any, params: dict[str, float] | None, units: dict[str, str]
    ) -> bool:
        k = 0.0 if params is None else params[f"stiffness_{units['stiffness']}"]
        joint.stiffness = [k, 0.0, 0.0]  # MuJoCo 4: (linear, 0, 0)
        joint.springref = 0.0 if params is None else params[f"neutral_{units['position']}"]
        return True

    def columns(self, sig: Signals, nl: float | None) -> dict[str, F64]:
        return {"q": sig.q, "const": np.ones_like(sig.t)}

    def parameters(self, coef: dict[str, float], nl: float | None, units: dict[str, str]) -> dict[str, float]:
        k = coef["q"]
        return {
            f"stiffness_{units['stiffness']}": k,
            f"neutral_{units['position']}": -coef["const"] / k if k else 0.0,
        }

    def signature(self, sig: Signals) -> F64:
        return sig.q

    acts_on = "joint"

    def torque(self, q: Any, qd: Any, t: float, p: dict[str, Any]) -> Any:
        return -p["stiffness"] * (q - p.get("neutral", 0.0))


class StribeckFriction(Effect):
    """Friction above Coulomb near rest: (Fs - Fc) exp(-(q'/vs)^2) sign(q')."""

    name = "stribeck_friction"
    nonlinear = ("stribeck_velocity", "speed")
    requires = ("coulomb_friction",)
    n_params = 2
    doc_signature = "sign of velocity, weighted to low speed"

    def bounds(self, sig: Signals) -> tuple[float, float, bool]:
        return 0.01 * sig.speed_scale, 1.0 * sig.speed_scale, True

    def columns(self, sig: Signals, nl: float | None) -> dict[str, F64]:
        assert nl is not None
        return {"stribeck": sig.of_speed(lambda v: np.exp(-((v / nl) ** 2)) * np.sign(v))}

    def parameters(self, coef: dict[str, float], nl: float | None, units: dict[str, str]) -> dict[str, float]:
        return {
            f"stribeck_{units['torque']}": coef["stribeck"],
            f"stribeck_velocity_{units['speed']}": float(nl or 0.0),
        }

    def signature(self, sig: Signals) -> F64:
        return np.exp(-((sig.qd / (0.1 * sig.speed_scale)) ** 2)) * np.sign(sig.qd)

    acts_on = "joint"

    def friction_level(self, qd: Any, p: dict[str, Any]) -> Any:
        return p["stribeck"] * np.exp(-((qd / p["stribeck_velocity"]) ** 2))


class AsymmetricFriction(Effect):
    """Direction-dependent friction: extra Coulomb and viscous terms while q' > 0."""

    name = "asymmetric_friction"
    requires = ("coulomb_friction", "viscous_damping")
    n_params = 2
    doc_signature = "velocity positive / negative"

    def columns(self, sig: Signals, nl: float | None) -> dict[str, F64]:
        pos = sig.of_speed(lambda v: (v > 0).astype(np.float64))
        return {"pos": pos, "qd_pos": sig.of_speed(lambda v: v * (v > 0))}

    def parameters(self, coef: dict[str, float], nl: float | None, units: dict[str, str]) -> dict[str, float]:
        # torque = Fc sign(q') + p 1(q' > 0) + (Fv + pv 1(q' > 0)) q' (+ bias):
        # moving up Fc+ = Fc + p, moving down Fc- = Fc; likewise for the viscous term.
        fc, fv = coef.get("sign_qd", 0.0), coef.get("qd", 0.0)
        c = units["coulomb"].split("_", 1)[1]
        v = units["viscous"].split("_", 1)[1]
        return {
            f"coulomb_pos_{c}": fc + coef["pos"],
            f"coulomb_neg_{c}": fc,
            f"viscous_pos_{v}": fv + coef["qd_pos"],
            f"viscous_neg_{v}": fv,
        }

    def signature(self, sig: Signals) -> F64:
        return (sig.qd > 0).astype(np.float64) - 0.5

    acts_on = "joint"

    def torque(self, q: Any, qd: Any, t: float, p: dict[str, Any]) -> Any:
        return np.where(qd > 0, -p.get("viscous_extra_pos", 0.0) * qd, 0.0)

    def friction_level(self, qd: Any, p: dict[str, Any]) -> Any:
        return np.where(qd > 0, p["coulomb_extra_pos"], 0.0)


def _spectral_peak(r: F64, dt: float, f_lo: float, f_hi: float, exclude: list[float] | None = None) -> float:
    """Frequency of the residual's strongest line in [f_lo, f_hi], away from ``exclude``.

    A "disturbance" exactly on an excitation line cannot be told from a dynamics error
    at that frequency, so the reference's own lines are excluded (within 2 %).
    """
    n = len(r)
    spec = np.abs(np.fft.rfft((r - r.mean()) * np.hanning(n))) ** 2
    freqs = np.fft.rfftfreq(n, dt)
    band = (freqs >= f_lo) & (freqs <= f_hi)
    for f in exclude or []:
        band &= np.abs(freqs - f) > 0.02 * f + 2 * freqs[1]
    if not band.any():
        return float(0.5 * (f_lo + f_hi))
    return float(freqs[band][np.argmax(spec[band])])


class InputDelay(Effect):
    """Transport delay of the command: the torque follows u(t - tau)."""

    name = "input_delay"
    kind = "input"
    nonlinear = ("delay", "s")
    doc_signature = "command lagged by the delay"
    acts_on = "command"
    stage_order = 0
    regression_order = 2  # commutes with the clip and the lag; applied last

    def stage(self, p: dict[str, Any]) -> Any:
        return DelayStage(p["delay"])

    def bounds(self, sig: Signals) -> tuple[float, float, bool]:
        return 0.0, 8.0 * sig.dt, False

    def apply_input(self, u: F64, sig: Signals, nl: float) -> F64:
        # u is the held command, value u[k] on [t_k, t_k+1): delayed staircase at t_k.
        shift = nl / sig.dt
        k = np.arange(len(u)) - shift
        i0 = np.floor(k).astype(int)
        frac = k - i0
        i0c = np.clip(i0, 0, len(u) - 1)
        i1c = np.clip(i0 + 1, 0, len(u) - 1)
        return (1 - frac) * u[i0c] + frac * u[i1c]

    def parameters(self, coef: dict[str, float], nl: float | None, units: dict[str, str]) -> dict[str, float]:
        return {"input_delay_s": float(nl or 0.0)}

    def signature(self, sig: Signals) -> F64:
        return np.gradient(sig.u, sig.dt) * sig.dt


class MotorInductance(Effect):
    """First-order lag of torque behind the command: tau_e T' + T = kt u (L/R)."""

    name = "motor_inductance"
    kind = "input"
    nonlinear = ("electrical_time_constant", "s")
    doc_signature = "rate of change of the command"
    acts_on = "command"
    stage_order = 2
    regression_order = 1
    replaces_hold_alignment = True  # its exact response to the held command

    def stage(self, p: dict[str, Any]) -> Any:
        return LagStage(p["electrical_time_constant"])

    def bounds(self, sig: Signals) -> tuple[float, float, bool]:
        return 0.05 * sig.dt, 10.0 * sig.dt, True

    def apply_input(self, u: F64, sig: Signals, nl: float) -> F64:
        from scipy.signal import lfilter

        a = math.exp(-sig.dt / nl)
        # Exact response of the lag to the held input, sampled at t_k.
        x = lfilter([0.0, 1 - a], [1.0, -a], u)
        return x

    def parameters(self, coef: dict[str, float], nl: float | None, units: dict[str, str]) -> dict[str, float]:
        return {"electrical_time_constant_s": float(nl or 0.0)}

    def signature(self, sig: Signals) -> F64:
        return np.gradient(sig.u, sig.dt) * sig.dt


class CommandSaturation(Effect):
    """The amplifier clips at +-u_sat below the logged command."""

    name = "command_saturation"
    kind = "input"
    nonlinear = ("saturation", "V")
    doc_signature = "command beyond the clip level"
    acts_on = "command"
    stage_order = 1
    regression_order = 0

    def initial_nonlinear(self, sig: Signals) -> float:
        return self.bounds(sig)[1]  # from no clip down

    def stage(self, p: dict[str, Any]) -> Any:
        return ClipStage(p["saturation"])

    def bounds(self, sig: Signals) -> tuple[float, float, bool]:
        top = float(np.max(np.abs(sig.u)))
        return 0.3 * top, 0.999 * top, False

    def apply_input(self, u: F64, sig: Signals, nl: float) -> F64:
        return np.clip(u, -nl, nl)

    def parameters(self, coef: dict[str, float], nl: float | None, units: dict[str, str]) -> dict[str, float]:
        return {"saturation_V": float(nl or 0.0)}

    def signature(self, sig: Signals) -> F64:
        top = float(np.max(np.abs(sig.u)))
        return np.sign(sig.u) * np.maximum(np.abs(sig.u) - 0.8 * top, 0.0)


class CoggingTorque(Effect):
    """Position-periodic torque A sin(2 pi q / P + phi) (slot cogging, screw pitch)."""

    name = "cogging_torque"
    nonlinear = ("cogging_period", "position")
    n_params = 3
    doc_signature = "position, modulo the period"

    def bounds(self, sig: Signals) -> tuple[float, float, bool]:
        return max(sig.stroke / 8.0, 1e-12), 4.0 * sig.stroke, True

    def columns(self, sig: Signals, nl: float | None) -> dict[str, F64]:
        assert nl is not None
        ph = 2 * np.pi * sig.q / nl
        return {"cog_sin": np.sin(ph), "cog_cos": np.cos(ph)}

    def parameters(self, coef: dict[str, float], nl: float | None, units: dict[str, str]) -> dict[str, float]:
        return {
            f"cogging_{units['torque']}": math.hypot(coef["cog_sin"], coef["cog_cos"]),
            "cogging_phase_rad": math.atan2(coef["cog_cos"], coef["cog_sin"]),
            f"cogging_period_{units['position']}": float(nl or 0.0),
        }

    def signature(self, sig: Signals) -> F64:
        return sig.q

    acts_on = "joint"

    def torque(self, q: Any, qd: Any, t: float, p: dict[str, Any]) -> Any:
        return -p["cogging"] * np.sin(2 * math.pi * q / p["cogging_period"] + p.get("cogging_phase", 0.0))


class PeriodicDisturbance(Effect):
    """A torque line at a frequency of its own: A sin(2 pi f t + phi)."""

    name = "periodic_disturbance"
    nonlinear = ("disturbance_frequency", "Hz")
    n_params = 3
    doc_signature = "time (a line in the residual spectrum)"

    refines_from_residual = True

    def refine_bounds(
        self, residual: F64, dt: float, lo: float, hi: float, exclude: list[float]
    ) -> tuple[float, float, bool]:
        """Within 1.5 bins of the residual's strongest line (away from the excitation's)."""
        f0 = _spectral_peak(residual, dt, lo, hi, exclude=exclude)
        bin_hz = 1.0 / (len(residual) * dt)
        return f0 - 1.5 * bin_hz, f0 + 1.5 * bin_hz, False

    def bounds(self, sig: Signals) -> tuple[float, float, bool]:
        return 1.0 / (sig.t[-1] - sig.t[0]) * 3, 0.04 / sig.dt, True

    def columns(self, sig: Signals, nl: float | None) -> dict[str, F64]:
        assert nl is not None
        w = 2 * np.pi * nl
        return {"dist_sin": np.sin(w * sig.t), "dist_cos": np.cos(w * sig.t)}

    def parameters(self, coef: dict[str, float], nl: float | None, units: dict[str, str]) -> dict[str, float]:
        return {
            f"disturbance_{units['torque']}": math.hypot(coef["dist_sin"], coef["dist_cos"]),
            "disturbance_frequency_hz": float(nl or 0.0),
        }

    def signature(self, sig: Signals) -> F64:
        return sig.t

    acts_on = "joint"

    def torque(self, q: Any, qd: Any, t: float, p: dict[str, Any]) -> Any:
        return -p["disturbance"] * np.sin(
            2 * math.pi * p["disturbance_frequency"] * t + p.get("disturbance_phase", 0.0)
        )


class EncoderHysteresis(Effect):
    """Counts change at kDelta - a + h/2 going up and kDelta - a - h/2 going down."""

    name = "encoder_hysteresis"
    kind = "encoder"
    nonlinear = ("hysteresis", "position")
    doc_signature = "encoder mismatch against direction of motion"
    acts_on = "encoder"  # the encoder's hysteresis_rad (`rosdrill.sim.encoder.Encoder`)


EFFECTS: dict[str, type[Effect]] = {
    cls.name: cls
    for cls in (
        Inertia,
        ViscousDamping,
        CoulombFriction,
        TorqueBias,
        TorsionalStiffness,
        StribeckFriction,
        AsymmetricFriction,
        InputDelay,
        MotorInductance,
        CommandSaturation,
        CoggingTorque,
        PeriodicDisturbance,
        EncoderHysteresis,
    )
}
NOMINAL = ("inertia", "viscous_damping", "coulomb_friction")


def library() -> dict[str, Effect]:
    return {name: cls() for name, cls in EFFECTS.items()}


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

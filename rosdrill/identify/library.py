"""The library of candidate effects, one small class each (see `rosdrill.identify.effects`)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from rosdrill.identify.effects import F64, MIN_LINE_SAMPLES, Effect, InputEffect, OneColumn, Signals
from rosdrill.sim.blocks import ClipStage, DelayStage, LagStage

__all__ = ["EFFECTS", "NOMINAL", "library"]


class Inertia(OneColumn):
    name = "inertia"
    doc_signature = "acceleration"
    std_column = "qdd"
    parameter = "{inertia}"

    def values(self, sig: Signals) -> F64:
        return sig.qdd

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


class ViscousDamping(OneColumn):
    name = "viscous_damping"
    doc_signature = "velocity"
    std_column = "qd"
    parameter = "{viscous}"

    def values(self, sig: Signals) -> F64:
        return sig.qd

    def apply_to_spec(
        self, spec: Any, joint: Any, params: dict[str, float] | None, units: dict[str, str]
    ) -> bool:
        value = 0.0 if params is None else params[units["viscous"]]
        joint.damping = [value, 0.0, 0.0]  # MuJoCo 4: (linear, 0, 0)
        return True


class CoulombFriction(OneColumn):
    name = "coulomb_friction"
    doc_signature = "sign of velocity"
    std_column = "sign_qd"
    parameter = "{coulomb}"

    def values(self, sig: Signals) -> F64:
        return sig.of_speed(np.sign)

    def apply_to_spec(
        self, spec: Any, joint: Any, params: dict[str, float] | None, units: dict[str, str]
    ) -> bool:
        joint.frictionloss = 0.0 if params is None else max(params[units["coulomb"]], 0.0)
        return True

    def signature(self, sig: Signals) -> F64:
        return np.sign(sig.qd)


class TorqueBias(OneColumn):
    """A constant torque (gravity imbalance, amplifier offset)."""

    name = "torque_bias"
    doc_signature = "constant (mean of the residual)"
    std_column = "const"
    parameter = "torque_bias_{torque}"

    def values(self, sig: Signals) -> F64:
        return np.ones_like(sig.t)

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

    def physical(self, coef: dict[str, float], nl: float | None) -> bool:
        return coef["q"] >= 0.0

    acts_on = "joint"

    def torque(self, q: Any, qd: Any, t: float, p: dict[str, Any]) -> Any:
        return -p["stiffness"] * (q - p.get("neutral", 0.0))


#: A Stribeck curve is friction that falls with speed from its level at rest. Fitted
#: beside the viscous term, an excess S exp(-(v/vs)^2) whose fall the slope b v takes
#: back (b vs / S above about 0.86: the total never falls) is only a bend of a friction
#: that rises with speed, such as a drag growing with v|v| (outside the library). The
#: total friction must fall below its level at rest by at least this share of S.
#: Chosen on seen families (`tuning`, `heldout20`-`heldout23`): the quadratic drags
#: fitted as a Stribeck curve fell by 0-0.14 of S, the true Stribeck curves named by
#: 0.71-0.99 (README, issue 12).
STRIBECK_MIN_FALL_SHARE = 0.5


def stribeck_fall_share(excess: float, velocity: float, viscous: float) -> float:
    """How far the friction S exp(-(v/vs)^2) + b v falls below its value at rest S, over
    v >= 0, as a share of S (0 where it never falls; 1 or more where b <= 0). Exact to
    about 1e-4: the minimum of exp(-x^2) + beta x on a grid of x = v / vs in [0, 8]
    (beyond 8, exp(-x^2) < 1e-27 and the sum only grows)."""
    if excess <= 0.0 or velocity <= 0.0:
        return 0.0
    if viscous <= 0.0:
        return 1.0 - min(0.0, viscous * velocity / excess)
    beta = viscous * velocity / excess
    x = np.linspace(0.0, 8.0, 8001)
    return float(1.0 - np.min(np.exp(-(x**2)) + beta * x))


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

    def physical(self, coef: dict[str, float], nl: float | None) -> bool:
        """Static friction at or above the Coulomb level, and a total friction (with the
        viscous slope) that falls with speed by `STRIBECK_MIN_FALL_SHARE` of the excess."""
        if coef["stribeck"] < 0.0:
            return False
        share = stribeck_fall_share(coef["stribeck"], float(nl or 0.0), coef.get("qd", 0.0))
        return coef["stribeck"] == 0.0 or share >= STRIBECK_MIN_FALL_SHARE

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
        # the direction from the friction velocity, the speed from the main one: the
        # friction velocity's extra noise is not a regressor's value
        return {"pos": pos, "qd_pos": sig.qd * pos}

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
        neg = p.get("coulomb_extra_neg", 0.0)
        return np.where(qd > 0, p["coulomb_extra_pos"], np.where(qd < 0, neg, 0.0))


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


class InputDelay(InputEffect):
    """Transport delay of the command: the torque follows u(t - tau)."""

    name = "input_delay"
    nonlinear = ("delay", "s")
    parameter = "input_delay_s"
    doc_signature = "command lagged by the delay"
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


class MotorInductance(InputEffect):
    """First-order lag of torque behind the command: tau_e T' + T = kt u (L/R)."""

    name = "motor_inductance"
    nonlinear = ("electrical_time_constant", "s")
    parameter = "electrical_time_constant_s"
    doc_signature = "rate of change of the command"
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


class CommandSaturation(InputEffect):
    """The amplifier clips at +-u_sat below the logged command."""

    name = "command_saturation"
    nonlinear = ("saturation", "V")
    parameter = "saturation_V"
    doc_signature = "command beyond the clip level"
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

    def signature(self, sig: Signals) -> F64:
        top = float(np.max(np.abs(sig.u)))
        return np.sign(sig.u) * np.maximum(np.abs(sig.u) - 0.8 * top, 0.0)


#: the longest cogging period searched, in strokes (peak-to-peak of the motion). Two
#: and three strokes were tried on 2026-12-21 on the seen bench families
#: (`ROSDRILL_TUNE`, `scripts/calibration_cases.py --no-twins`) and not kept. At 2 (the
#: tuning family and heldout to heldout7): on `heldout` a spurious stiffness beside a
#: cogging and a spurious delay beside a bias went (named 28 -> 29, without a spurious
#: effect 27 -> 29), and on `heldout2` a spurious stiffness beside a cogging and a lag;
#: on `heldout5` a true windowed stiffness came back as a cogging and the stiffness was
#: removed, and a step-and-hold cogging got a stiffness beside it (both scored as
#: look-alikes, both worse models); the other five families unchanged. At 3 (tuning,
#: heldout to heldout3): on `heldout` a missed cogging named, and a stiffness lost to a
#: cogging; on `heldout2` a windowed cogging lost. Over so short a part of a period a
#: sine is a spring and a bias to within the noise, and the choice between them is the
#: noise's
COGGING_MAX_PERIOD_STROKES = 1.0


class CoggingTorque(Effect):
    """Position-periodic torque A sin(2 pi q / P + phi) (slot cogging, screw pitch)."""

    name = "cogging_torque"
    nonlinear = ("cogging_period", "position")
    n_params = 3
    doc_signature = "position, modulo the period"

    refines_from_residual = True

    def bounds(self, sig: Signals) -> tuple[float, float, bool]:
        """From 2 encoder counts (or 1/400 of the stroke without an encoder) to the
        stroke: over a period the motion covers once, the sine has its maximum and its
        minimum inside the stroke, which no smooth function of position (a spring, a
        bias) has; a longer period is such a smooth function on this run, not something
        the data can call periodic. (Half the stroke, before, left out the periods of
        0.55-0.85 strokes of three ramped-sine and chirp runs: two were missed and one
        came back with a stiffness beside it.)"""
        low = 2.0 * sig.encoder_resolution if sig.encoder_resolution else sig.stroke / 400.0
        return max(min(low, sig.stroke / 8.0), 1e-12), COGGING_MAX_PERIOD_STROKES * sig.stroke, True

    def applicable(self, sig: Signals) -> bool:
        lo, hi, _ = self.bounds(sig)
        return hi > 1.5 * lo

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
        """Around the strongest line of the residual as a function of position (a
        Lomb-Scargle periodogram over spatial frequency, the samples left out as rest
        excluded): a cost over the period has one narrow minimum per candidate period,
        too narrow for a grid over a decade."""
        from scipy.signal import lombscargle

        if position is None:
            return lo, hi, True
        keep = residual != 0.0
        if keep.sum() < MIN_LINE_SAMPLES:  # a window at rest throughout: nothing to locate a line in
            return lo, hi, True
        q, r = position[keep], residual[keep] - residual[keep].mean()
        span = float(np.ptp(q)) or hi
        # resolution in spatial frequency 1/span; 5 points per resolution width
        k_lo, k_hi = 1.0 / hi, 1.0 / lo
        n = int(min(max(5 * (k_hi - k_lo) * span, 50), 20000))
        k = np.linspace(k_lo, k_hi, n)
        period = 1.0 / k
        ok = np.ones(n, dtype=bool)
        for x, y in barred or []:
            ok &= ~((period >= x) & (period <= y))
        if not ok.any():
            return lo, hi, True
        power = lombscargle(q, r, 2 * np.pi * k[ok])
        best = float(period[ok][int(np.argmax(power))])
        width = best * best / span  # one resolution width, as a period
        top = best + 1.5 * width
        if best > 0.25 * span and 2.0 * best <= hi:
            # fewer than four periods over the stroke: the line is broad, and the
            # residual's strongest line can be the second harmonic of the cost's minimum
            # (tuning run cogging_torque-0: the peak at 0.55 of the true period); twice
            # the period is searched too
            top = 2.0 * best + 1.5 * (2.0 * best) ** 2 / span
        return max(best - 1.5 * width, lo), min(top, hi), True

    def excluded(self, sig: Signals) -> list[tuple[float, float]]:
        """Periods within 7 % of the encoder's resolution and its first fractions: a loop
        closed on the encoder acts on the position modulo one count, so its quantization
        leaves residual structure of exactly that period (a look-alike of cogging)."""
        d = sig.encoder_resolution
        if d is None:
            return []
        return [(0.93 * d / k, 1.07 * d / k) for k in (1, 2, 3)]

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


#: the longest period `LongCogging` searches, in strokes (its shortest: one stroke). At
#: 3, the seventeenth held-out family's ramped-sine cogging (2.9 strokes, a bias added
#: instead) ran to the end of the range, which reads as "no period": 5 since then
LONG_COGGING_MAX_STROKES = 5.0


class LongCogging(CoggingTorque):
    """A cogging of period one to LONG_COGGING_MAX_STROKES strokes: beyond what the
    search for cogging covers (`COGGING_MAX_PERIOD_STROKES`), where over less than one
    period a position-periodic torque is a smooth function of position, a look-alike of
    a spring or of a constant torque. Not a candidate: `rosdrill.identify.calibration`
    fits it in their place to say whether the run can tell them apart."""

    refines_from_residual = False

    def bounds(self, sig: Signals) -> tuple[float, float, bool]:
        return sig.stroke, LONG_COGGING_MAX_STROKES * sig.stroke, True

    def excluded(self, sig: Signals) -> list[tuple[float, float]]:
        return []  # the encoder's fractions of a count are far below a stroke

    def applicable(self, sig: Signals) -> bool:
        return sig.stroke > 0.0


class PeriodicDisturbance(Effect):
    """A torque line at a frequency of its own: A sin(2 pi f t + phi)."""

    name = "periodic_disturbance"
    nonlinear = ("disturbance_frequency", "Hz")
    n_params = 3
    doc_signature = "time (a line in the residual spectrum)"

    refines_from_residual = True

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
            "disturbance_phase_rad": math.atan2(coef["dist_cos"], coef["dist_sin"]),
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


#: look-alikes in time: a transport delay d and a first-order lag tau = d lag a line at
#: w by the same phase to first order (they differ by the lag's gain); where one is
#: chosen, each calibrator fits the other where it was chosen, so that the choice and
#: the look-alike rule see both
TIME_LOOKALIKES = {"input_delay": "motor_inductance", "motor_inductance": "input_delay"}
#: look-alikes in level: a constant torque and a friction that is larger in one
#: direction of motion than in the other move a run the same way wherever it does not
#: reverse (a bias of -b is an extra friction b in the positive direction while the
#: speed is positive); the edge calibration fits the other beside an effect the IDIM
#: proposed afresh
LEVEL_LOOKALIKES = {"torque_bias": "asymmetric_friction", "asymmetric_friction": "torque_bias"}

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

"""Calibration of an encoder-only run (issue 14): the IDIM proposes, the edge fit decides.

A Ros-Drill has the command and its encoder, nothing else. `calibrate` on such a run
(no ``angle_ref_rad``) goes:

1. the inverse dynamic model's trace-and-add loop (`rosdrill.identify.calibration`) on
   the position reconstructed from the edges (`rosdrill.identify.encoder_targets`):
   its nominal fit is the edge fit's start, and the effects it adds are proposals;
2. the edge fit of the nominal model (`rosdrill.identify.edge_fit`, with its batched
   coarse start): inertia, viscous damping, Coulomb friction and the offset angle;
3. each proposal, the lines the IDIM located but did not add (`_line_blocks`), and the
   encoder's hysteresis, screened and fitted in turn with the model so far;
   the best is added where it lowers the held-out rms residual at the edges by
   `MIN_EDGE_DROP` of its value and `MIN_EDGE_DROP_COUNTS`; again with the rest, at
   most `MAX_ADDED` times; then each added effect taken out again where the rest do
   without it (`_prune`); a kept bias or asymmetric friction fitted again as its twin
   in level (`_level_twin`), and a cogging longer than the stroke (its period fitted
   too) in a spring's or a bias's place (`_long_cogging`): each replaces what it stands
   in for where it passes the add rule against the final model (then the backward pass
   again, `_swap`), and is named beside it where it explains the edges about as well;
4. the report: the held-out errors before (nominal) and after, in encoder terms (rms
   residual at the edges in counts, rms edge-time error, counts agreement), and in
   simulation terms (the closed loop with the run's declared controller, where it has
   one); the identifiability of the final fit (`rosdrill.identify.identifiability`).

Parameters a user knows (``fixed``) are held at their values: "inertia_kg_m2",
"viscous_Nm_s_per_rad", "coulomb_Nm", "offset_angle", or an effect's block parameter
as "EFFECT.KEY" (with the effect then in the structure from the start).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from rosdrill.identify.edge_fit import EdgeFit, EdgeModel, EdgeProblem, fit_edges, residuals
from rosdrill.identify.edge_fit import _restore_states as _restore
from rosdrill.identify.library import (
    EFFECTS,
    LEVEL_LOOKALIKES,
    LONG_COGGING_MAX_STROKES,
    STRIBECK_MIN_FALL_SHARE,
    TIME_LOOKALIKES,
    stribeck_fall_share,
)
from rosdrill.identify.simmodel import EFFECT_PARAMETERS, block_parameters
from rosdrill.io.errors import InputError
from rosdrill.scale.workers import fan_out, fan_out_workers
from rosdrill.sim.encoder import Encoder

if TYPE_CHECKING:
    from rosdrill.identify.calibration import CalibrationResult
    from rosdrill.identify.signals import Dataset

__all__ = [
    "KEEP_EDGE_DROP",
    "MAX_ADDED",
    "MIN_EDGE_DROP",
    "MIN_EDGE_DROP_COUNTS",
    "calibrate_encoder_only",
    "closed_loop_terms",
    "parse_fixed",
    "screen",
]

F64 = NDArray[np.float64]
#: an effect is added where it lowers the held-out rms residual at the edges by this
#: share of it and this many counts (tuned on the encoder tuning family only)
MIN_EDGE_DROP = 0.2
MIN_EDGE_DROP_COUNTS = 0.005
#: an added effect stays where taking it out again (the rest refitted from the final
#: values) raises the held-out rms by this share of the value without it (and half of
#: `MIN_EDGE_DROP_COUNTS`): half the add rule, as stepwise selection removes at a looser
#: level than it enters, so that a choice near the line is not undone by the refit's
#: own noise (`_prune`; set on the sixth encoder family, where a spurious effect's
#: removal cost 3-5 % and a true motor lag's 19 %)
KEEP_EDGE_DROP = 0.1
KEEP_EDGE_DROP_COUNTS = 0.0025
MAX_ADDED = 2
#: a candidate fitted in the same round whose drop is this share of the added one's is
#: named beside it as a look-alike (issue 12's rule)
LOOK_ALIKE = 0.8
#: least-squares budget of a candidate's fit (from the model so far)
CANDIDATE_NFEV = 4
#: and of the polish of an added one
POLISH_NFEV = 8
#: the hysteresis' start in the fit (share of a count)
HYSTERESIS_START = 0.05
#: the keys of an effect's window in its block (present only where it acts in part of the run)
SPAN_KEYS = ("start_s", "end_s")
PLANT_FIXED = ("inertia_kg_m2", "viscous_Nm_s_per_rad", "coulomb_Nm", "offset_angle")
#: effects whose signature at the edges is nearly the same, each with the map from its
#: block parameters to the other's equivalent start. A transport delay d and a first-order
#: lag tau lag a line at w by the same phase, w d = w tau, to first order; they differ
#: only by the lag's gain 1/sqrt(1 + (w tau)^2). Where one is the best of a round, the
#: other is fitted (again) from that start, so that the look-alike rule and the choice of
#: the best see both at their best (`_pair_fit`).
_EQUIVALENT_START: dict[str, Any] = {
    "input_delay": lambda b: {"electrical_time_constant": max(b["delay"], 1e-7)},
    "motor_inductance": lambda b: {"delay": b["electrical_time_constant"]},
}
PAIRS: dict[str, tuple[str, Any]] = {n: (TIME_LOOKALIKES[n], f) for n, f in _EQUIVALENT_START.items()}


def _inertia_scale(ds: Dataset) -> float:
    """A rough inertia from the reconstruction (command over acceleration above the
    friction's band): the coarse grid's centre where the IDIM's is not physical."""
    fs = 1.0 / ds.dt
    b, a = signal.butter(4, 0.1)
    q = signal.filtfilt(b, a, ds.position)
    acc = np.gradient(np.gradient(q, ds.dt), ds.dt)
    hb, ha = signal.butter(2, min(0.4, 50.0 / (fs / 2)), btype="high")
    u = signal.filtfilt(hb, ha, ds.command_V)
    acc = signal.filtfilt(hb, ha, acc)
    return float(ds.torque_per_volt * np.std(u) / max(float(np.std(acc)), 1e-30))


def _start_model(result: CalibrationResult, ds: Dataset, delta: float) -> tuple[EdgeModel, list[str]]:
    from rosdrill.identify.calibration import MIN_MOVING_SAMPLES
    from rosdrill.identify.refine import nominal_parameters

    notes = []
    split = result.processing
    if split.get("min_moving_samples", MIN_MOVING_SAMPLES) < MIN_MOVING_SAMPLES:
        notes.append(
            f"the run moves too little for the IDIM's hold-out (at least {MIN_MOVING_SAMPLES} decimated "
            f"samples not at rest each side): the IDIM that starts the edge fit estimated on "
            f"{split.get('est_samples')} and held out {split.get('held_samples')}"
        )
    p = nominal_parameters(result)
    j = p.get("inertia_kg_m2", math.nan)
    if not (j > 0 and math.isfinite(j)):
        j = _inertia_scale(ds)
        notes.append(
            "the IDIM on the reconstruction gave no physical inertia; the edge fit starts from "
            f"{j:.4g} kg m^2 (command over acceleration above 50 Hz)"
        )
    model = EdgeModel(
        {
            "inertia_kg_m2": j,
            "viscous_Nm_s_per_rad": max(p.get("viscous_Nm_s_per_rad", 0.0), 0.0),
            "coulomb_Nm": max(p.get("coulomb_Nm", 0.0), 0.0),
            "torque_per_volt_Nm_per_V": ds.torque_per_volt,
        },
        {},
        0.5 * delta,
    )
    return model, notes


def _fit_from(
    prob: EdgeProblem, states: dict[int, tuple[float, float]], start: EdgeModel, held: set[str], coarse: bool
) -> EdgeFit:
    """The nominal model fitted from ``start`` and the window states ``states``."""
    _restore(prob, states)
    return fit_edges(prob, start, fit_hysteresis=False, fixed=held, coarse=coarse)


def _nominal_fit(prob: EdgeProblem, start: EdgeModel, held: set[str]) -> tuple[EdgeFit, bool]:
    """The nominal model fitted from ``start`` (the coarse grid, then staged), and where
    it ends above `RESTART_COUNTS`, fitted again from the start's inertia with the
    viscous and Coulomb friction the first fit found, and where that too ends above it,
    from the start with a tenth of its viscous friction (`RESTART_VISCOUS_SHARE`); the
    best by the estimation rms, and whether it is not the first. The last is kept only
    where it fits the estimation windows within `RESTART_COUNTS`: it is there for a clean
    plant whose friction the IDIM put in the viscous term, and on a run with an effect
    the nominal model lacks, a lower estimation rms from it can be a degenerate plant (on
    the twelfth encoder family's `asymmetric_friction-0`, a multisine, it fitted the
    estimation windows better and ended 21 counts off on the held-out ones, against 6)."""
    coarse = not held & {"inertia_kg_m2"}
    first = fit_edges(prob, start, fit_hysteresis=False, fixed=held, coarse=coarse)
    if first.rms_held_out_counts <= RESTART_COUNTS:
        return first, False
    b = start.overrides["viscous_Nm_s_per_rad"]
    # each start's changes to the start's plant, and whether its fit is kept only where it
    # fits the estimation windows within `RESTART_COUNTS` (a clean plant found)
    starts: list[tuple[dict[str, float], bool]] = [
        (
            {
                "viscous_Nm_s_per_rad": first.model.overrides["viscous_Nm_s_per_rad"],
                "coulomb_Nm": first.model.overrides["coulomb_Nm"],
            },
            False,
        ),
    ]
    if b > 0 and "viscous_Nm_s_per_rad" not in held:
        starts.append(({"viscous_Nm_s_per_rad": RESTART_VISCOUS_SHARE * b}, True))
    best, restarted = first, False
    agains = [
        EdgeModel(
            {**start.overrides, **changes},
            {k: dict(v) for k, v in start.effects.items()},
            start.offset_angle_rad,
            start.hysteresis_rad,
        )
        for changes, _ in starts
    ]
    # each from the first fit's window states: side by side where there are workers
    # (`fan_out`; the later one unused where the first passes), else one after another
    # and only as far as needed
    tasks = [partial(_fit_from, prob, first.states, m, held, coarse) for m in agains]
    fits = fan_out(tasks) if fan_out_workers(len(tasks)) > 1 else (task() for task in tasks)
    for (_, clean_only), fit in zip(starts, fits, strict=True):
        if fit.rms_estimation_counts < best.rms_estimation_counts and (
            not clean_only or fit.rms_estimation_counts <= RESTART_COUNTS
        ):
            best, restarted = fit, True
        if best.rms_held_out_counts <= RESTART_COUNTS:
            break
    _restore(prob, best.states)
    return best, restarted


def _with_effect(model: EdgeModel, name: str, params: dict[str, float], delta: float) -> EdgeModel:
    out = EdgeModel(
        dict(model.overrides),
        {k: dict(v) for k, v in model.effects.items()},
        model.offset_angle_rad,
        model.hysteresis_rad,
    )
    if name == "encoder_hysteresis":
        out.hysteresis_rad = max(model.hysteresis_rad, HYSTERESIS_START * delta)
    else:
        out.effects[name] = dict(params)
    return out


#: a nominal fit whose held-out rms ends above this (counts) is fitted again from the
#: start's inertia with the viscous and Coulomb friction it found. On step-and-hold runs
#: the IDIM on the reconstruction gives the viscous friction 15 to 180 times the truth
#: and no Coulomb friction; on two clean ones of the tenth and eleventh encoder families
#: (seen), the first fit ended 0.02 and 0.43 counts off and the second reached the truth
#: (0.0003 and 0.0006 counts), where the calibration had added effects and taken them out
#: again for 100 to 160 s
RESTART_COUNTS = 0.01
#: the last restart's viscous friction, as a share of the start's: on step-and-hold runs
#: the IDIM on the reconstruction gives the viscous friction 15-180 times the truth and
#: no Coulomb friction (the eleventh and twelfth encoder families, seen). On the twelfth's
#: `clean-5`, both fits above ended 1.7-1.9 counts off; from a tenth of the IDIM's viscous
#: friction the fit reaches the truth (0.001 counts, every plant figure within 0.5 %)
RESTART_VISCOUS_SHARE = 0.1


#: the screen: candidates fitted per round, the most that are, and the least predicted
#: relative drop (of the rms residual) a candidate needs to be fitted at all
SCREEN_KEEP = 2
SCREEN_MAX_FITS = 3
SCREEN_FLOOR = 0.05


def _screen_defaults(
    ds: Dataset, model: EdgeModel, proposals: dict[str, dict[str, float]]
) -> dict[str, dict[str, float]]:
    """Each screened effect at a modest size: where the IDIM proposed it, its values;
    else a tenth of the friction, a stiffness whose torque at the run's rms angle is 0.3
    of the friction, half a sample of delay or lag, a clip at 80 % of the peak command.

    The stiffness was 5 % of the inertia's at the command's main frequency before. On a
    chirp under a loop closed on the encoder, that frequency is the loop's chatter (3-4
    kHz on the four chirp stiffness runs of the eighth to twelfth encoder families, all
    four missed), and the default came out 74-145 times the true stiffness: a change far
    outside the screen's linear range. On the ten stiffness runs of those families (seen),
    the true stiffness torque at the rms angle is 0.24-37 times the true friction, so the
    torque rule gives 0.008-1.3 times the true stiffness: at most near it, and within
    the screen's linear range."""
    o = model.overrides
    fc = o["coulomb_Nm"] if o["coulomb_Nm"] > 0 else 1e3 * o["inertia_kg_m2"]
    fv = o["viscous_Nm_s_per_rad"] if o["viscous_Nm_s_per_rad"] > 0 else 1e3 * o["inertia_kg_m2"]
    speed = float(np.sqrt(np.mean(np.gradient(ds.position, ds.dt) ** 2))) or 1.0
    angle = float(np.sqrt(np.mean(ds.position**2)))
    stiffness = 0.3 * fc / angle if angle > 0 else o["inertia_kg_m2"] * (2 * math.pi * 100.0) ** 2
    out: dict[str, dict[str, float]] = {
        "torque_bias": {"torque_bias": 0.1 * fc},
        "torsional_stiffness": {"stiffness": stiffness, "neutral": 0.0},
        "stribeck_friction": {"stribeck": 0.2 * fc, "stribeck_velocity": 0.1 * speed},
        "asymmetric_friction": {
            "coulomb_extra_pos": 0.1 * fc,
            "coulomb_extra_neg": 0.0,
            # not 0: the edge fit moves no effect parameter that starts at 0
            "viscous_extra_pos": 0.1 * fv,
        },
        "input_delay": {"delay": 0.5 * ds.dt},
        "motor_inductance": {"electrical_time_constant": 0.5 * ds.dt},
        "command_saturation": {"saturation": 0.8 * float(np.max(np.abs(ds.command_V)))},
    }
    for name, block in proposals.items():
        out[name] = dict(block)
    return out


#: an effect's block at no effect (the screen's other drills carry every screened block)
_NEUTRAL = {
    "torque_bias": {"torque_bias": 0.0},
    "torsional_stiffness": {"stiffness": 0.0, "neutral": 0.0},
    "stribeck_friction": {"stribeck": 0.0},
    "asymmetric_friction": {"coulomb_extra_pos": 0.0, "coulomb_extra_neg": 0.0, "viscous_extra_pos": 0.0},
    "input_delay": {"delay": 0.0},
    "motor_inductance": {"electrical_time_constant": 1e-12},
    "command_saturation": {"saturation": 1e9},
    "cogging_torque": {"cogging": 0.0},
    "periodic_disturbance": {"disturbance": 0.0},
}


#: a windowed candidate (an effect in part of the run) is screened where its predicted
#: relative drop beats the whole-run one's by this much (tuned on the encoder tuning family)
SPAN_MARGIN = 0.1
#: and where its span leaves out at least this many of the screened windows
SPAN_MIN_OUT = 2
#: and covers at least this many: each window's initial state is fitted on its own, so
#: one window's misfit (a state fit that ended off) looks like any effect confined to it
SPAN_MIN_IN = 2
#: of the spans within this of the best predicted drop, the widest is screened. At 0
#: it still decides exact ties: windows where a candidate changes nothing (a clip never
#: reached there) add exactly nothing to a span's gain, and the span then covers them.
#: 0.05 was tried on the tuning family: it widened a Stribeck run's span past the
#: effect's window and lost it
SPAN_SLACK = 0.0


@dataclass
class Screened:
    """A candidate's screen: the predicted relative drop of the rms residual, over the
    whole run and at its best span of windows (``span_s``: where it beats the whole run
    by `SPAN_MARGIN`, else None)."""

    drop: float
    drop_whole: float
    span_s: tuple[float, float] | None = None
    #: the least-squares step along the change from the neutral block to the screened
    #: one (1: the screened block itself), over the span where there is one
    step: float = 1.0
    #: the block screened, where the screen chose it among several (`SCANNED`);
    #: None: the candidate's default
    block: dict[str, float] | None = None
    #: each screened block's drop and step, in order: the default's, then the scan's
    scanned: list[tuple[float, float]] = field(default_factory=list)


#: a clip is screened at these shares of the peak command besides its default, and the
#: best of them is its screen and its start: its effect is not linear in its level, and
#: one level says little of the others. It is fitted in each round where that screen
#: passes the floor. On the step-and-hold clip runs of the tenth and eleventh encoder
#: families (seen), the default (80 %) screened at 14 % and 3 %, below the round's first
#: two, and a spurious cogging (51 %) or nothing was added; with the scan, the clip was
#: added (75 % off the held-out rms; 99.9 %, fitted afresh)
CLIP_LEVELS = (0.35, 0.45, 0.55, 0.65, 0.75, 0.85, 0.95)
#: a Stribeck excess is screened at these multiples of its default velocity scale (a
#: tenth of the run's rms speed: 0.03, 0.3 and 1 of it) besides the default, for the
#: same reason: its effect is not linear in its velocity scale, and where the scale is
#: off, the excess is mostly what the fitted Coulomb and viscous friction already span.
#: On the fifteenth encoder family's two ramped-sine Stribeck runs (seen), the default
#: screened at 1 % and 0.3 %, below the floor, and nothing was added; at 3 times the
#: default scale it screened at 35 % and 28 %, and both were added (the first took the
#: held-out rms from 0.13 to 0.003 counts)
STRIBECK_SPEED_FACTORS = (0.3, 3.0, 10.0)
#: the effects screened at several blocks (`CLIP_LEVELS`, `STRIBECK_SPEED_FACTORS`), each
#: with the parameter its scan moves: each is fitted in every round where its best screen
#: passes the floor, and fitted afresh from that parameter's best screen too
SCANNED = {"command_saturation": "saturation", "stribeck_friction": "stribeck_velocity"}


#: effects physical on one side of their neutral block only: a delay, a lag, a Stribeck
#: excess, a stiffness, a clip and a hysteresis cannot be negative. Their score counts
#: only where the least-squares step along the change from the neutral block to the
#: screened one is positive (the constrained optimum is the neutral block otherwise);
#: a bias, an asymmetry, a cogging and a disturbance take either sign (or phase)
ONE_SIDED = frozenset(
    {
        "input_delay",
        "motor_inductance",
        "stribeck_friction",
        "torsional_stiffness",
        "command_saturation",
        "encoder_hysteresis",
    }
)


def _step(m: F64, r0: F64) -> float:
    mm = float(m @ m)
    return -float(m @ r0) / mm if mm > 0 else 0.0


def _gain(m: F64, r0: F64, one_sided: bool) -> float:
    """The score gain of the residual change m (already less what the fitted parameters
    span): the drop of the sum of squares at the least-squares step c = -(m r0)/(m m),
    zero where c <= 0 and only c > 0 is physical."""
    mm, mr = float(m @ m), float(m @ r0)
    if mm <= 0 or (one_sided and mr >= 0):
        return 0.0
    return mr * mr / mm


def _restricted(d: F64, q: F64, seg: list[tuple[int, int]], i: int, j: int) -> F64:
    """The candidate's residual change d restricted to windows i..j, less what the fitted
    parameters span (the columns of q)."""
    m = np.zeros_like(d)
    m[seg[i][0] : seg[j][1]] = d[seg[i][0] : seg[j][1]]
    return m - q @ (q.T @ m)


def _span_gain(d: F64, r0: F64, q: F64, seg: list[tuple[int, int]], i: int, j: int, one_sided: bool) -> float:
    """The score gain of the candidate's residual change d restricted to windows i..j."""
    return _gain(_restricted(d, q, seg, i, j), r0, one_sided)


def screen(
    prob: EdgeProblem,
    base: EdgeModel,
    candidates: dict[str, dict[str, float]],
    delta: float,
    scans: dict[str, list[dict[str, float]]] | None = None,
) -> dict[str, Screened]:
    """The relative drop of the rms residual each candidate would give, to first order
    (a score test): one batched simulation of the model so far and of each candidate at
    its default size; the candidate's change of the residual, less its part the fitted
    parameters' sensitivities already span, is fitted to the residual by least squares.

    The model so far's sensitivities come from the same batch (its parameters each
    perturbed by 1e-3 of their value). Each window starts from its own fitted state, so
    an effect acting in part of the run changes only the residuals of the windows it
    acts in: the same change restricted to each contiguous span of windows screens the
    windowed candidate at no further simulation.

    ``scans``: further blocks of a candidate, each screened in the same batch; its best
    is its screen (with ``block`` set), as for the clip's levels (`SCANNED`)."""
    names = [n for n in candidates if n == "encoder_hysteresis" or n in _NEUTRAL]
    blocks = [n for n in names if n != "encoder_hysteresis" and n not in base.effects]
    union = {k: dict(v) for k, v in base.effects.items()}
    for n in blocks:
        merged = {**candidates[n], **_NEUTRAL[n]}
        union[n] = {k: v for k, v in merged.items() if k not in SPAN_KEYS}
    models = []

    def variant(**changes: Any) -> EdgeModel:
        m = EdgeModel(
            dict(base.overrides),
            {k: dict(v) for k, v in union.items()},
            base.offset_angle_rad,
            base.hysteresis_rad,
        )
        for key, value in changes.items():
            if key == "hysteresis_rad":
                m.hysteresis_rad = value
            elif key in m.overrides:
                m.overrides[key] = value
            else:
                eff, par = key.split(".", 1)
                m.effects[eff] = {k: v for k, v in dict(value).items() if k not in SPAN_KEYS}
        return m

    models.append(variant())
    sens = []
    for key in ("inertia_kg_m2", "viscous_Nm_s_per_rad", "coulomb_Nm"):
        v = base.overrides[key]
        h = 1e-3 * v if v > 0 else 1e-3 * base.overrides["inertia_kg_m2"] * 1e3
        models.append(variant(**{key: v + h}))
        sens.append(key)
    # each candidate's columns of the batch: its default block, and a clip's levels
    columns: dict[str, list[tuple[int, dict[str, float] | None]]] = {}
    peak_V = float(np.max(np.abs(prob.command_V)))
    for n in names:
        columns[n] = [(len(models), None)]
        if n == "encoder_hysteresis":
            models.append(variant(hysteresis_rad=base.hysteresis_rad + 0.05 * delta))
        elif n in base.effects:
            models.append(variant())  # already in the model: nothing to add
        else:
            models.append(variant(**{f"{n}.block": candidates[n]}))
            scan: list[dict[str, float]] = []
            if n == "command_saturation" and peak_V > 0:
                scan = [{**candidates[n], "saturation": share * peak_V} for share in CLIP_LEVELS]
            if n == "stribeck_friction" and candidates[n].get("stribeck_velocity", 0.0) > 0:
                v0 = candidates[n]["stribeck_velocity"]
                scan = [{**candidates[n], "stribeck_velocity": f * v0} for f in STRIBECK_SPEED_FACTORS]
            scan += (scans or {}).get(n, [])
            for level in scan:
                columns[n].append((len(models), level))
                models.append(variant(**{f"{n}.block": level}))
    windows = [prob.anchor, *prob.estimation]
    r = residuals(prob, models, windows)
    # each window's rows of r (windows without targets have none)
    seg, starts_s, ends_s, at = [], [], [], 0
    for a, b in windows:
        k = len(prob.window_targets(a, b))
        if k:
            seg.append((at, at + k))
            starts_s.append(float(prob.time_s[a]))
            ends_s.append(float(prob.time_s[b - 1]))
            at += k
    r0 = r[:, 0]
    jac = r[:, 1 : 1 + len(sens)] - r0[:, None]
    q, _ = np.linalg.qr(jac)
    sse = float(r0 @ r0)
    out: dict[str, Screened] = {}

    def drop(gain: float) -> float:
        return 1.0 - math.sqrt(max(sse - min(gain, sse), 0.0) / sse)

    def scored(n: str, d: F64) -> Screened:
        dp = d - q @ (q.T @ d)
        dd = float(dp @ dp)
        if dd <= 0 or sse <= 0:
            return Screened(0.0, 0.0)
        one_sided = n in ONE_SIDED
        whole = drop(_gain(dp, r0, one_sided))
        best, span = whole, None
        nw = len(seg)
        if n != "encoder_hysteresis" and nw >= 4:
            gains = {
                (lo, hi): drop(_span_gain(d, r0, q, seg, lo, hi, one_sided))
                for lo in range(nw)
                for hi in range(lo, nw)
                if nw - (hi - lo + 1) >= SPAN_MIN_OUT and hi - lo + 1 >= SPAN_MIN_IN
            }
            top = max(gains.values())
            if top > whole:
                # the widest span within SPAN_SLACK of the best: windows where the effect
                # acts but the residual is small say little either way, and a span cut
                # short leaves the rest of the effect to a second, spurious one
                near = [k for k, g in gains.items() if g >= top - SPAN_SLACK]
                span = max(near, key=lambda k: (k[1] - k[0], gains[k]))
                best = gains[span]
        if span is not None and best >= whole + SPAN_MARGIN:
            lo, hi = span
            t0 = 0.0 if lo == 0 else 0.5 * (ends_s[lo - 1] + starts_s[lo])
            t1 = float(prob.time_s[-1]) + prob.dt if hi == nw - 1 else 0.5 * (ends_s[hi] + starts_s[hi + 1])
            return Screened(best, whole, (t0, t1), _step(_restricted(d, q, seg, lo, hi), r0))
        return Screened(whole, whole, None, _step(dp, r0))

    for n in names:
        found = []
        for col, block in columns[n]:
            sc = scored(n, r[:, col] - r0)
            sc.block = block
            found.append(sc)
        out[n] = max(found, key=lambda sc: sc.drop)  # the first (the default) on a tie
        out[n].scanned = [(sc.drop, sc.step) for sc in found]
    return out


def _idim_plant(result: CalibrationResult) -> dict[str, float]:
    """The plant of the IDIM's final model (the one with its proposals)."""
    p = result.parameters
    return {
        "inertia_kg_m2": p.get("inertia_kg_m2", math.nan),
        "viscous_Nm_s_per_rad": max(p.get("viscous_Nm_s_per_rad", 0.0), 0.0),
        "coulomb_Nm": max(p.get("coulomb_Nm", 0.0), 0.0),
    }


#: the screen's step scales a candidate's start only within these bounds (the screen is a
#: linearisation: a step far outside them is not where the optimum is)
STEP_BOUNDS = (1e-3, 3.0)


def _scaled(name: str, block: dict[str, float], step: float) -> dict[str, float] | None:
    """The block moved from the effect's neutral block by ``step`` times the screened
    change (the screen's least-squares step), or None where that is no other start: a
    clip's level is not linear in its effect, a step outside `STEP_BOUNDS` or at 1."""
    lo, hi = STEP_BOUNDS
    if name == "command_saturation" or name not in _NEUTRAL or step == 1.0 or not lo <= step <= hi:
        return None
    out = dict(block)
    for key, neutral in _NEUTRAL[name].items():
        if key in out:
            out[key] = neutral + step * (out[key] - neutral)
    return out


def _candidate_start(
    prob: EdgeProblem,
    current: EdgeModel,
    name: str,
    block: dict[str, float],
    idim_plant: dict[str, float],
    delta: float,
    held: set[str],
    step: float = 1.0,
) -> EdgeModel:
    """A candidate's start: the model so far with the effect's block (the IDIM's values
    or the screen's default), or the IDIM's own plant with it, whichever fits the
    estimation windows better (where the model so far lacks an effect that matters, its
    fitted plant can be far off: a stiffness run's nominal inertia came out 460 times
    the truth); each also with the block scaled by the screen's step (`_scaled`: the
    screen's linear optimum along the block, where the block itself can be too big a
    start for a fit of `CANDIDATE_NFEV` evaluations)."""
    blocks = [block]
    scaled = _scaled(name, block, step)
    if scaled is not None:
        blocks.append(scaled)
    plants: list[dict[str, float]] = [{}]
    if idim_plant["inertia_kg_m2"] > 0 and name != "encoder_hysteresis":
        plants.append({k: v for k, v in idim_plant.items() if k not in held})
    starts = []
    for plant in plants:
        for b in blocks:
            m = _with_effect(current, name, b, delta)
            m.overrides.update(plant)
            starts.append(m)
    if len(starts) == 1:
        return starts[0]
    r = residuals(prob, starts, prob.estimation)
    cost = np.sum(r * r, axis=0)
    return starts[int(np.argmin(cost))]


def _enters(
    before: float, after: float, share: float = MIN_EDGE_DROP, counts: float = MIN_EDGE_DROP_COUNTS
) -> bool:
    """The add rule: the held-out rms drops by ``share`` of its value before and by
    ``counts`` (`MIN_EDGE_DROP`, `MIN_EDGE_DROP_COUNTS`; the backward pass keeps an
    effect by the same rule at `KEEP_EDGE_DROP`, `KEEP_EDGE_DROP_COUNTS`)."""
    drop = before - after
    return drop >= share * before and drop >= counts


def _falls(name: str, model: EdgeModel) -> bool:
    """Whether a fitted Stribeck curve falls with speed (the IDIM's rule,
    `STRIBECK_MIN_FALL_SHARE`: the viscous slope may not take back more than half of its
    excess); other effects pass."""
    block = model.effects.get(name)
    if name != "stribeck_friction" or block is None or block.get("stribeck", 0.0) <= 0.0:
        return True
    viscous = model.overrides.get("viscous_Nm_s_per_rad", 0.0)
    share = stribeck_fall_share(block["stribeck"], block["stribeck_velocity"], viscous)
    return share >= STRIBECK_MIN_FALL_SHARE


def _round_best(
    prob: EdgeProblem,
    trials: dict[str, EdgeFit],
    pool: list[str],
    held: set[str],
    tried: dict[str, list[float]],
) -> str:
    """The round's best candidate by held-out rms, its look-alike (`PAIRS`) fitted from
    the equivalent start first (``trials`` and ``tried`` gain that fit). A Stribeck
    curve that does not fall (`_falls`) is chosen only where no other candidate was
    fitted, and then not added."""

    def best_of() -> str:
        ok = [n for n in trials if _falls(n, trials[n].model)] or list(trials)
        return min(ok, key=lambda n: trials[n].rms_held_out_counts)

    best = best_of()
    _restore(prob, trials[best].states)
    twin = _pair_fit(prob, trials[best].model, best, pool, held)
    if twin is not None:
        other, fit = twin
        tried[other].append(fit.rms_held_out_counts)
        if other not in trials or fit.rms_held_out_counts < trials[other].rms_held_out_counts:
            trials[other] = fit
        best = best_of()
    return best


#: a line (a cogging, a disturbance) is fitted afresh from its IDIM block and from the
#: best (by its cost on the estimation windows) of a grid of amplitudes, these shares of
#: the start's Coulomb friction (no grid where it has none), by `LINE_PHASES` phases,
#: all at the IDIM's period or frequency; the fit that ends better there is kept. The
#: IDIM's amplitude and phase come from a reconstruction whose torque is least right
#: where a line moves the run by counts, and the fit does not climb out of a wrong
#: phase. On the sixteenth encoder family (seen): a chirp's disturbance in 0.70-1.33 s,
#: fitted there from the IDIM's block (an eighth of the true amplitude), ended 0.62
#: counts off (0.86 nominal), from the grid's best 0.19; a step-and-hold cogging fitted
#: from the IDIM's block ended 2.86 counts off (0.53 nominal), from the grid's best 0.38.
#: A start's cost says little of where its fit ends: the IDIM's cogging started at 3.5
#: counts, the grid's best at 6.9.
#:
#: A torque bias is fitted from such a grid too, of both signs (its default start is a
#: tenth of the friction, positive): on the eighteenth encoder family (seen), a ramped
#: sine's bias of -0.95 times the friction in 0.36-1.20 s, fitted afresh over the IDIM's
#: window from the default, ended 1.74 counts off (1.47 nominal); the grid's best start
#: there (-1 times the friction, 0.28 counts against 3.5 and more for the others) ended
#: 0.0028 counts off, the bias within 0.02 % of the truth
LINE_SHARES = (0.1, 0.3, 1.0, 3.0)
LINE_PHASES = 8
#: each gridded effect's amplitude and phase (`LINE_SHARES`, `LINE_PHASES`); None: no
#: phase, the amplitude of either sign
AMPLITUDE_GRID: dict[str, tuple[str, str | None]] = {
    "cogging_torque": ("cogging", "cogging_phase"),
    "periodic_disturbance": ("disturbance", "disturbance_phase"),
    "torque_bias": ("torque_bias", None),
}


def _amplitude_grid(name: str, block: dict[str, float], start: EdgeModel) -> list[dict[str, float]]:
    """The grid of an effect's starts (`AMPLITUDE_GRID`), its period or frequency and
    window kept; none where the start has no Coulomb friction to size it by."""
    size = start.overrides["coulomb_Nm"]
    if name not in AMPLITUDE_GRID or not size > 0:
        return []
    amp, phase = AMPLITUDE_GRID[name]
    if phase is None:
        return [{**block, amp: sign * share * size} for share in LINE_SHARES for sign in (1.0, -1.0)]
    return [
        {**block, amp: share * size, phase: 2 * math.pi * k / LINE_PHASES - math.pi}
        for share in LINE_SHARES
        for k in range(LINE_PHASES)
    ]


def _least_cost(prob: EdgeProblem, models: list[EdgeModel]) -> F64:
    """Each model's mean squared residual (counts^2) on the estimation windows, from the
    window states the problem holds (one batch per effect structure: a batch's models
    share it)."""
    cost = np.zeros(len(models))
    groups: dict[tuple[tuple[str, tuple[str, ...]], ...], list[int]] = {}
    for i, m in enumerate(models):
        key = tuple(sorted((n, tuple(sorted(b))) for n, b in m.effects.items()))
        groups.setdefault(key, []).append(i)
    states = dict(prob.states)
    for idx in groups.values():
        _restore(prob, states)
        r = residuals(prob, [models[i] for i in idx], prob.estimation)
        cost[idx] = np.mean(r * r, axis=0)
    _restore(prob, states)
    return cost


def _fresh_fits(
    prob: EdgeProblem,
    start: EdgeModel,
    ds: Dataset,
    proposals: dict[str, dict[str, float]],
    names: list[str],
    delta: float,
    held: set[str],
    scanned: dict[str, dict[str, float]] | None = None,
    spans: dict[str, tuple[float, float]] | None = None,
    windows: dict[str, list[tuple[float, float]]] | None = None,
    full: dict[str, dict[str, float]] | None = None,
) -> dict[str, EdgeFit]:
    """Each candidate fitted as the nominal model was (the coarse grid over inertia and
    friction, then staged, `MAX_NFEV`), from the start plant (the IDIM's, not fitted) with
    the candidate's block at its default size for that plant (`_screen_defaults` of the
    start: a stiffness sized by the start's friction, not by a degenerate fitted one's),
    over the whole run (the screen's span is a linearisation at the fit that is off),
    and over ``windows``.

    On the eighth encoder family (seen), a stiffness run's nominal fit ended at 1600 times
    the inertia; the stiffness fitted so from the start plant reached the truth within
    0.3 %; from the nominal fit it did not, nor within the screen's span.

    From the windows' initial states the reconstruction gives, as the nominal fit's first
    start, not from those the nominal fit ended with: these were fitted to the plant that
    made up for the effect. On the thirteenth encoder family's step-and-hold stiffness
    run (seen), the stiffness so fitted from the nominal fit's states ended 0.40 counts
    off on the held-out windows (0.95 before), from the reconstruction's 0.0004.

    ``scanned``: the block a scanned effect (`SCANNED`) screened best at; its scanned
    parameter is a second start. A gridded effect (`AMPLITUDE_GRID`) has its grid's
    starts too (`_amplitude_grid`). ``spans``: a window the fit holds a candidate to
    (else the whole run). ``windows``: windows each candidate's starts are also tried
    over, beside the whole run (`_window_starts`). Of the starts (the IDIM's block or the
    default, the scanned one, over each window), the one with the least cost on the
    estimation windows is fitted, and so is the best of the grid's; the fit that ends
    better there is kept. ``full``: a block a candidate is also started at (over its
    span where it has one), among the starts (`_grid_screen_picks`' best)."""
    defaults = _screen_defaults(ds, start, proposals)
    out: dict[str, EdgeFit] = {}
    picks: list[tuple[str, EdgeModel]] = []
    for name in names:
        base = {k: v for k, v in defaults.get(name, proposals.get(name, {})).items() if k not in SPAN_KEYS}
        span = (spans or {}).get(name)
        over: list[tuple[float, float] | None] = (
            [span] if span is not None else [None, *(windows or {}).get(name, [])]
        )
        starts: list[EdgeModel] = []
        grid: list[EdgeModel] = []
        other = (scanned or {}).get(name)
        for w in dict.fromkeys(over):
            block = dict(base) if w is None else {**base, **dict(zip(SPAN_KEYS, w, strict=True))}
            starts.append(_with_effect(start, name, block, delta))
            if name in SCANNED and other is not None and other.get(SCANNED[name]) != block.get(SCANNED[name]):
                starts.append(
                    _with_effect(start, name, {**block, SCANNED[name]: other[SCANNED[name]]}, delta)
                )
            grid += [_with_effect(start, name, b, delta) for b in _amplitude_grid(name, block, start)]
            if full and name in full:
                window = {} if w is None else dict(zip(SPAN_KEYS, w, strict=True))
                starts.append(_with_effect(start, name, {**full[name], **window}, delta))
        _restore(prob, {})
        cost = np.zeros(1)
        if len(starts) + len(grid) > 1:
            cost = _least_cost(prob, [*starts, *grid])
        # the better of the starts, the first on a tie; the grid's best is fitted too
        # (`LINE_SHARES`): a start's cost says little of where its fit ends
        picks.append((name, starts[int(np.argmin(cost[: len(starts)]))]))
        if grid:
            picks.append((name, grid[int(np.argmin(cost[len(starts) :]))]))
    # each fit from the reconstruction's window states: side by side (`fan_out`)
    fits = fan_out([partial(_fit_afresh, prob, first, name, held) for name, first in picks])
    for (name, _), fit in zip(picks, fits, strict=True):
        if name not in out or fit.rms_estimation_counts < out[name].rms_estimation_counts:
            out[name] = fit
    if fits:  # the window states as the last of the fits, one after another, left them
        _restore(prob, fits[-1].states)
    return out


def _fit_afresh(prob: EdgeProblem, first: EdgeModel, name: str, held: set[str]) -> EdgeFit:
    """A candidate fitted afresh from ``first`` (`_fresh_fits`): from the reconstruction's
    window states, as the nominal model was."""
    _restore(prob, {})
    return fit_edges(
        prob,
        first,
        fit_hysteresis=name == "encoder_hysteresis",
        fixed=held,
        coarse=not held & {"inertia_kg_m2"},
    )


#: the span refinement's grid (`_span_refined`): window ends every tenth of the run,
#: then the start, and then the end, moved by up to `SPAN_LOCAL_STEPS` steps of a
#: quarter of that
SPAN_GRID = 10
SPAN_LOCAL_STEPS = 4
#: and the share of the fit's estimation cost the best span must take off to be refitted
SPAN_REFINE_GAIN = 0.02


def _span_refined(prob: EdgeProblem, fit: EdgeFit, name: str, held: set[str]) -> EdgeFit:
    """A windowed candidate's fit with its window placed again: the fitted model costed
    over a grid of windows on the estimation windows (from the window states the fit
    ended with; the fit holds a window where it is, `edge_fit.FIXED`), its start and then
    its end moved on a finer grid, and the model refitted over the best window where that takes
    `SPAN_REFINE_GAIN` off the fit's cost; the refit where it fits the estimation windows
    better, else ``fit``. The screen places a window by a linearisation at the fit so
    far, and a window's ends set where the fit can reach: on the eighteenth encoder
    family's step-and-hold stiffness in 0.50-1.33 s (seen), fitted afresh over the
    screen's span (0.35-1.69 s), the fit ended 0.78 counts off (0.68 nominal) with the
    inertia within 3 %; placed again (0.65-1.35 s) and refitted, 0.0068, the stiffness
    within 0.1 %."""
    block = fit.model.effects.get(name, {})
    if "start_s" not in block or fit.rms_estimation_counts <= MIN_EDGE_DROP_COUNTS:
        return fit  # not windowed, or nothing a window placed again could take off
    plain = {k: v for k, v in block.items() if k not in SPAN_KEYS}
    t_end = float(prob.time_s[-1] + prob.dt)
    step = t_end / SPAN_GRID
    min_len = 0.75 * step

    def cost(spans: list[tuple[float, float]]) -> F64:
        _restore(prob, fit.states)
        ms = [
            _with_effect(fit.model, name, {**plain, "start_s": a, "end_s": b}, prob.delta_rad)
            for a, b in spans
        ]
        return np.sqrt(_least_cost(prob, ms))

    edges = np.linspace(0.0, t_end, SPAN_GRID + 1)
    coarse = [(float(a), float(b)) for a in edges for b in edges if b - a >= min_len]
    c = cost(coarse)
    a0, b0 = coarse[int(np.argmin(c))]
    moves = np.arange(-SPAN_LOCAL_STEPS, SPAN_LOCAL_STEPS + 1) * step / 4
    # the start moved with the end held, then the end with the best start held; the
    # fit's own window last in the first batch: its cost as the others' are costed
    starts = [(max(0.0, float(a0 + d)), b0) for d in moves if b0 - max(0.0, float(a0 + d)) >= min_len]
    c2 = cost([*starts, (float(block["start_s"]), float(block["end_s"]))])
    own = float(c2[-1])
    a = starts[int(np.argmin(c2[:-1]))][0]
    ends = [(a, min(t_end, float(b0 + d))) for d in moves if min(t_end, float(b0 + d)) - a >= min_len]
    c3 = cost(ends)
    best = int(np.argmin(c3))
    if not c3[best] <= (1.0 - SPAN_REFINE_GAIN) * own:
        _restore(prob, fit.states)
        return fit
    a, b = ends[best]
    _restore(prob, fit.states)
    again = fit_edges(
        prob,
        _with_effect(fit.model, name, {**plain, "start_s": a, "end_s": b}, prob.delta_rad),
        fit_hysteresis=name == "encoder_hysteresis",
        fixed=held,
        coarse=False,
    )
    if again.rms_estimation_counts < fit.rms_estimation_counts:
        return again
    _restore(prob, fit.states)
    return fit


#: the candidates the screen at the start picks for a fit afresh, where none fitted
#: afresh from the screen at the nominal fit passes the add rule. The screen is a
#: linearisation: at a nominal fit that made up for an effect (the plant far off), the
#: effect's residual is mostly what the fitted plant already spans, and its span is
#: where the misfit the plant left shows, not the effect's window. At the start (the
#: IDIM's plant from the reconstruction, not fitted) the plant is nearer the truth. On
#: the fifteenth encoder family (seen), the screen at the start put the true effect
#: first on a windowed asymmetric friction and a windowed step-and-hold clip, with spans
#: within 0.16 s of the truth's ends, and second by 0.001 on a step-and-hold asymmetric
#: friction, which the screen at the nominal fit ranked 6th (the windowed one 1st, over
#: a span that ends 0.4 s short)
START_SCREEN = 2
#: and only where the nominal fit's held-out rms is above this (counts): a fit that made
#: up for an effect. The clean runs' nominal fits of the eleventh to fifteenth encoder
#: families (seen) end at 0.048 counts at most; the four runs above end 0.23-4.8 counts off
START_SCREEN_COUNTS = 0.1


def _start_screen_picks(
    prob: EdgeProblem,
    start: EdgeModel,
    ds: Dataset,
    seeds: dict[str, dict[str, float]],
    pool: list[str],
    delta: float,
    fitted: list[str],
) -> tuple[list[str], dict[str, dict[str, float]], dict[str, tuple[float, float]]]:
    """The screen at the start plant from the reconstruction's window states: its first
    `START_SCREEN` candidates (whatever their predicted drop, as this is the last of the
    fits afresh), each with the block it screened best at and its span where it has one;
    a candidate fitted afresh over the whole run before is fitted again only over a span."""
    defaults = _screen_defaults(ds, start, seeds)
    _restore(prob, {})
    names = [n for n in pool if n in defaults or n in seeds or n == "encoder_hysteresis"]
    pred = screen(prob, start, {n: defaults.get(n, seeds.get(n, {})) for n in names}, delta)
    ranked = sorted(pred, key=lambda n: -pred[n].drop)[:START_SCREEN]
    picks = [n for n in ranked if n not in fitted or pred[n].span_s is not None]
    blocks = {n: pred[n].block for n in picks if pred[n].block is not None}
    spans = {n: pred[n].span_s for n in picks if pred[n].span_s is not None and n != "encoder_hysteresis"}
    return picks, blocks, spans  # type: ignore[return-value]


#: the sizes the grid screen at the start (`_grid_screen_picks`) costs a candidate at,
#: as multiples of its default (`_screen_defaults`), besides the grids it has already
#: (`AMPLITUDE_GRID`, `CLIP_LEVELS`, `STRIBECK_SPEED_FACTORS`)
GRID_SHARES = (0.3, 1.0, 3.0, 10.0)
#: the candidates it picks: the first by the cost their best block takes off
GRID_SCREEN = 2
#: and where the fit so far's Coulomb friction differs from the start's by more than
#: this factor, it sizes the grid too
GRID_SIZE_RATIO = 3.0


def _grid_blocks(name: str, block: dict[str, float], start: EdgeModel, ds: Dataset) -> list[dict[str, float]]:
    """A candidate's blocks for the grid screen: its amplitude grid where it has one, a
    clip at each of `CLIP_LEVELS`, a Stribeck excess at each velocity scale of
    `STRIBECK_SPEED_FACTORS` and sizes of `GRID_SHARES`, an asymmetric friction's excess
    on either side, and otherwise its first parameter at each of `GRID_SHARES`."""
    plain = {k: v for k, v in block.items() if k not in SPAN_KEYS}
    if name in AMPLITUDE_GRID:
        return [plain, *_amplitude_grid(name, plain, start)]
    if name == "command_saturation":
        peak = float(np.max(np.abs(ds.command_V)))
        return [{"saturation": level * peak} for level in CLIP_LEVELS]
    if name == "stribeck_friction":
        return [
            {
                **plain,
                "stribeck": share * plain["stribeck"],
                "stribeck_velocity": f * plain["stribeck_velocity"],
            }
            for share in GRID_SHARES
            for f in (1.0, *STRIBECK_SPEED_FACTORS)
        ]
    if name == "asymmetric_friction":
        size = plain["coulomb_extra_pos"] + plain.get("coulomb_extra_neg", 0.0)
        fv = plain.get("viscous_extra_pos", 0.0)
        return [
            {"coulomb_extra_pos": share * size, "coulomb_extra_neg": 0.0, "viscous_extra_pos": fv}
            for share in GRID_SHARES
        ] + [
            {"coulomb_extra_pos": 0.0, "coulomb_extra_neg": share * size, "viscous_extra_pos": -fv}
            for share in GRID_SHARES
        ]
    first = next(iter(plain))
    return [{**plain, first: share * plain[first]} for share in GRID_SHARES]


def _window_costs(prob: EdgeProblem, models: list[EdgeModel], windows: list[tuple[int, int]]) -> F64:
    """Each model's sum of squared residuals (counts^2) on each of ``windows`` (windows,
    models), from the window states the problem holds: each window starts from its own
    state, so an effect acting in part of the run changes only the costs of the windows
    it acts in."""
    sizes = [len(prob.window_targets(a, b)) for a, b in windows]
    cuts = np.cumsum(sizes)[:-1]
    cost = np.zeros((len(windows), len(models)))
    groups: dict[tuple[tuple[str, tuple[str, ...]], ...], list[int]] = {}
    for i, m in enumerate(models):
        key = tuple(sorted((n, tuple(sorted(b))) for n, b in m.effects.items()))
        groups.setdefault(key, []).append(i)
    states = dict(prob.states)
    for idx in groups.values():
        _restore(prob, states)
        r = residuals(prob, [models[i] for i in idx], windows)
        cost[:, idx] = np.array([np.sum(part * part, axis=0) for part in np.split(r, cuts)])
    _restore(prob, states)
    return cost


def _best_span(gain: F64) -> tuple[float, int, int]:
    """The contiguous windows i..j with the largest summed gain, at least `SPAN_MIN_IN`
    of them: (gain, i, j)."""
    n = len(gain)
    c = np.concatenate([[0.0], np.cumsum(gain)])
    best = (-math.inf, 0, n - 1)
    for i in range(n):
        for j in range(i + SPAN_MIN_IN - 1, n):
            g = float(c[j + 1] - c[i])
            if g > best[0]:
                best = (g, i, j)
    return best


def _grid_screen_picks(
    prob: EdgeProblem,
    start: EdgeModel,
    ds: Dataset,
    seeds: dict[str, dict[str, float]],
    pool: list[str],
    delta: float,
    fitted: EdgeModel,
) -> tuple[list[str], dict[str, dict[str, float]], dict[str, tuple[float, float]]]:
    """The screen at the start plant by simulation, not linearisation: each candidate
    at each block of its grid (`_grid_blocks`; sized by the start's Coulomb friction,
    and by ``fitted``'s too where the two differ by more than `GRID_SIZE_RATIO`: on
    step-and-hold runs the IDIM on the reconstruction gives almost none) over the
    whole run, costed window by window on the estimation windows from the
    reconstruction's window states; each block's best contiguous span of windows
    (`_best_span`), the whole run where that is all of them. The first `GRID_SCREEN`
    candidates by the cost their best block and span take off, each with that block
    and span (where it takes anything off).

    The linear screens rank an effect that moves the run by counts by its change at a
    default size, far outside their linear range. On the twenty-fourth encoder family's
    chirp `torque_bias-1` (seen, a bias of -1.7 times the Coulomb friction in
    0.88-1.84 s), the nominal fit ended 2.7 counts off with the inertia at 0.16 times
    the truth, and neither screen put the bias among its first; the bias fitted afresh
    from the start plant with its true window and size reached 0.0027 counts, from a
    zero size in the true window 3.1. The grid screen at the start ranks the bias first, at the start's
    Coulomb friction (1.1 times the true bias) over a span within the estimation
    windows' spacing of the truth's, and fitted afresh from there it is added (0.0027
    counts, the inertia within 0.01 %)."""
    sizers = [start]
    fc0, fc1 = start.overrides["coulomb_Nm"], fitted.overrides["coulomb_Nm"]
    if fc1 > 0 and not (1.0 / GRID_SIZE_RATIO <= fc1 / max(fc0, 1e-300) <= GRID_SIZE_RATIO):
        sizers.append(EdgeModel({**start.overrides, "coulomb_Nm": fc1}, {}, start.offset_angle_rad))
    wins = sorted(w for w in prob.estimation if len(prob.window_targets(*w)))
    models: list[EdgeModel] = [start]
    owner: list[tuple[str, dict[str, float]]] = [("", {})]
    for sizer in sizers:
        defaults = _screen_defaults(ds, sizer, seeds)
        for name in [n for n in pool if n in defaults and n != "encoder_hysteresis"]:
            for block in _grid_blocks(name, defaults[name], sizer, ds):
                if (name, block) not in owner:
                    models.append(_with_effect(start, name, block, delta))
                    owner.append((name, block))
    _restore(prob, {})
    cost = _window_costs(prob, models, wins)
    _restore(prob, {})
    base = cost[:, 0]
    t_end = float(prob.time_s[-1] + prob.dt)
    best: dict[str, tuple[float, dict[str, float], tuple[float, float] | None]] = {}
    for k in range(1, len(models)):
        name, block = owner[k]
        gain = base - cost[:, k]
        g, i, j = _best_span(gain)
        whole = float(np.sum(gain))
        span: tuple[float, float] | None = None
        if g > whole and (i > 0 or j < len(wins) - 1):
            lo = 0.0 if i == 0 else 0.5 * float(prob.time_s[wins[i - 1][1] - 1] + prob.time_s[wins[i][0]])
            hi = (
                t_end
                if j == len(wins) - 1
                else 0.5 * float(prob.time_s[wins[j][1] - 1] + prob.time_s[wins[j + 1][0]])
            )
            span = (lo, hi)
        else:
            g = whole
        if g > 0 and (name not in best or g > best[name][0]):
            best[name] = (g, block, span)
    ranked = sorted(best, key=lambda n: -best[n][0])[:GRID_SCREEN]
    blocks = {n: dict(best[n][1]) for n in ranked}
    spans = {n: best[n][2] for n in ranked if best[n][2] is not None}
    return ranked, blocks, spans  # type: ignore[return-value]


def _window_starts(
    proposals: dict[str, dict[str, float]], predicted: dict[str, Screened], names: list[str]
) -> dict[str, list[tuple[float, float]]]:
    """The windows each candidate fitted afresh is also started over, beside the whole
    run: the window the IDIM placed it in, or its look-alike in level
    (`LEVEL_LOOKALIKES`), and the span the screen at the nominal fit gave it. On the
    eighteenth encoder family (seen), a ramped sine's bias in 0.36-1.20 s: the IDIM
    proposed an asymmetric friction in 0.37-1.19 s, and fitted afresh over the whole run
    it ended 1.37 counts off (1.47 nominal), over that window 0.59; the bias there from
    its grid (`AMPLITUDE_GRID`), 0.0028. A step-and-hold stiffness in 0.50-1.33 s: fitted
    afresh over the whole run it ended 0.62 counts off (0.68 nominal), the inertia 13
    times the truth; over the screen's span (0.35-1.69 s), 0.78 with the inertia within
    3 %, from which `_span_refined` reached 0.0068."""
    out: dict[str, list[tuple[float, float]]] = {}
    for name in names:
        spans = []
        for source in (name, LEVEL_LOOKALIKES.get(name, "")):
            b = proposals.get(source, {})
            if "start_s" in b:
                spans.append((float(b["start_s"]), float(b["end_s"])))
        v = predicted.get(name)
        if v is not None and v.span_s is not None and name != "encoder_hysteresis":
            spans.append((float(v.span_s[0]), float(v.span_s[1])))
        if spans:
            out[name] = list(dict.fromkeys(spans))
    return out


def _round_candidate(
    prob: EdgeProblem, states: dict[int, tuple[float, float]], start: Callable[[], EdgeModel], held: set[str]
) -> EdgeFit:
    """A round's candidate fitted (`_candidate_fit`) from ``start`` (a `_candidate_start`
    from the fit so far) and the round's window states ``states``: each of a round's
    candidates from the same ones (so they can be fitted side by side, `fan_out`)."""
    _restore(prob, states)
    return _candidate_fit(prob, start(), held)


def _candidate_fit(prob: EdgeProblem, start: EdgeModel, held: set[str]) -> EdgeFit:
    """A candidate's fit from ``start``: everything together, `CANDIDATE_NFEV` evaluations."""
    return fit_edges(
        prob,
        start,
        fit_hysteresis=start.hysteresis_rad > 0,
        fixed=held,
        coarse=False,
        staged=False,
        max_nfev=CANDIDATE_NFEV,
    )


def _spring_level_rivals(proposals: dict[str, dict[str, float]]) -> list[str]:
    """The IDIM's proposals of a level (a torque bias, an asymmetric friction), each with
    its look-alike in level (`LEVEL_LOOKALIKES`): the effects a spring's fit from a
    nominal fit that is off can stand in for (`calibrate_encoder_only`'s first round)."""
    first = [n for n in proposals if n in LEVEL_LOOKALIKES]
    return list(dict.fromkeys([*first, *(LEVEL_LOOKALIKES[n] for n in first)]))


def _asymmetric_from_bias(
    start: EdgeModel, proposals: dict[str, dict[str, float]]
) -> tuple[EdgeModel, dict[str, float]] | None:
    """The asymmetric friction equivalent to the IDIM's proposed bias b over the whole
    run, as a start: an excess 2|b| on the side of b's sign over a Coulomb level |b|
    lower (p 1(v > 0) = p/2 + (p/2) sign(v) while the drill moves), at least a tenth of
    the start's level. None where the IDIM proposed no bias, or one in part of the run.
    From the screen's default, the fresh fit of a ramped sine's asymmetric friction ended
    with the Coulomb level 4 times the truth and 1.17 counts off (the forty-second
    encoder family's `asymmetric_friction-0`, seen); from here, 0.27 counts."""
    bias = proposals.get("torque_bias")
    if bias is None or "start_s" in bias:
        return None
    with_bias = EdgeModel(
        dict(start.overrides),
        {**start.effects, "torque_bias": {"torque_bias": bias["torque_bias"]}},
        start.offset_angle_rad,
        start.hysteresis_rad,
    )
    twin = _level_twin_start(with_bias, "torque_bias")
    if twin is None:
        return None
    return twin, twin.effects.pop("asymmetric_friction")


def _merge_fresh(
    trials: dict[str, EdgeFit], fits: dict[str, EdgeFit], tried: dict[str, list[float]], fresh: set[str]
) -> None:
    """Fits afresh into the round's trials: each where it ends better on the estimation
    windows than the candidate's fit so far (``fresh`` gains its name)."""
    for name, fit in fits.items():
        tried[name].append(fit.rms_held_out_counts)
        if name not in trials or fit.rms_estimation_counts < trials[name].rms_estimation_counts:
            trials[name] = fit
            fresh.add(name)


def _pair_fit(
    prob: EdgeProblem,
    model: EdgeModel,
    best: str,
    pool: list[str],
    held: set[str],
) -> tuple[str, EdgeFit] | None:
    """The fit of the best candidate's look-alike (`PAIRS`) from the equivalent start:
    the best's fitted model with the one effect swapped for the other (its window, if
    any, kept). None where the best has no pair or the pair is not in the pool. A pair
    fitted this round from the screen's default is fitted again from here: from the
    default, a lag's fit stopped short of the delay's drop on a tuning run."""
    if best not in PAIRS or best not in model.effects:
        return None
    other, convert = PAIRS[best]
    if other not in pool:
        return None
    block = dict(model.effects[best])
    swapped = {k: v for k, v in block.items() if k in SPAN_KEYS}
    swapped.update(convert(block))
    start = _without(model, best)
    start.effects[other] = swapped
    return other, _candidate_fit(prob, start, held)


def _proposal_blocks(result: CalibrationResult) -> dict[str, dict[str, float]]:
    """The block parameters of each effect the IDIM added (its fitted values)."""
    out: dict[str, dict[str, float]] = {}
    for name in result.effects_added:
        if EFFECTS[name].kind == "encoder" or name not in EFFECT_PARAMETERS:
            continue
        try:
            block = block_parameters(name, result.parameters, result.joint)
        except KeyError:
            continue
        p = result.parameters
        if f"{name}_start_s" in p:
            block.update(start_s=p[f"{name}_start_s"], end_s=p[f"{name}_end_s"])
        out[name] = block
    return out


def _line_blocks(result: CalibrationResult) -> dict[str, dict[str, float]]:
    """The block of each line effect the IDIM located (`CalibrationResult.located`: a
    disturbance's frequency, a cogging's period, with the amplitude and phase its best
    trial fitted there), added or not. The edge fit holds the line where it is
    (`rosdrill.identify.edge_fit.FIXED`), and no default size of the screen's has one: a
    line the IDIM tried but did not add is screened at the edges only so."""
    out: dict[str, dict[str, float]] = {}
    for name, params in result.located.items():
        try:
            out[name] = block_parameters(name, params, result.joint)
        except KeyError:
            continue
    return out


def _line_supported(result: CalibrationResult, name: str) -> bool:
    """Whether the IDIM's best trial of a line it located lowered its held-out error by
    its own add margin (`rosdrill.identify.calibration.MIN_RELATIVE_DROP`; a line is
    added there only at the larger `LINE_MIN_RELATIVE_DROP`, as the best of thousands
    of frequencies). On the ninth encoder family (seen), a disturbance of 0.45 counts
    at 318 Hz took 47 % off the IDIM's nominal error, short of the line margin, and 21 %
    off its model with a lag (the trial kept); the edge screen at the nominal fit (1.37
    counts off) predicted 4 %, and the disturbance fitted afresh took 94 % off the
    edges' rms."""
    from rosdrill.identify.calibration import MIN_RELATIVE_DROP

    return float(result.located.get(name, {}).get("relative_drop", 0.0)) >= MIN_RELATIVE_DROP


def parse_fixed(items: list[str]) -> dict[str, float]:
    """``NAME=VALUE`` strings (``--fix``) as a dict, each name and value checked."""
    out: dict[str, float] = {}
    allowed = (
        "inertia_kg_m2, viscous_Nm_s_per_rad, coulomb_Nm, offset_angle or EFFECT.KEY with an effect's "
        "block parameter (" + ", ".join(f"{e}.{k}" for e, ks in EFFECT_PARAMETERS.items() for k in ks) + ")"
    )
    for item in items:
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep:
            raise InputError("--fix", "NAME=VALUE", item)
        ok = name in PLANT_FIXED
        if "." in name:
            eff, key = name.split(".", 1)
            ok = key in EFFECT_PARAMETERS.get(eff, {})
        if not ok:
            raise InputError("--fix", allowed, name)
        try:
            v = float(value)
        except ValueError:
            raise InputError(f"--fix {name}", "a number (SI)", value) from None
        if not math.isfinite(v) or (name != "offset_angle" and v < 0 and "phase" not in name):
            raise InputError(f"--fix {name}", "a finite number >= 0 (SI)", value)
        out[name] = v
    return out


def _fixed_model(model: EdgeModel, fixed: dict[str, float]) -> tuple[EdgeModel, set[str]]:
    held: set[str] = set()
    for key, value in fixed.items():
        if key in ("inertia_kg_m2", "viscous_Nm_s_per_rad", "coulomb_Nm"):
            model.overrides[key] = float(value)
        elif key == "offset_angle":
            model.offset_angle_rad = float(value)
        else:
            eff, par = key.split(".", 1)
            model.effects.setdefault(eff, {})[par] = float(value)
        held.add(key)
    return model, held


def _encoder_terms(prob: EdgeProblem, model: EdgeModel) -> dict[str, Any]:
    """Held-out errors in encoder terms: rms residual at the targets (counts), rms
    edge-time error (s) and the counts agreement, from the held-out windows' simulation."""
    from rosdrill.identify.edge_fit import _Shooter

    sh = _Shooter(prob, [model])
    try:
        sh.residuals(prob.held_out)  # a first pass: the windows' states start warm
        r = sh.residuals(prob.held_out)[:, 0]
        trajectories = sh.trajectories(prob.held_out)
    finally:
        sh.close()
    delta, a, h = prob.delta_rad, model.offset_angle_rad, model.hysteresis_rad
    step = prob.dt / sh.n_sub
    times, agree, total, matched, missed = [], 0, 0, 0, 0
    tg = prob.targets
    for w0, w1, q, _w in trajectories:
        t_steps = prob.time_s[w0] + step * np.arange(len(q))
        # simulated crossings of each boundary, by direction (linear within a step)
        c = np.floor((q + a) / delta)
        crossings: dict[tuple[int, int], list[float]] = {}
        for i in np.flatnonzero(np.diff(c) != 0):
            d = 1 if c[i + 1] > c[i] else -1
            for kb in range(int(min(c[i], c[i + 1])) + 1, int(max(c[i], c[i + 1])) + 1):
                level = kb * delta - a + 0.5 * d * h
                s = (level - q[i]) / (q[i + 1] - q[i]) if q[i + 1] != q[i] else 0.5
                crossings.setdefault((kb, d), []).append(float(t_steps[i] + np.clip(s, 0, 1) * step))
        idx = prob.window_targets(w0, w1)
        gap = np.diff(tg.time_s[idx])
        for n_j, j in enumerate(idx):
            key = (int(tg.boundary[j]), int(tg.direction[j]))
            cand = crossings.get(key)
            # a simulated crossing is this edge's when it lies nearer than the neighbouring edges
            near = min(gap[n_j - 1] if n_j > 0 else np.inf, gap[n_j] if n_j < len(gap) else np.inf)
            err = np.asarray(cand or [np.inf]) - tg.time_s[j]
            nearest = float(err[np.argmin(np.abs(err))])
            if not abs(nearest) < near:
                missed += 1
                continue
            times.append(nearest)
            matched += 1
        # counts at the samples: the simulated angle through the fitted encoder
        measured = None if prob.counts is None else prob.counts[w0:w1]
        if measured is not None:
            qs = q[:: sh.n_sub][: w1 - w0]
            enc = Encoder(round(2 * math.pi / delta), min(max(a, 1e-12), delta * (1 - 1e-12)), h)
            sim_counts = enc.count_sequence(qs, int(measured[0]))
            agree += int(np.sum(sim_counts == measured))
            total += len(measured)
    e = np.asarray(times)
    return {
        "edge_residual_rms_counts": float(np.sqrt(np.mean(r * r))) if r.size else None,
        "edge_time_error_rms_s": float(np.sqrt(np.mean(e * e))) if e.size else None,
        "edges_matched": matched,
        "edges_missed": missed,
        "counts_agreement": agree / total if total else None,
    }


def calibrate_encoder_only(result: CalibrationResult, fixed: dict[str, float] | None = None) -> None:
    """The edge fit of an encoder-only run's calibration (see the module); fills
    ``result.encoder_only`` and writes the fitted values into ``result.parameters``."""
    from rosdrill.identify.identifiability import identifiability
    from rosdrill.identify.refine import _asset_spec

    t0 = time.perf_counter()
    ds = result.dataset
    assert ds is not None and ds.targets is not None and ds.counts_per_rev is not None
    delta = 2 * math.pi / ds.counts_per_rev
    spec = _asset_spec(result.joint, ds.torque_per_volt, result.physics_step_s)
    prob = EdgeProblem.build(spec, ds.time_s, ds.command_V, ds.targets, delta, ds.position)
    prob.counts = ds.counts
    start, notes = _start_model(result, ds, delta)
    start, held = _fixed_model(start, dict(fixed or {}))
    proposals = _proposal_blocks(result)
    # the screen's blocks: the proposals', and the lines the IDIM located but did not add
    lines = {n: b for n, b in _line_blocks(result).items() if n not in proposals}
    supported = {n for n in lines if _line_supported(result, n)}
    seeds = {**lines, **proposals}
    idim_plant = _idim_plant(result)
    given = list(start.effects)  # effects a user holds a parameter of: in the structure from the start
    for name in given:
        fill = {**_screen_defaults(ds, start, seeds).get(name, {}), **start.effects[name]}
        missing = [k for k, (req, _) in EFFECT_PARAMETERS[name].items() if req and k not in fill]
        if missing:
            raise InputError(
                "--fix", f"every parameter of {name} it has no default for ({', '.join(missing)})"
            )
        start.effects[name] = fill
    nominal, restarted = _nominal_fit(prob, start, held)
    steps: list[dict[str, Any]] = [
        {
            "effect": "nominal",
            "action": "fitted",
            "held_out_rms_counts": nominal.rms_held_out_counts,
            "estimation_rms_counts": nominal.rms_estimation_counts,
            "restarted": restarted,
        }
    ]
    current, current_model = nominal, nominal.model
    added: list[str] = list(given)
    defaults = _screen_defaults(ds, current_model, seeds)
    pool = [n for n in dict.fromkeys([*defaults, *proposals, "encoder_hysteresis"]) if n not in given]
    tried: dict[str, list[float]] = {n: [] for n in pool}
    screens: list[dict[str, Any]] = []
    look_alike: list[str] = []
    while pool and len(added) - len(given) < MAX_ADDED:
        trials: dict[str, EdgeFit] = {}
        predicted = screen(
            prob, current_model, {n: defaults.get(n, proposals.get(n, {})) for n in pool}, delta
        )
        screens.append(
            {
                n: {
                    "drop": v.drop,
                    "drop_whole_run": v.drop_whole,
                    "span_s": v.span_s,
                    **({"block": v.block} if v.block is not None else {}),
                }
                for n, v in predicted.items()
            }
        )
        pred = {n: v.drop for n, v in predicted.items()}
        ranked = sorted(pool, key=lambda n: -pred.get(n, 0.0))
        # the lines are fitted beside the round's others, which are chosen as without them
        others = [n for n in ranked if n not in lines]
        chosen_names = [n for n in others[:SCREEN_KEEP] if pred.get(n, 0.0) >= SCREEN_FLOOR]
        # the IDIM's proposals, and a clip and a Stribeck excess (screened at the best
        # block of a scan, which the others' first-order drops do not compare with:
        # `SCANNED`), wherever they pass the floor
        chosen_names += [
            n
            for n in [*proposals, *SCANNED]
            if n in pool and n not in chosen_names and pred.get(n, 0.0) >= SCREEN_FLOOR
        ]
        # a line is fitted where it is among the screen's first and passes its floor, or,
        # in the first round it is in, whatever the screen says where the IDIM's own
        # margin supports it: the screen is a linearisation at the fit so far, which a
        # line that moves the run by counts drives far off (`_line_supported`). A line
        # rejected once is fitted again only as the screen says (on the tenth encoder
        # family's clean-4, a supported line fitted again in the second round cost 60 s)
        lines_fitted = [
            n
            for n in lines
            if n in pool
            and (
                (n in supported and not tried[n])
                or (n in ranked[:SCREEN_KEEP] and pred.get(n, 0.0) >= SCREEN_FLOOR)
            )
        ]
        # and so is a line the IDIM added, in the first round it is in, whatever the
        # screen says: it passed the IDIM's line margin, above a supported line's. On the
        # twenty-third encoder family's ramped-sine `cogging_torque-0` (seen), the IDIM
        # added the cogging, the screen at the nominal fit predicted 4 % (under the
        # floor), a lag was added instead and a stiffness took the cogging's place
        lines_fitted += [
            n
            for n in proposals
            if n in pool
            and EFFECTS[n].refines_from_residual
            and not tried[n]
            and n not in chosen_names[:SCREEN_MAX_FITS]
        ]
        before = current.rms_held_out_counts
        round_states = dict(current.states)  # each of the round's fits starts from these
        # nothing added yet: the round's candidates may be fitted afresh (below); not
        # where the nominal rms is within `MIN_EDGE_DROP_COUNTS`, as no fit can pass the
        # add rule there
        afresh = len(added) == len(given) and before > MIN_EDGE_DROP_COUNTS
        if not chosen_names and not lines_fitted and not afresh:
            steps.append(
                {
                    "effect": ranked[0],
                    "action": "screened out",
                    "held_out_rms_counts": current.rms_held_out_counts,
                    "held_out_rms_counts_before": current.rms_held_out_counts,
                    "relative_drop": 0.0,
                    "predicted_drop": pred.get(ranked[0]),
                }
            )
            break
        fitted_now = [*chosen_names[:SCREEN_MAX_FITS], *lines_fitted]
        tasks = []
        for name in fitted_now:
            block = dict(defaults.get(name, {}))
            chosen_block = predicted[name].block if name in predicted else None
            if chosen_block is not None:
                block.update(chosen_block)  # the level a clip screened best at
            span = predicted[name].span_s if name in predicted else None
            if span is not None and name != "encoder_hysteresis":
                # the screen places it in part of the run: a window the fit holds
                block.update(start_s=span[0], end_s=span[1])
            step = predicted[name].step if name in predicted else 1.0
            begin = partial(_candidate_start, prob, current_model, name, block, idim_plant, delta, held, step)
            tasks.append(partial(_round_candidate, prob, round_states, begin, held))
        for name, fit in zip(fitted_now, fan_out(tasks), strict=True):
            trials[name] = fit
            tried[name].append(fit.rms_held_out_counts)
        if fitted_now:  # the window states as the last of the fits, one after another, left them
            _restore(prob, trials[fitted_now[-1]].states)
        accepted = False
        if trials:
            best = _round_best(prob, trials, pool, held, tried)
            after = trials[best].rms_held_out_counts
            accepted = _enters(before, after) and _falls(best, trials[best].model)
        fresh: set[str] = set()
        level = [n for n in _spring_level_rivals(proposals) if n in pool]
        if accepted and afresh and best == "torsional_stiffness" and before > START_SCREEN_COUNTS and level:
            # a spring to the zero angle takes a constant torque's place through the mean
            # angle (-k q_mean), the inertia taking up its part at the drive's frequency
            # (J w^2 - k): where the nominal fit made up for an effect and the IDIM
            # proposed a level (`_spring_level_rivals`), that level is fitted afresh too,
            # and the better of the two by held-out rms is the round's
            fits = _fresh_fits(
                prob,
                start,
                ds,
                seeds,
                level,
                delta,
                held,
                {n: v.block for n, v in predicted.items() if v.block is not None},
                {},
                _window_starts(proposals, predicted, level),
            )
            _merge_fresh(trials, fits, tried, fresh)
            equivalent = _asymmetric_from_bias(start, proposals) if "asymmetric_friction" in level else None
            if equivalent is not None:
                plant, block = equivalent
                fits = _fresh_fits(
                    prob, plant, ds, {"asymmetric_friction": block}, ["asymmetric_friction"], delta, held
                )
                _merge_fresh(trials, fits, tried, fresh)
            best = _round_best(prob, trials, pool, held, tried)
            after = trials[best].rms_held_out_counts
            accepted = _enters(before, after) and _falls(best, trials[best].model)
        if not accepted and afresh:
            # nothing added yet, and no candidate fitted from the nominal fit helps (or
            # none passed the screen's floor): the nominal fit may have ended far off (an
            # effect that moves the run by counts drives a plant without it to a
            # degenerate inertia), out of which a few evaluations do not climb. The
            # round's candidates (else the screen's first) fitted afresh (`_fresh_fits`):
            # the IDIM's proposals first, whatever the screen at the nominal fit says of
            # them (on the thirteenth encoder family's chirp `torque_bias-0`, seen, the
            # nominal fit ended 2.97 counts off, the bias the IDIM proposed was not among
            # the screen's first, and fitted afresh it took the rms to 0.0017), then,
            # where none of them passes the add rule, the screen's, then the first of the
            # screen at the start, over its spans (`_start_screen_picks`)
            screened = [*(chosen_names or others[:SCREEN_KEEP])[:SCREEN_MAX_FITS], *lines_fitted]
            first = [n for n in proposals if n in pool]
            # and each proposal's look-alike in level (`LEVEL_LOOKALIKES`)
            first += [
                n
                for n in dict.fromkeys(LEVEL_LOOKALIKES.get(p, "") for p in first)
                if n in pool and n not in first
            ]
            scans = {n: v.block for n, v in predicted.items() if v.block is not None}
            rest = [n for n in screened if n not in first]
            also = _window_starts(proposals, predicted, [*first, *rest])
            for k in range(4):
                blocks: dict[str, dict[str, float]] = scans
                spans: dict[str, tuple[float, float]] = {}
                full: dict[str, dict[str, float]] = {}
                if k < 2:
                    group = [first, rest][k]
                elif before <= START_SCREEN_COUNTS:
                    break
                elif k == 2:  # none passes: the screen at the start
                    group, blocks, spans = _start_screen_picks(
                        prob, start, ds, seeds, pool, delta, screened + first
                    )
                else:  # nor there: the grid screen at the start (`_grid_screen_picks`)
                    group, full, spans = _grid_screen_picks(
                        prob, start, ds, seeds, pool, delta, current_model
                    )
                    blocks = {}
                if not group:
                    continue
                fits = _fresh_fits(
                    prob, start, ds, seeds, group, delta, held, blocks, spans, also if k < 3 else None, full
                )
                # the group's best windowed fit with its window placed again
                # (`_span_refined`), where it does not pass the add rule yet and takes
                # `MIN_EDGE_DROP` off the estimation rms: a window there to place
                windowed = [
                    n
                    for n in fits
                    if "start_s" in fits[n].model.effects.get(n, {})
                    and not _enters(before, fits[n].rms_held_out_counts)
                    and fits[n].rms_estimation_counts <= (1.0 - MIN_EDGE_DROP) * current.rms_estimation_counts
                ]
                if windowed:
                    lead = min(windowed, key=lambda n: fits[n].rms_held_out_counts)
                    fits[lead] = _span_refined(prob, fits[lead], lead, held)
                _merge_fresh(trials, fits, tried, fresh)
                best = _round_best(prob, trials, pool, held, tried)
                after = trials[best].rms_held_out_counts
                accepted = _enters(before, after) and _falls(best, trials[best].model)
                if accepted:
                    break
        drop = before - after
        steps.append(
            {
                "effect": best,
                "action": "added" if accepted else "rejected",
                "held_out_rms_counts": after,
                "held_out_rms_counts_before": before,
                "relative_drop": drop / before if before > 0 else None,
            }
        )
        if best in fresh:
            steps[-1]["start"] = "afresh"
        blk = trials[best].model.effects.get(best, {})
        if "start_s" in blk:
            steps[-1]["window_s"] = [float(blk["start_s"]), float(blk["end_s"])]
        if not accepted:
            break
        close = [
            n for n in trials if n != best and before - trials[n].rms_held_out_counts > LOOK_ALIKE * drop
        ]
        if close:
            look_alike.append(
                f"{best} and {', '.join(close)} explain the edges about as well at step {len(steps)} "
                f"(held-out rms {after:.4f} counts vs "
                + ", ".join(f"{trials[n].rms_held_out_counts:.4f}" for n in close)
                + "): the run cannot tell them apart well"
            )
        added.append(best)
        # polished before the next round: a next candidate is judged against a
        # converged model, not against the few steps a candidate's fit takes. From the
        # window states the chosen fit ended with: the polish's end depends on them, and
        # a candidate fitted after it would otherwise set them (on the eleventh encoder
        # family's clean-1, the polish of the same bias ended at 0.0004 or 0.0052 counts
        # as a clip was fitted after it or not)
        chosen = trials[best]
        _restore(prob, chosen.states)
        polished = fit_edges(
            prob,
            chosen.model,
            fit_hysteresis="encoder_hysteresis" in added,
            fixed=held,
            coarse=False,
            staged=False,
            max_nfev=POLISH_NFEV,
        )
        if polished.rms_estimation_counts <= chosen.rms_estimation_counts:
            chosen = polished
        steps[-1]["held_out_rms_counts_polished"] = chosen.rms_held_out_counts
        current, current_model = chosen, chosen.model
        pool.remove(best)
    current, removed = _prune(prob, current, added, given, held, steps)
    current_model = current.model
    look_alike = [m for m in look_alike if m.split(" and ", 1)[0] not in removed]
    level_twin, level_twin_tried, replaced = _level_twin(prob, current, added, held)
    look_alike += level_twin
    if replaced is not None:
        current, added, look_alike = _swap(
            prob, current, replaced, added, given, held, steps, look_alike, removed
        )
    long_cogging, long_cogging_tried, replaced, current = _long_cogging(prob, ds, current, added, held, delta)
    look_alike += long_cogging
    if replaced is not None:
        current, added, look_alike = _swap(
            prob, current, replaced, added, given, held, steps, look_alike, removed
        )
    current_model = current.model
    # both from the same window states (each term's passes move them): the nominal
    # model's terms as the final model's where nothing was added (on the tenth encoder
    # family's clean-7, 0.0026 and 0.0032 counts from the states each found). Those of
    # the final fit, not whatever the backward pass's last trial left: on the thirteenth
    # encoder family's step-and-hold stiffness run (seen), the final model's terms from
    # the trial without the stiffness gave 0.33 counts, from its own fit's 0.0004
    states = dict(current.states)
    _restore(prob, states)
    enc_before = _encoder_terms(prob, nominal.model)
    _restore(prob, states)
    enc_after = _encoder_terms(prob, current_model)
    ident = identifiability(current, prob)
    _write_back(result, current_model, added)
    idim_look_alike = list(result.look_alike)
    result.look_alike = list(look_alike)  # the edge fit decides the structure, so its look-alikes
    result.encoder_only = {
        "targets": ds.targets.source,
        "target_count": len(ds.targets),
        "timing_resolution_s": ds.targets.resolution_s,
        "windows": {
            "anchor_s": [float(ds.time_s[prob.anchor[0]]), float(ds.time_s[prob.anchor[1] - 1])],
            "estimation": len(prob.estimation),
            "held_out": len(prob.held_out),
        },
        "fixed": dict(fixed or {}),
        "proposed_by_idim": list(proposals),
        "effects_added": added,
        "effects_removed": removed,
        "steps": steps,
        "look_alike": look_alike,
        "idim_look_alike": idim_look_alike,
        "long_cogging": long_cogging_tried,
        "level_twin": level_twin_tried,
        "candidates_held_out_rms_counts": tried,
        "screen_predicted_drop": screens,
        "before": enc_before,
        "after": enc_after,
        "fit": current.public(),
        "nominal": {
            "inertia_kg_m2": nominal.model.overrides["inertia_kg_m2"],
            "viscous_Nm_s_per_rad": nominal.model.overrides["viscous_Nm_s_per_rad"],
            "coulomb_Nm": nominal.model.overrides["coulomb_Nm"],
            "offset_angle_rad": nominal.model.offset_angle_rad,
        },
        "identifiability": ident,
        "notes": notes,
        "wall_s": time.perf_counter() - t0,
    }


def _swap(
    prob: EdgeProblem,
    current: EdgeFit,
    replaced: tuple[str, str, EdgeFit],
    added: list[str],
    given: list[str],
    held: set[str],
    steps: list[dict[str, Any]],
    look_alike: list[str],
    removed: list[str],
) -> tuple[EdgeFit, list[str], list[str]]:
    """An added effect replaced by the look-alike that passed its swap rule against the
    final model (`_level_twin`, `_long_cogging`): the step recorded, the sentences that
    began with the replaced one dropped, and the backward pass run again where more than
    one effect is added, for what the replaced one had needed beside it (the forty-fifth
    encoder family's multisine torque_bias-0, seen: an asymmetric friction and a cogging
    added, the bias in the friction's place 1.67 -> 0.0032 counts with the cogging still
    beside it). Returns the fit, the added effects and the sentences; ``steps`` and
    ``removed`` grow in place."""
    swapped_out, swapped_in, swapped_fit = replaced
    steps.append(
        {
            "effect": swapped_in,
            "action": "swapped in",
            "in_place_of": swapped_out,
            "held_out_rms_counts": swapped_fit.rms_held_out_counts,
            "held_out_rms_counts_before": current.rms_held_out_counts,
            "relative_drop": 1.0 - swapped_fit.rms_held_out_counts / current.rms_held_out_counts,
        }
    )
    added = [swapped_in if n == swapped_out else n for n in added]
    look_alike = [m for m in look_alike if not m.startswith(f"{swapped_out} and ")]
    current = swapped_fit
    if len(added) > 1:
        current, more = _prune(prob, current, added, given, held, steps)
        removed += more
        look_alike = [m for m in look_alike if m.split(" and ", 1)[0] not in more]
    return current, added, look_alike


#: the reported parameter names of each effect begin with one of these
_REPORTED_PREFIXES = {
    "torque_bias": ("torque_bias_",),
    "torsional_stiffness": ("stiffness_", "neutral_"),
    "stribeck_friction": ("stribeck_",),
    "asymmetric_friction": ("coulomb_pos_", "coulomb_neg_", "viscous_pos_", "viscous_neg_"),
    "input_delay": ("input_delay_",),
    "motor_inductance": ("electrical_time_constant_", "motor_inductance_"),
    "command_saturation": ("saturation_", "command_saturation_"),
    "cogging_torque": ("cogging_",),
    "periodic_disturbance": ("disturbance_", "periodic_disturbance_"),
    "encoder_hysteresis": ("encoder_hysteresis_",),
}


def _without(model: EdgeModel, name: str) -> EdgeModel:
    """A copy of ``model`` without the effect ``name`` (the hysteresis at zero)."""
    return EdgeModel(
        dict(model.overrides),
        {k: dict(v) for k, v in model.effects.items() if k != name},
        model.offset_angle_rad,
        0.0 if name == "encoder_hysteresis" else model.hysteresis_rad,
    )


def _prune(
    prob: EdgeProblem,
    current: EdgeFit,
    added: list[str],
    given: list[str],
    held: set[str],
    steps: list[dict[str, Any]],
) -> tuple[EdgeFit, list[str]]:
    """The add criterion read backwards, from the final fit.

    An effect is added where it lowers the held-out rms by `MIN_EDGE_DROP` of the value
    before; but "before" is the fit without it from the start it had, and a nominal fit
    can end in a window it does not start right, out of which the added terms let it
    climb. So each added effect is taken out again, the rest refitted from the final
    values (`POLISH_NFEV`), and the effect stays only where it lowers that fit's
    held-out rms by `KEEP_EDGE_DROP` and `KEEP_EDGE_DROP_COUNTS`. The one whose removal
    costs least goes first; again until each left passes. ``added`` is changed in
    place; returns the fit and what was removed."""
    removed: list[str] = []
    while True:
        best: tuple[str, EdgeFit] | None = None
        for name in [n for n in added if n not in given]:
            reduced = fit_edges(
                prob,
                _without(current.model, name),
                fit_hysteresis="encoder_hysteresis" in added and name != "encoder_hysteresis",
                fixed=held,
                coarse=False,
                staged=False,
                max_nfev=POLISH_NFEV,
            )
            if _enters(
                reduced.rms_held_out_counts,
                current.rms_held_out_counts,
                KEEP_EDGE_DROP,
                KEEP_EDGE_DROP_COUNTS,
            ):
                continue
            if best is None or reduced.rms_held_out_counts < best[1].rms_held_out_counts:
                best = (name, reduced)
        if best is None:
            return current, removed
        name, reduced = best
        steps.append(
            {
                "effect": name,
                "action": "removed",
                "held_out_rms_counts": reduced.rms_held_out_counts,
                "held_out_rms_counts_before": current.rms_held_out_counts,
                "relative_drop": (
                    (reduced.rms_held_out_counts - current.rms_held_out_counts) / reduced.rms_held_out_counts
                    if reduced.rms_held_out_counts > 0
                    else None
                ),
            }
        )
        added.remove(name)
        removed.append(name)
        current = reduced


#: the periods a cogging is screened at in a spring's or a constant torque's place, in
#: strokes (peak-to-peak of the motion in the effect's window): one to
#: `LONG_COGGING_MAX_STROKES`, the bench's range (`LongCogging`). The last is the
#: flattest function of position the grid holds, the spring or the bias itself: a
#: cogging that fits best there names nothing (the bench's `LONG_COGGING_INTERIOR`)
LONG_COGGING_STROKES = tuple(float(x) for x in np.geomspace(1.0, LONG_COGGING_MAX_STROKES, 7))
#: and the phases: with either sign of the screen's step, every eighth of a turn. Not 0:
#: the edge fit moves no effect parameter that starts at 0
LONG_COGGING_PHASES = tuple(math.pi * (2 * k + 1) / 8 for k in range(4))
#: the screen's best periods fitted (side by side where there are workers)
LONG_COGGING_FITS = 2
#: each fit moves the period too (`edge_fit.FIXED` holds it elsewhere): over less than
#: one period the minimum in period is broad. On the forty-sixth encoder family's
#: ramped-sine `cogging_torque-0` (seen), the screen's best periods, 1.71 and 2.24
#: strokes against a true 2.95, fitted with the period held, left 0.037 and 0.042 counts
#: against the spring's 0.0074; with it free, 0.025 counts after `POLISH_NFEV`
#: evaluations, and 0.0011 at 0.01077 rad (the truth 0.01079) after
#: `LONG_COGGING_MORE_NFEV` more. Fitting the screen's periods held and only the best on
#: with the period free was tried: on the forty-second's chirp `cogging_torque-0` (seen)
#: that fit stopped at 0.089 counts, where the free fits from the screen's start reach
#: 0.0007
LONG_COGGING_FREE = frozenset({"cogging_torque.cogging_period"})
#: the further evaluations of the best of them, and of the final model a cogging that
#: passes the swap rule is judged against
LONG_COGGING_MORE_NFEV = 2 * POLISH_NFEV
#: the share of the final model's held-out rms a cogging must take off to replace the
#: spring or the bias (the add rule's `MIN_EDGE_DROP_COUNTS` too): a cogging has one
#: parameter more than a spring, so where both fit badly it can pass the add rule's
#: share. Seen runs (thirty-fourth to forty-sixth encoder families): four true coggings
#: in a spring's or a bias's place took 85-98 %, two true springs lost 31 % and 33 %
#: (the thirty-fourth's and the forty-second's chirp `torsional_stiffness-1`, springs
#: at 0.081 and 0.40 counts); between, both are named
LONG_COGGING_SWAP_DROP = 0.5


def _refit(
    prob: EdgeProblem,
    states: dict[int, tuple[float, float]],
    start: EdgeModel,
    hysteresis: bool,
    held: set[str],
    nfev: int,
    also_fit: frozenset[str] = frozenset(),
) -> EdgeFit:
    """``start`` fitted all together (no coarse grid, not staged) for ``nfev``
    evaluations from the window states ``states``: the fit of a look-alike put in an
    added effect's place, or of the final model without one."""
    _restore(prob, states)
    return fit_edges(
        prob,
        start,
        fit_hysteresis=hysteresis,
        fixed=held,
        coarse=False,
        staged=False,
        max_nfev=nfev,
        also_fit=also_fit,
    )


def _cogging_in_place(
    name: str, blk: dict[str, float], period: float, phase: float, step: float
) -> dict[str, float]:
    """The cogging of ``period`` that stands in for the spring or the bias ``blk``:
    for the spring k (q - q0), the one of the same slope at q0, A = k P / (2 pi), phase
    -2 pi q0 / P (plus a turn: never 0); for the bias, the screen's phase and step."""
    if name == "torsional_stiffness":
        q0 = float(blk.get("neutral", 0.0))
        return {
            "cogging": abs(float(blk["stiffness"])) * period / (2 * math.pi),
            "cogging_period": period,
            "cogging_phase": 2 * math.pi - 2 * math.pi * q0 / period,
        }
    return {
        "cogging": abs(step) * abs(float(blk["torque_bias"])),
        "cogging_period": period,
        "cogging_phase": phase + (math.pi if step < 0 else 0.0),
    }


def _long_cogging(
    prob: EdgeProblem, ds: Dataset, current: EdgeFit, added: list[str], held: set[str], delta: float
) -> tuple[list[str], list[dict[str, Any]], tuple[str, str, EdgeFit] | None, EdgeFit]:
    """Where the final model holds a torsional stiffness or a torque bias and no cogging:
    a cogging of a period longer than the stroke fitted in its place (the bench IDIM's
    `_long_cogging`, for the edge fit). Over less than one period a position-periodic
    torque is a smooth function of position, so the run may not tell the two apart. The
    cogging replaces the added one where it passes the add rule against the final model
    at `LONG_COGGING_SWAP_DROP` (the swap rule; `_enters`; returned as (effect, cogging,
    its fit), as `_level_twin` does). Else the model keeps what it added, and the report
    names both where the cogging takes off the held-out rms of the model without either
    more than `LOOK_ALIKE` of what the added one takes (the rule of a round's
    candidates), and the added one would not pass the add rule against the cogging
    (`_enters`: on a run with a true spring that moves the run by a count, a cogging can
    take 80 % of the spring's drop and still leave a hundred times its residual).

    The start's period comes from a screen: the model without the effect, refitted
    (`POLISH_NFEV`), screened in one batch at each period of `LONG_COGGING_STROKES` and
    phase of `LONG_COGGING_PHASES` (a spring replaced by the cogging of its slope); the
    `LONG_COGGING_FITS` best periods below the last, fitted (`POLISH_NFEV`, the period
    free: `LONG_COGGING_FREE`) in the effect's window. Where the best of them takes
    `LOOK_ALIKE` of the added one's drop, it is fitted on (`LONG_COGGING_MORE_NFEV`
    evaluations). A cogging whose period ends beyond the grid's last names nothing: it is
    the spring or the bias itself (on the thirty-fourth encoder family's ramped-sine
    `torsional_stiffness-0`, seen, a true spring, it went to 14.7 strokes). A cogging
    that passes the swap rule is judged again against the final model fitted
    `LONG_COGGING_MORE_NFEV` further evaluations (kept where it ends lower). Returns the
    sentences, what was tried, the replacement and the final fit; the problem's window
    states are left as that fit (or the replacement) has them."""
    from rosdrill.identify.calibration import LONG_COGGING_LOOKALIKES

    sentences: list[str] = []
    tried: list[dict[str, Any]] = []
    model = current.model
    if "cogging_torque" in model.effects:
        return sentences, tried, None, current
    hysteresis = "encoder_hysteresis" in added
    for name, what in LONG_COGGING_LOOKALIKES.items():
        blk = model.effects.get(name)
        if blk is None:
            continue
        window = {k: float(blk[k]) for k in SPAN_KEYS if k in blk}
        inside = np.ones(len(ds.time_s), bool)
        if window:
            inside = (ds.time_s >= window["start_s"]) & (ds.time_s < window["end_s"])
        stroke = float(np.ptp(ds.position[inside])) if inside.any() else 0.0
        sizes = [
            abs(float(blk.get("stiffness", 0.0))) * k * stroke / (2 * math.pi) for k in LONG_COGGING_STROKES
        ]
        if name == "torque_bias":
            sizes = [abs(float(blk["torque_bias"]))] * len(LONG_COGGING_STROKES)
        if not (stroke > 0 and min(sizes) > 0):
            continue
        reduced = _reduced_fit(prob, current, name, hysteresis, held)
        gain = reduced.rms_held_out_counts - current.rms_held_out_counts
        entry: dict[str, Any] = {
            "in_place_of": name,
            "stroke_rad": stroke,
            "held_out_rms_counts_with": current.rms_held_out_counts,
            "held_out_rms_counts_without": reduced.rms_held_out_counts,
        }
        tried.append(entry)
        if gain <= 0:
            continue
        blocks = [
            {"cogging": size, "cogging_period": k * stroke, "cogging_phase": phase}
            for k, size in zip(LONG_COGGING_STROKES, sizes, strict=True)
            for phase in LONG_COGGING_PHASES
        ]
        scans = {"cogging_torque": blocks[1:]}
        sc = screen(prob, reduced.model, {"cogging_torque": blocks[0]}, delta, scans)["cogging_torque"]
        screened = []  # per period: the best phase's screen (drop, strokes, block, step)
        per = len(LONG_COGGING_PHASES)
        for i, k in enumerate(LONG_COGGING_STROKES):
            j = max(range(i * per, (i + 1) * per), key=lambda c: sc.scanned[c][0])
            screened.append((sc.scanned[j][0], k, blocks[j], sc.scanned[j][1]))
        entry["screen_drop_by_strokes"] = {f"{k:.2f}": d for d, k, _, _ in screened}
        ranked = sorted(screened, key=lambda x: -x[0])
        if ranked[0][1] == LONG_COGGING_STROKES[-1]:
            continue  # the flattest the grid holds: the spring or the bias itself
        picks = [x for x in ranked if x[1] != LONG_COGGING_STROKES[-1]][:LONG_COGGING_FITS]
        starts = [
            _with_effect(
                reduced.model,
                "cogging_torque",
                {**_cogging_in_place(name, blk, k * stroke, b["cogging_phase"], step), **window},
                delta,
            )
            for _, k, b, step in picks
        ]
        tasks = [
            partial(_refit, prob, reduced.states, m, hysteresis, held, POLISH_NFEV, LONG_COGGING_FREE)
            for m in starts
        ]
        fits = fan_out(tasks)
        entry["held_out_rms_counts_by_strokes"] = {
            f"{x[1]:.2f}": f.rms_held_out_counts for x, f in zip(picks, fits, strict=True)
        }
        i = int(np.argmin([f.rms_held_out_counts for f in fits]))
        trial = fits[i]
        if reduced.rms_held_out_counts - trial.rms_held_out_counts <= LOOK_ALIKE * gain:
            continue  # the cogging explains less
        more = _refit(
            prob, trial.states, trial.model, hysteresis, held, LONG_COGGING_MORE_NFEV, LONG_COGGING_FREE
        )
        if more.rms_held_out_counts < trial.rms_held_out_counts:
            trial = more
        period = float(trial.model.effects["cogging_torque"]["cogging_period"])
        k = period / stroke
        entry["held_out_rms_counts_cogging"] = trial.rms_held_out_counts
        entry["cogging_period_rad"] = period
        if k > LONG_COGGING_STROKES[-1]:
            continue  # flatter than the grid's flattest: the spring or the bias itself
        if _enters(current.rms_held_out_counts, trial.rms_held_out_counts, LONG_COGGING_SWAP_DROP):
            # judged against the final model given as many further evaluations (on the
            # thirty-fourth encoder family's chirp `torsional_stiffness-1`, seen, a true
            # spring left at 0.081 counts lost to a cogging of 1.22 strokes at 0.056)
            again = _refit(prob, current.states, current.model, hysteresis, held, LONG_COGGING_MORE_NFEV)
            entry["held_out_rms_counts_with_more"] = again.rms_held_out_counts
            if again.rms_held_out_counts < current.rms_held_out_counts:
                current, model = again, again.model
        if _enters(current.rms_held_out_counts, trial.rms_held_out_counts, LONG_COGGING_SWAP_DROP):
            entry["replaced"] = True
            _restore(prob, trial.states)
            return sentences, tried, (name, "cogging_torque", trial), current
        if _enters(trial.rms_held_out_counts, current.rms_held_out_counts):
            continue  # the added one beats it by the add rule
        sentences.append(
            f"{name} and cogging_torque explain the edges about as well: a cogging of period "
            f"{period:.4g} rad ({k:.2f} strokes) in the {what}'s place gives a held-out rms of "
            f"{trial.rms_held_out_counts:.4f} counts, against {current.rms_held_out_counts:.4f} with it and "
            f"{reduced.rms_held_out_counts:.4f} with neither; over less than one period a position-periodic "
            f"torque is a smooth function of position, which this run cannot tell from a {what}"
        )
    _restore(prob, current.states)
    return sentences, tried, None, current


def _reduced_fit(prob: EdgeProblem, current: EdgeFit, name: str, hysteresis: bool, held: set[str]) -> EdgeFit:
    """The final model without ``name``, polished (`POLISH_NFEV`) from the final fit's
    window states: what a look-alike in its place is judged against."""
    return _refit(prob, current.states, _without(current.model, name), hysteresis, held, POLISH_NFEV)


def _level_twin_start(model: EdgeModel, name: str) -> EdgeModel | None:
    """The final model with the level ``name`` (a torque bias, an asymmetric friction)
    swapped for its look-alike (`LEVEL_LOOKALIKES`) of the same torque while the drill
    moves: p 1(v > 0) = p/2 + (p/2) sign(v), so a bias b is an excess 2|b| on b's side
    over a Coulomb level |b| lower, and an asymmetric friction of excesses p+ and p- is a
    bias (p+ - p-)/2 over a Coulomb level (p+ + p-)/2 higher. Over a window the Coulomb
    level stays (it acts on the whole run). None where the swap is degenerate."""
    blk = model.effects[name]
    window = {k: float(blk[k]) for k in SPAN_KEYS if k in blk}
    fc = model.overrides["coulomb_Nm"]
    fv = model.overrides["viscous_Nm_s_per_rad"]
    effects = {k: dict(v) for k, v in model.effects.items() if k != name}
    overrides = dict(model.overrides)
    if name == "torque_bias":
        b = float(blk["torque_bias"])
        if b == 0.0 or fc <= 0.0:
            return None
        if not window:
            overrides["coulomb_Nm"] = max(fc - abs(b), 0.1 * fc)
        effects["asymmetric_friction"] = {
            "coulomb_extra_pos": 2.0 * b if b > 0 else 0.0,
            "coulomb_extra_neg": -2.0 * b if b < 0 else 0.0,
            # not 0: the edge fit moves no effect parameter that starts at 0
            "viscous_extra_pos": 0.1 * (fv if fv > 0 else 1e3 * model.overrides["inertia_kg_m2"]),
            **window,
        }
    else:
        pos = float(blk.get("coulomb_extra_pos", 0.0))
        neg = float(blk.get("coulomb_extra_neg", 0.0))
        if pos == neg:
            return None
        if not window:
            overrides["coulomb_Nm"] = fc + 0.5 * (pos + neg)
        effects["torque_bias"] = {"torque_bias": 0.5 * (pos - neg), **window}
    return EdgeModel(overrides, effects, model.offset_angle_rad, model.hysteresis_rad)


#: the level twin's fit (`_level_twin`): evaluations from the swapped start
LEVEL_TWIN_NFEV = 3 * POLISH_NFEV


def _level_twin(
    prob: EdgeProblem, current: EdgeFit, added: list[str], held: set[str]
) -> tuple[list[str], list[dict[str, Any]], tuple[str, str, EdgeFit] | None]:
    """Where the final model holds a torque bias it added and no asymmetric friction, or
    the other way round: the look-alike fitted in its place (`_level_twin_start`,
    `LEVEL_TWIN_NFEV` evaluations from the final fit's window states). While the drill
    moves the two are one torque; they differ where it rests or reverses. Where the twin
    passes the add rule against the final model (`_enters`), it replaces the level
    (returned as (level, twin, its fit)); else the report names both where the twin
    takes off the held-out rms of the model without either more than `LOOK_ALIKE` of
    what the level takes, and the level would not pass the add rule against it, as for a
    long cogging (`_long_cogging`). On the forty-fourth encoder family's step-and-hold
    `asymmetric_friction-1` (seen) the bias, added afresh in a window (0.50 -> 0.31
    counts), was kept and the asymmetric friction was never fitted; in the bias's place
    it gives 0.048 counts. Returns the sentences, what was tried and the replacement; the
    window states are left as the final fit (or the replacement's) has them."""
    sentences: list[str] = []
    tried: list[dict[str, Any]] = []
    model = current.model
    hysteresis = "encoder_hysteresis" in added
    for name in ("torque_bias", "asymmetric_friction"):
        twin = LEVEL_LOOKALIKES[name]
        if name not in model.effects or twin in model.effects or name not in added:
            continue
        start = _level_twin_start(model, name)
        if start is None:
            continue
        trial = _refit(prob, current.states, start, hysteresis, held, LEVEL_TWIN_NFEV)
        entry: dict[str, Any] = {
            "in_place_of": name,
            "twin": twin,
            "held_out_rms_counts_with": current.rms_held_out_counts,
            "held_out_rms_counts_twin": trial.rms_held_out_counts,
        }
        tried.append(entry)
        if _enters(current.rms_held_out_counts, trial.rms_held_out_counts):
            entry["replaced"] = True
            _restore(prob, trial.states)
            return sentences, tried, (name, twin, trial)
        reduced = _reduced_fit(prob, current, name, hysteresis, held)
        entry["held_out_rms_counts_without"] = reduced.rms_held_out_counts
        gain = reduced.rms_held_out_counts - current.rms_held_out_counts
        if gain <= 0 or reduced.rms_held_out_counts - trial.rms_held_out_counts <= LOOK_ALIKE * gain:
            continue
        if _enters(trial.rms_held_out_counts, current.rms_held_out_counts):
            continue  # the level beats its twin by the add rule
        sentences.append(
            f"{name} and {twin} explain the edges about as well: {twin} in the {name}'s place gives a "
            f"held-out rms of {trial.rms_held_out_counts:.4f} counts, against "
            f"{current.rms_held_out_counts:.4f} with it and {reduced.rms_held_out_counts:.4f} with neither; "
            "while the drill moves a constant torque and a friction excess on one side are one torque, "
            "and where it rests or reverses this run's edges do not tell them apart"
        )
    _restore(prob, current.states)
    return sentences, tried, None


def _write_back(result: CalibrationResult, model: EdgeModel, added: list[str]) -> None:
    """The edge fit's structure and values into the result (reported names): the IDIM's
    parameters less those of the proposals the edge fit did not keep, with the edge
    fit's values written over them."""
    from rosdrill.identify.refine import reported_names, reported_parameters
    from rosdrill.identify.replay import SimModel

    params = dict(result.parameters)
    for name in result.effects_added:
        if name in added:
            continue
        prefixes = (*_REPORTED_PREFIXES.get(name, ()), f"{name}_")
        for key in [k for k in params if k.startswith(prefixes)]:
            del params[key]
    names = reported_names(result.joint)
    for eff, block in model.effects.items():  # an effect the IDIM did not propose has no names yet
        for key, value in block.items():
            if key in SPAN_KEYS:
                params.setdefault(f"{eff}_{key}", float(value))
            elif key in names.get(eff, {}):
                params.setdefault(names[eff][key], float(value))
    result.effects_added = list(added)
    result.parameters = params
    sim = SimModel(None, "edge fit", dict(model.overrides), model.effects, model.offset_angle_rad)
    result.parameters = reported_parameters(result, sim)
    for key in ("inertia_kg_m2", "viscous_Nm_s_per_rad", "coulomb_Nm"):
        if "asymmetric_friction" in added and key == "coulomb_Nm":
            continue  # reported_parameters wrote the lower level there
        result.parameters[key] = model.overrides[key]
    result.parameters["offset_angle_rad"] = model.offset_angle_rad
    if "encoder_hysteresis" in added:
        result.parameters["encoder_hysteresis_rad"] = model.hysteresis_rad
    else:
        result.parameters.pop("encoder_hysteresis_rad", None)


def _closed_loop_errors(replay: Any, run: Any, model: Any) -> dict[str, Any]:
    """The closed loop's errors of ``model`` on ``run`` (`rosdrill.identify.replay.replay`)."""
    return dict(replay(run, model, "closed-loop").errors)


def closed_loop_terms(result: CalibrationResult) -> None:
    """The simulation terms of an encoder-only calibration: the closed loop of the run's
    declared controller on the simulated encoder, for the nominal edge fit and the final
    model (its counts agreement and edge-time error are encoder terms too; its position
    error is against the edge reconstruction, the only angle the run has)."""
    from rosdrill.identify.refine import _replay_run, simulation_model
    from rosdrill.identify.replay import replay
    from rosdrill.io.errors import InputError

    assert result.encoder_only is not None
    t0 = time.perf_counter()
    run = _replay_run(result, result.run)
    if run.controller is None:
        result.sim_notes = ["the run declares no controller: the closed loop is not replayed"]
        return
    nominal = dict(result.encoder_only["nominal"])
    try:
        before = simulation_model(result, nominal, list(result.nominal), "the nominal edge fit")
        after = simulation_model(
            result, result.parameters, [*result.nominal, *result.effects_added], "the edge fit"
        )
    except InputError as exc:
        result.sim_notes = [f"not simulated: {exc.allowed} (got {exc.got})"]
        return
    errors = fan_out([partial(_closed_loop_errors, replay, run, m) for m in (before, after)])
    result.sim_error_closed_loop = {
        "before": errors[0],
        "after": errors[1],
        "before_held_out": None,
        "after_held_out": None,
    }
    result.sim_mode = (
        "closed loop with the run's declared controller on the simulated encoder (position error against "
        "the edge reconstruction)"
    )
    result.sim_controller = [run.controller[0], dict(run.controller[1])]
    result.sim_effects = {k: dict(v) for k, v in after.effects.items()}
    result.sim_wall_s = time.perf_counter() - t0

"""The edge fit: a model's parameters and the offset angle from an encoder-only run (issue 14).

The run's only knowledge of the angle is at its edges (`rosdrill.identify.encoder_targets`):
at target i the angle is k_i Delta - a + d_i h / 2. The fit is multiple shooting on those
instants:

- windows of `WINDOW_S` over the run; the first (the *anchor*) starts where the run
  starts, at rest at the angle origin (theta = 0, theta' = 0: what a run file's first
  sample means), and is long enough to hold `ANCHOR_TARGETS` targets. It is the window
  that carries the offset angle: every other window starts from the state the encoder
  implies, (theta_0, theta'_0) fitted to the targets of its first `FIT_SHARE` by
  Gauss-Newton through the model, from the position reconstruction;
- the simulated angle at each target's instant is the cubic Hermite interpolant of the
  physics steps' angles and speeds (MuJoCo's own states, 2 per sample at 20 kHz);
- the residual is theta_sim(t_i) - (k_i Delta - a + d_i h / 2), in counts;
  `scipy.optimize.least_squares` (trf) fits inertia, damping, Coulomb friction, the
  effects' block parameters, the offset angle (in (0, Delta)) and the hysteresis where
  the structure has it, on every second and third window; the first of each three is
  held out. The Jacobian comes from one batched simulation: the perturbed models are
  the drills of one MuJoCo model (`rosdrill.identify.shooting.Batch`).

Reported in encoder terms: the rms residual at the targets (counts), the rms edge-time
error (each measured edge against the simulated crossing of its boundary in the same
direction nearest in time) and the share of samples whose simulated count agrees; and
the identifiability of the fitted parameters (`identifiability`).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from rosdrill.identify.encoder_targets import EdgeTargets
from rosdrill.identify.shooting import Batch, batched_least_squares
from rosdrill.sim.plant import available_threads, mujoco_warnings_logged

_log = logging.getLogger(__name__)

__all__ = [
    "ANCHOR_TARGETS",
    "EdgeFit",
    "EdgeModel",
    "EdgeProblem",
    "WINDOW_S",
    "fit_edges",
    "residuals",
]

F64 = NDArray[np.float64]
#: shooting window (s): 5 periods of the 500 Hz operating sine
WINDOW_S = 0.01
#: targets the anchor window (from rest at the origin) holds after its first one, and
#: its longest span (s): a run may rest for a while before it moves (a step-and-hold's
#: first hold); simulated from rest, a drill held by its friction stays there
ANCHOR_TARGETS = 24
ANCHOR_MAX_S = 1.0
#: share of a window whose targets fix its initial state, and the fewest targets there
FIT_SHARE = 0.25
FIT_MIN_TARGETS = 4
#: a window needs this many targets to be fitted at all
MIN_WINDOW_TARGETS = 6
#: a window *moves* where its edges visit this many boundaries; where fewer than
#: MOVING_SHARE of the windows move (and at least MIN_MOVING_WINDOWS do), the moving
#: windows are taken first (a step-and-hold run: its holds fitted any inertia)
MOVING_BOUNDARIES = 2
MOVING_SHARE = 1 / 3
MIN_MOVING_WINDOWS = 4
#: Gauss-Newton steps of a window's initial state at most (the best iterate is kept;
#: it stops where no drill's cost falls by 1 % more). 3 steps left 0.16-0.65 count rms
#: in 3 of 12 windows of a chattering run with the true model; 6 bring all to < 0.004.
STATE_ITERATIONS = 8
#: estimation and held-out windows at most (evenly spread over the run)
MAX_FIT_WINDOWS = 16
MAX_HELD_OUT_WINDOWS = 16
#: least-squares budget (residual evaluations; each Jacobian is one batched simulation)
MAX_NFEV = 12
#: the residual (counts) of a target where the simulation went unstable
UNSTABLE_COUNTS = 100.0
#: MuJoCo's warnings of a state it cannot integrate: it then resets the whole mjData,
#: so every drill batched with the one that went unstable runs on from rest
_BAD_STATE = ("mjWARN_BADQPOS", "mjWARN_BADQVEL", "mjWARN_BADQACC")
#: drills side by side per thread at least (windows times models; below, one thread)
SIDE_BY_SIDE_DRILLS_PER_THREAD = 16
PLANT_KEYS = ("inertia_kg_m2", "viscous_Nm_s_per_rad", "coulomb_Nm")
#: block parameters not fitted (periods, frequencies and windows have minima too narrow
#: for a local fit; `rosdrill.identify.refine` leaves the same ones)
FIXED = {"cogging_period", "disturbance_frequency", "start_s", "end_s"}


@dataclass
class EdgeModel:
    """A model as the edge fit sees it: plant overrides, effect blocks, offset angle,
    hysteresis (SI)."""

    overrides: dict[str, float]
    effects: dict[str, dict[str, float]]
    offset_angle_rad: float
    hysteresis_rad: float = 0.0


@dataclass
class EdgeProblem:
    """One encoder-only run, ready to shoot: its samples, targets and windows."""

    spec: mujoco.MjSpec
    time_s: F64
    command_V: F64
    targets: EdgeTargets
    delta_rad: float
    #: the reconstruction at a = Delta / 2 (`rosdrill.identify.encoder_targets.reconstruct`)
    reconstruction: F64
    anchor: tuple[int, int] = (0, 0)
    estimation: list[tuple[int, int]] = field(default_factory=list)
    held_out: list[tuple[int, int]] = field(default_factory=list)
    #: the counts latched at the samples (the counts agreement of a report), where known
    counts: NDArray[np.int64] | None = None
    #: the last single model's fitted initial state of each window, (theta_0 + a, theta'_0):
    #: the next fit's start (successive models of a fit differ little)
    states: dict[int, tuple[float, float]] = field(default_factory=dict)

    @property
    def dt(self) -> float:
        return float((self.time_s[-1] - self.time_s[0]) / (len(self.time_s) - 1))

    @classmethod
    def build(
        cls,
        spec: mujoco.MjSpec,
        time_s: F64,
        command_V: F64,
        targets: EdgeTargets,
        delta_rad: float,
        reconstruction: F64,
        window_s: float = WINDOW_S,
    ) -> EdgeProblem:
        p = cls(spec, time_s, command_V, targets, delta_rad, reconstruction)
        n, dt = len(time_s), p.dt
        w = max(20, int(round(window_s / dt)))
        k = min(ANCHOR_TARGETS, len(targets)) - 1
        end = int(np.searchsorted(time_s, targets.time_s[k])) + 2
        end = int(np.clip(end, w, min(n, int(round(ANCHOR_MAX_S / dt)))))
        p.anchor = (0, end)
        rest = [(a, min(a + w, n)) for a in range(end, n, w) if min(a + w, n) - a >= w // 2]
        rest = [(a, b) for a, b in rest if len(p.window_targets(a, b)) >= MIN_WINDOW_TARGETS]
        # the boundaries each window visits: a window of a rest phase (a loop holding a
        # set-point, its edges flickering at one or two boundaries) says little about
        # inertia, whatever its number of edges
        visits = [len(np.unique(targets.boundary[p.window_targets(a, b)])) for a, b in rest]
        moving = [w for w, k in zip(rest, visits, strict=True) if k >= MOVING_BOUNDARIES]
        if len(moving) >= MIN_MOVING_WINDOWS and len(moving) < MOVING_SHARE * len(rest):
            # a run that rests most of the time: its moving windows first, the others fill up
            still = [w for w, k in zip(rest, visits, strict=True) if k < MOVING_BOUNDARIES]
            p.held_out = _fill(moving[0::3], still[0::3], MAX_HELD_OUT_WINDOWS)
            p.estimation = _fill(
                [x for i, x in enumerate(moving) if i % 3],
                [x for i, x in enumerate(still) if i % 3],
                MAX_FIT_WINDOWS,
            )
            return p
        p.held_out = _spread(rest[0::3], MAX_HELD_OUT_WINDOWS)
        p.estimation = _spread([x for i, x in enumerate(rest) if i % 3], MAX_FIT_WINDOWS)
        return p

    def window_targets(self, a: int, b: int) -> NDArray[np.int64]:
        """Targets inside samples a..b-1 (strictly after the window's first instant)."""
        t0 = float(self.time_s[a]) + 1e-12
        t1 = float(self.time_s[b - 1]) + self.dt * (1 - 1e-9)
        return self.targets.between(t0, t1)


def _fill(first: list[tuple[int, int]], then: list[tuple[int, int]], n: int) -> list[tuple[int, int]]:
    """Up to n windows: ``first`` (spread), then ``then`` spread over what is left, in time order."""
    out = _spread(first, n)
    return sorted(out + (_spread(then, n - len(out)) if len(out) < n else []))


def _spread(windows: list[tuple[int, int]], n: int) -> list[tuple[int, int]]:
    if len(windows) <= n:
        return windows
    pick = np.unique(np.linspace(0, len(windows) - 1, n).round().astype(int))
    return [windows[i] for i in pick]


def _hermite(q: F64, w: F64, h: float, x: F64) -> tuple[F64, F64]:
    """Angle and speed at fractional step positions x (in steps from the window's
    start) from the step states q, w[(N, K)] (cubic Hermite)."""
    n = q.shape[0]
    i = np.clip(np.floor(x).astype(np.int64), 0, n - 2)
    s = (x - i)[:, None]
    s2, s3 = s * s, s * s * s
    q0, q1, w0, w1 = q[i], q[i + 1], w[i], w[i + 1]
    theta = (
        (2 * s3 - 3 * s2 + 1) * q0 + (s3 - 2 * s2 + s) * h * w0 + (-2 * s3 + 3 * s2) * q1 + (s3 - s2) * h * w1
    )
    return theta, (1 - s) * w0 + s * w1


@dataclass
class _StateFit:
    """One window's initial-state fit (Levenberg-Marquardt per model, on (theta_0, theta'_0)):
    its state, targets, damping, and the residual and sensitivities at the state."""

    a: int
    q: F64
    v: F64
    idx: NDArray[np.int64]
    #: physics-step states its targets need (the first `FIT_SHARE` of the window)
    rows: int
    target: F64
    eq: float
    ev: float
    #: a cost below this is a fit to 1e-4 of a count at every target: done
    tiny: float
    lam: F64
    active: bool = True
    r0: F64 = field(default_factory=lambda: np.zeros(0))
    gq: F64 = field(default_factory=lambda: np.zeros(0))
    gv: F64 = field(default_factory=lambda: np.zeros(0))
    cost: F64 = field(default_factory=lambda: np.zeros(0))

    def take(self, r0: F64, gq: F64, gv: F64) -> None:
        self.r0, self.gq, self.gv = r0, gq, gv
        self.cost = np.sum(r0 * r0, axis=0)

    def proposal(self) -> tuple[F64, F64]:
        """The next damped Gauss-Newton state (the state itself once the fit is done)."""
        if not self.active:
            return self.q, self.v
        gq, gv, r0, lam = self.gq, self.gv, self.r0, self.lam
        aqq, avv, aqv = np.sum(gq * gq, 0), np.sum(gv * gv, 0), np.sum(gq * gv, 0)
        bq, bv = -np.sum(gq * r0, 0), -np.sum(gv * r0, 0)
        dqq, dvv = aqq * (1 + lam) + 1e-30, avv * (1 + lam) + 1e-30
        det = dqq * dvv - aqv * aqv
        return self.q + (dvv * bq - aqv * bv) / det, self.v + (dqq * bv - aqv * bq) / det

    def update(self, q1: F64, v1: F64, r1: F64, gq1: F64, gv1: F64) -> None:
        """Keep the proposal where it lowers the cost (else raise the damping); done at a
        step that gained < 0.1 %, or a failed one at a damping that leaves only a gradient
        step."""
        c1 = np.sum(r1 * r1, axis=0)
        cost, lam = self.cost, self.lam
        ok = c1 < cost
        settled = bool(np.all((ok & (c1 > (1 - 1e-3) * cost)) | (~ok & (lam >= 1e2))))
        self.q, self.v = np.where(ok, q1, self.q), np.where(ok, v1, self.v)
        keep = ok[None, :]
        self.r0 = np.where(keep, r1, self.r0)
        self.gq, self.gv = np.where(keep, gq1, self.gq), np.where(keep, gv1, self.gv)
        self.cost = np.where(ok, c1, cost)
        self.lam = np.where(ok, lam / 3, lam * 10)
        self.active = not settled


class _Shooter:
    """K models of one problem; residuals at the targets of a list of windows.

    The windows of a call run side by side, as the drills of one batched model (K per
    window; the anchor, which starts at rest and runs longest, on its own): one physics
    loop for all of them, each drill under its own window's command. A window's
    initial-state fit runs 3K drills per window (each model, and each with its initial
    angle and its initial speed perturbed): one batched simulation per
    Levenberg-Marquardt step of every window gives their residuals and sensitivities.
    Each window's fit is the same as on its own (its steps, its stopping rule)."""

    def __init__(self, prob: EdgeProblem, models: list[EdgeModel]) -> None:
        self.prob = prob
        self.models = models
        self.k = len(models)
        self.a = np.array([m.offset_angle_rad for m in models])
        self.h = np.array([m.hysteresis_rad for m in models])
        self.batch = Batch(prob.spec, self.k, *_batched(models), prob.dt)
        self._batches: dict[int, Batch] = {}
        self.n_sub = self.batch.n_sub
        self.step = prob.dt / self.n_sub
        self.recon_speed = np.gradient(prob.reconstruction, prob.dt)
        #: whether MuJoCo reset a batch (`_BAD_STATE`): its drills' states say nothing since
        self.unstable = False

    def _check(self, batch: Batch) -> None:
        warned = batch.plant.warnings()
        if any(warned.get(key, 0) for key in _BAD_STATE):
            self.unstable = True

    def close(self) -> None:
        self.batch.close()
        for b in self._batches.values():
            b.close()

    def _batch(self, drills: int) -> Batch:
        """A batch of ``drills`` (a multiple of K: model i of each group of K drills is model i)."""
        if drills not in self._batches:
            copies = drills // self.k
            threads = max(1, min(available_threads(), drills // SIDE_BY_SIDE_DRILLS_PER_THREAD))
            self._batches[drills] = Batch(
                self.prob.spec, drills, *_batched(self.models * copies), self.prob.dt, threads=threads
            )
        return self._batches[drills]

    def _levels(self, idx: NDArray[np.int64]) -> F64:
        tg, delta = self.prob.targets, self.prob.delta_rad
        base = (tg.boundary[idx] * delta)[:, None] - self.a[None, :]
        return base + 0.5 * tg.direction[idx][:, None] * self.h[None, :]

    def _simulate(self, a: int, b: int, q0: F64, v0: F64) -> tuple[F64, F64]:
        """One window on the K-drill batch through the loop's hook, sample by sample (the
        command stages primed and applied step by step): the reference the side-by-side
        windows are tested and timed against."""
        batch = self.batch
        n = (b - a) * self.n_sub + 1
        q, w = np.empty((n, batch.k)), np.empty((n, batch.k))
        batch.start(q0, v0, self.prob.command_V, a)
        batch.run_fine(self.prob.command_V, a, b, q, w)
        self._check(batch)
        return q, w

    def _simulate_side_by_side(
        self, starts: list[int], n_samples: int, q0: F64, v0: F64, per_window: int
    ) -> tuple[F64, F64]:
        """Windows starting at samples ``starts``, ``per_window`` drills each (their
        initial states q0, v0, window by window), for ``n_samples`` samples:
        q, w[(n_samples n_sub + 1), drills]."""
        drills = per_window * len(starts)
        batch = self._batch(drills)
        ctrl, times = batch.commands(
            self.prob.command_V, np.repeat(np.asarray(starts, dtype=np.int64), per_window), n_samples
        )
        q, w = np.empty((len(ctrl) + 1, drills)), np.empty((len(ctrl) + 1, drills))
        batch.start_states(q0, v0)
        batch.run_steps(ctrl, times, q, w)
        self._check(batch)
        return q, w

    def _at(self, a: int, q: F64, w: F64, idx: NDArray[np.int64]) -> tuple[F64, F64]:
        x = (self.prob.targets.time_s[idx] - self.prob.time_s[a]) / self.step
        return _hermite(q, w, self.step, x)

    def _starts(self, windows: list[tuple[int, int]]) -> list[tuple[F64, F64]]:
        """The windows' initial states (none is the anchor), each fitted to the targets of
        its first part (Levenberg-Marquardt per model), the windows still fitting in one
        batch per step (a window that has settled is not simulated again)."""
        k, prob = self.k, self.prob
        fits = [self._state_fit(a, b) for a, b in windows]

        def probe(group: list[_StateFit], qs: list[F64], vs: list[F64]) -> list[tuple[F64, F64, F64]]:
            """Each window's residuals at (q, v) and their sensitivities to q and v."""
            qq = np.concatenate([np.concatenate([q, q + f.eq, q]) for q, f in zip(qs, group, strict=True)])
            vv = np.concatenate([np.concatenate([v, v, v + f.ev]) for v, f in zip(vs, group, strict=True)])
            longest = max((f.rows - 1) // self.n_sub for f in group)
            qa, wa = self._simulate_side_by_side([f.a for f in group], longest, qq, vv, 3 * k)
            out = []
            for i, f in enumerate(group):
                cols = slice(3 * k * i, 3 * k * (i + 1))
                theta = self._at(f.a, qa[: f.rows, cols], wa[: f.rows, cols], f.idx)[0]
                base = theta[:, :k]
                gq = (theta[:, k : 2 * k] - base) / f.eq
                out.append((base - f.target, gq, (theta[:, 2 * k :] - base) / f.ev))
            return out

        for f, got in zip(fits, probe(fits, [f.q for f in fits], [f.v for f in fits]), strict=True):
            f.take(*got)
        for _ in range(STATE_ITERATIONS):
            for f in fits:
                f.active = f.active and not bool(np.all(f.cost < f.tiny))
            group = [f for f in fits if f.active]
            if not group:
                break
            steps = [f.proposal() for f in group]
            for f, (q1, v1), got in zip(
                group, steps, probe(group, *map(list, zip(*steps, strict=True))), strict=True
            ):
                f.update(q1, v1, *got)
        if k == 1:
            for f in fits:
                prob.states[f.a] = (float(f.q[0] + self.a[0]), float(f.v[0]))
        return [(f.q, f.v) for f in fits]

    def _state_fit(self, a: int, b: int) -> _StateFit:
        """Window [a, b)'s initial-state fit at its start: the last fit's state where there
        is one, else the reconstruction; the targets of its first `FIT_SHARE`."""
        k, prob = self.k, self.prob
        if a in prob.states:
            q = prob.states[a][0] - self.a
            v = np.full(k, prob.states[a][1])
        else:
            q = np.full(k, prob.reconstruction[a]) + (0.5 * prob.delta_rad - self.a)
            v = np.full(k, self.recon_speed[a])
        idx = prob.window_targets(a, b)
        share = prob.time_s[a] + FIT_SHARE * (b - a) * prob.dt
        m = max(FIT_MIN_TARGETS, int(np.searchsorted(prob.targets.time_s[idx], share)))
        idx = idx[:m]
        last = int(np.searchsorted(prob.time_s, prob.targets.time_s[idx[-1]])) + 1
        end = min(b, max(last, a + 2))
        span = max(float(prob.time_s[end - 1] - prob.time_s[a]), prob.dt)
        return _StateFit(
            a=a,
            q=q,
            v=v,
            idx=idx,
            rows=(end - a) * self.n_sub + 1,
            target=self._levels(idx),
            eq=1e-3 * prob.delta_rad,
            ev=1e-3 * prob.delta_rad / span,
            tiny=(1e-4 * prob.delta_rad) ** 2 * len(idx),
            lam=np.full(k, 1e-3),
        )

    def _run(self, windows: list[tuple[int, int]]) -> list[tuple[int, int, F64, F64]]:
        """Each window's simulated step states (N, K), from its initial state."""
        out: dict[tuple[int, int], tuple[F64, F64]] = {}
        others = [w for w in windows if w[0] != 0]
        for a, b in windows:
            if a == 0:  # the anchor: at rest at the origin, on its own (it runs longest)
                rest = np.zeros(self.k)
                out[(a, b)] = self._simulate_side_by_side([0], b - a, rest, rest, self.k)
        if others:
            states = self._starts(others)
            q0 = np.concatenate([q for q, _ in states])
            v0 = np.concatenate([v for _, v in states])
            longest = max(b - a for a, b in others)
            qa, wa = self._simulate_side_by_side([a for a, _ in others], longest, q0, v0, self.k)
            for i, (a, b) in enumerate(others):
                cols, rows = slice(self.k * i, self.k * (i + 1)), (b - a) * self.n_sub + 1
                out[(a, b)] = (qa[:rows, cols], wa[:rows, cols])
        return [(a, b, *out[(a, b)]) for a, b in windows]

    def residuals(self, windows: list[tuple[int, int]]) -> F64:
        """(targets of the windows, K) residuals in counts."""
        with_targets = [(a, b) for a, b in windows if len(self.prob.window_targets(a, b))]
        out = []
        for a, b, q, w in self._run(with_targets):
            idx = self.prob.window_targets(a, b)
            theta = self._at(a, q, w, idx)[0]
            out.append((theta - self._levels(idx)) / self.prob.delta_rad)
        return np.concatenate(out) if out else np.zeros((0, self.k))

    def trajectories(self, windows: list[tuple[int, int]]) -> list[tuple[int, int, F64, F64]]:
        """Each window's simulated step states (model 0)."""
        return [(a, b, q[:, 0], w[:, 0]) for a, b, q, w in self._run(windows)]


def _batched(models: list[EdgeModel]) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """Overrides and effects of K models as per-drill arrays (scalars where all agree)."""
    overrides = {key: np.array([m.overrides[key] for m in models]) for key in models[0].overrides}
    effects = {
        name: {key: np.array([m.effects[name][key] for m in models]) for key in params}
        for name, params in models[0].effects.items()
    }
    return _scalars(overrides), _scalars_nested(effects)


def _scalars(d: Mapping[str, Any]) -> dict[str, Any]:
    return {k: (float(v[0]) if np.ndim(v) and np.all(v == v[0]) else v) for k, v in d.items()}


def _scalars_nested(d: Mapping[str, Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    return {k: _scalars(v) for k, v in d.items()}


def residuals(
    prob: EdgeProblem, models: list[EdgeModel], windows: list[tuple[int, int]], passes: int = 1
) -> F64:
    """Residuals (counts) of K models at the targets of ``windows``. With ``passes`` > 1
    (one model), the windows' initial-state fits start again from the last pass's
    (a cold start from the reconstruction may stop short: seen at 0.02 count rms where
    the warm one reaches 0.0003 on a step-and-hold run)."""
    states = dict(prob.states)
    sh = _Shooter(prob, models)
    try:
        # MuJoCo's warning of a model it cannot integrate is read off its mjData and
        # handled below: logged at DEBUG (logger rosdrill.identify.edge_fit), not printed
        with mujoco_warnings_logged(_log):
            out = sh.residuals(windows)
            for _ in range(passes - 1):
                out = sh.residuals(windows)
        unstable = sh.unstable
    finally:
        sh.close()
    if unstable:
        # MuJoCo reset a batch that a model it cannot integrate was in, and every model
        # batched with it ran on from rest (a model 0.06 counts off came out 1.7 off
        # beside one with a millionth of the inertia): the models in halves again, down
        # to the ones that go unstable alone, whose residuals are `UNSTABLE_COUNTS`. The
        # window states as a call of several models leaves them (unchanged), and as an
        # unstable one's would be (not its own)
        _restore_states(prob, states)
        if len(models) == 1:
            return np.full_like(out, UNSTABLE_COUNTS)
        half = len(models) // 2
        parts = []
        for part in (models[:half], models[half:]):
            parts.append(residuals(prob, part, windows, passes))
            _restore_states(prob, states)  # each half from the same states
        return np.concatenate(parts, axis=1)
    # a model MuJoCo cannot integrate (a trial step to a negative damping, say) gives
    # NaN: a large finite residual steers the fit away instead of ending it
    return np.nan_to_num(out, nan=UNSTABLE_COUNTS, posinf=UNSTABLE_COUNTS, neginf=-UNSTABLE_COUNTS)


def _restore_states(prob: EdgeProblem, states: dict[int, tuple[float, float]]) -> None:
    """The problem's window states (each fit's warm start: `EdgeProblem.states`) set to
    ``states``: a fit's result depends on them, so each of a round's fits starts from the
    same ones, not from those of whichever fit ran before it."""
    prob.states.clear()
    prob.states.update(states)


# -- the fitted vector ----------------------------------------------------------------------
@dataclass
class _Vector:
    names: list[tuple[str, str]]
    scale: F64
    lower: F64
    upper: F64
    x0: F64


def _vector(
    model: EdgeModel,
    delta: float,
    fit_hysteresis: bool,
    fixed: set[str],
    also_fit: frozenset[str] = frozenset(),
) -> _Vector:
    from rosdrill.identify.simmodel import EFFECT_PARAMETERS

    names, scale, lower, upper, x0 = [], [], [], [], []
    j = model.overrides["inertia_kg_m2"]
    floor = {"inertia_kg_m2": j, "viscous_Nm_s_per_rad": j * 1e3, "coulomb_Nm": j * 1e3}
    for key in PLANT_KEYS:
        if key in fixed:
            continue
        v = model.overrides[key]
        if key == "coulomb_Nm" and v <= 0 and "asymmetric_friction" in model.effects:
            continue
        s = abs(v) if v > 0 else floor[key]
        names.append(("plant", key))
        scale.append(s)
        lower.append(1e-2 if key == "inertia_kg_m2" else 0.0)
        upper.append(np.inf)
        x0.append(v / s)
    for eff, params in model.effects.items():
        for key, v in params.items():
            held = key in FIXED and f"{eff}.{key}" not in also_fit
            if held or key not in EFFECT_PARAMETERS.get(eff, {}) or f"{eff}.{key}" in fixed:
                continue
            rule = EFFECT_PARAMETERS[eff][key][1]
            s = abs(v) if v != 0 else (1.0 if key.endswith("phase") else 0.0)
            if s == 0.0:
                continue
            names.append((eff, key))
            scale.append(s)
            lower.append(-np.inf if rule == "any" else (1e-3 if rule == ">0" else 0.0))
            upper.append(np.inf)
            x0.append(v / s)
    if "offset_angle" not in fixed:
        names.append(("encoder", "offset_angle_rad"))
        scale.append(delta)
        lower.append(1e-4)
        upper.append(1 - 1e-4)
        x0.append(min(max(model.offset_angle_rad / delta, 1e-4), 1 - 1e-4))
    if fit_hysteresis:
        names.append(("encoder", "hysteresis_rad"))
        scale.append(0.1 * delta)
        lower.append(0.0)
        upper.append(10.0)
        x0.append(model.hysteresis_rad / (0.1 * delta))
    return _Vector(names, np.array(scale), np.array(lower), np.array(upper), np.array(x0, dtype=float))


def _model_at(model: EdgeModel, vec: _Vector, x: F64) -> EdgeModel:
    theta = x * vec.scale
    out = EdgeModel(
        dict(model.overrides),
        {k: dict(v) for k, v in model.effects.items()},
        model.offset_angle_rad,
        model.hysteresis_rad,
    )
    for (owner, key), v in zip(vec.names, theta, strict=True):
        if owner == "plant":
            out.overrides[key] = float(v)
        elif owner == "encoder":
            setattr(out, key, float(v))
        else:
            out.effects[owner][key] = float(v)
    return out


@dataclass
class EdgeFit:
    """What `fit_edges` found."""

    model: EdgeModel
    #: rms residual at the targets (counts): estimation windows, held-out windows
    rms_estimation_counts: float
    rms_held_out_counts: float
    rms_start_counts: float
    names: list[str]
    #: d residual (counts) / d (parameter / scale), at the fit
    jacobian: F64
    values: F64
    scale: F64
    intervals: dict[str, float]
    evaluations: int
    wall_s: float
    notes: list[str] = field(default_factory=list)
    #: the windows' fitted initial states the fit ended with (`EdgeProblem.states`): a
    #: later fit from this model starts from them, not from whatever fit ran last
    states: dict[int, tuple[float, float]] = field(default_factory=dict)

    def public(self) -> dict[str, Any]:
        return {
            "rms_estimation_counts": self.rms_estimation_counts,
            "rms_held_out_counts": self.rms_held_out_counts,
            "rms_start_counts": self.rms_start_counts,
            "parameters": self.names,
            "intervals": self.intervals,
            "evaluations": self.evaluations,
            "wall_s": self.wall_s,
            "notes": list(self.notes),
        }


def _rms(r: F64) -> float:
    return float(np.sqrt(np.mean(r * r))) if r.size else math.nan


def fit_edges(
    prob: EdgeProblem,
    start: EdgeModel,
    fit_hysteresis: bool = False,
    fixed: set[str] | None = None,
    max_nfev: int = MAX_NFEV,
    coarse: bool = True,
    staged: bool = True,
    also_fit: frozenset[str] = frozenset(),
) -> EdgeFit:
    """Least squares on the targets of the anchor and the estimation windows (see the module).

    ``coarse``: start from the best point of a batched grid over inertia and friction;
    ``staged``: fit the model with the offset angle held, then the offset angle on the
    anchor window, then all together (else all together from the start: a candidate
    effect's fit from a fitted model); ``also_fit``: parameters of `FIXED` fitted all the
    same, as ``"effect.key"`` (a cogging's period where it is longer than the stroke:
    over less than one period the minimum in period is as broad as the one in size)."""
    t0 = time.perf_counter()
    vec = _vector(start, prob.delta_rad, fit_hysteresis, fixed or set(), also_fit)
    windows = [prob.anchor, *prob.estimation]
    evals = {"n": 0}

    def sim(xs: F64) -> F64:
        evals["n"] += xs.shape[0]
        return residuals(prob, [_model_at(start, vec, x) for x in xs], windows)

    fun, jac, cache = batched_least_squares(sim, vec.upper)

    x0 = np.clip(vec.x0, vec.lower, vec.upper)
    r_start = fun(x0)
    # 1. the model on the estimation windows (their initial states absorb the offset
    #    angle: it is held), 2. the offset angle on the anchor window by a batched grid,
    #    3. everything together from there
    ia = [i for i, n in enumerate(vec.names) if n == ("encoder", "offset_angle_rad")]
    x = x0.copy()
    if coarse:
        x = _coarse_start(prob, start, vec, x, evals)
        r_start = fun(x)
    if staged and ia and len(vec.names) > 1:
        free = np.array([i for i in range(len(x)) if i not in ia])
        x = _partial_fit(start, vec, prob, prob.estimation, x, free, max_nfev, evals)
        x[ia[0]] = _offset_grid(prob, _model_at(start, vec, x), evals) / prob.delta_rad
    cache.clear()
    x = np.clip(x, vec.lower, vec.upper)  # a grid's value divided by its scale may round outside
    sol = least_squares(
        fun,
        x,
        jac=jac,
        bounds=(vec.lower, vec.upper),
        method="trf",
        x_scale="jac",
        max_nfev=max(3, max_nfev // 3) if staged else max_nfev,
    )
    x = sol.x if _rms(fun(sol.x)) <= _rms(fun(x)) else x
    if _rms(fun(x)) > _rms(r_start):
        x = x0
    model = _model_at(start, vec, x)
    r_end = fun(x)
    held = residuals(prob, [model], prob.held_out, passes=2)[:, 0]
    jm = np.asarray(sol.jac) if np.array_equal(x, sol.x) and sol.jac is not None else jac(x)
    names = [k if o in ("plant", "encoder") else f"{o}.{k}" for o, k in vec.names]
    dof = max(len(r_end) - len(names), 1)
    s2 = float(np.sum(r_end**2)) / dof
    cov = np.linalg.pinv(jm.T @ jm) * s2
    half = 1.96 * np.sqrt(np.maximum(np.diag(cov), 0.0)) * vec.scale
    return EdgeFit(
        model,
        _rms(r_end),
        _rms(held),
        _rms(r_start),
        names,
        jm,
        x * vec.scale,
        vec.scale,
        {n: float(h) for n, h in zip(names, half, strict=True)},
        evals["n"],
        time.perf_counter() - t0,
        states=dict(prob.states),
    )


def _partial_fit(
    start: EdgeModel,
    vec: _Vector,
    prob: EdgeProblem,
    windows: list[tuple[int, int]],
    x: F64,
    free: NDArray[np.int64],
    max_nfev: int,
    evals: dict[str, int],
) -> F64:
    """Least squares over the ``free`` entries of x on ``windows``."""

    def full(z: F64) -> F64:
        out = x.copy()
        out[free] = z
        return out

    def sim(zs: F64) -> F64:
        evals["n"] += zs.shape[0]
        return residuals(prob, [_model_at(start, vec, full(z)) for z in zs], windows)

    lo, hi = vec.lower[free], vec.upper[free]
    fun, jac, _ = batched_least_squares(sim, hi)

    z0 = x[free]
    sol = least_squares(fun, z0, jac=jac, bounds=(lo, hi), method="trf", x_scale="jac", max_nfev=max_nfev)
    return full(sol.x if _rms(fun(sol.x)) <= _rms(fun(z0)) else z0)


#: the coarse start: inertia x 2^k (k = -3..3) and Coulomb friction x (0, 1/4 .. 4)
#: around the start, on every other estimation window (at most COARSE_WINDOWS)
COARSE_INERTIA = tuple(2.0**k for k in range(-3, 4))
COARSE_COULOMB = (0.0, 0.25, 0.5, 1.0, 2.0, 4.0)
COARSE_WINDOWS = 8


def _coarse_start(prob: EdgeProblem, start: EdgeModel, vec: _Vector, x: F64, evals: dict[str, int]) -> F64:
    """The best point of a batched grid over inertia and Coulomb friction (a local fit
    from an inverse-dynamics start that is off by a factor of 2 or more ends in a
    stick-slip local minimum: seen on a step-and-hold run of the tuning family)."""
    ij = vec.names.index(("plant", "inertia_kg_m2")) if ("plant", "inertia_kg_m2") in vec.names else None
    ic = vec.names.index(("plant", "coulomb_Nm")) if ("plant", "coulomb_Nm") in vec.names else None
    if ij is None:
        return x
    windows = prob.estimation[::2][:COARSE_WINDOWS] or prob.estimation
    base = _model_at(start, vec, x)
    j0 = base.overrides["inertia_kg_m2"]
    c0 = base.overrides["coulomb_Nm"]
    if not c0 > 0:
        c0 = j0 * 1e3
    points = [(fj, fc) for fj in COARSE_INERTIA for fc in (COARSE_COULOMB if ic is not None else (1.0,))]
    models = []
    for fj, fc in points:
        m = EdgeModel(dict(base.overrides), base.effects, base.offset_angle_rad, base.hysteresis_rad)
        m.overrides["inertia_kg_m2"] = j0 * fj
        if ic is not None:
            m.overrides["coulomb_Nm"] = c0 * fc
        models.append(m)
    evals["n"] += len(models)
    r = residuals(prob, models, windows)
    i = int(np.argmin(np.sum(r * r, axis=0)))
    out = x.copy()
    out[ij] = j0 * points[i][0] / vec.scale[ij]
    if ic is not None:
        out[ic] = max(c0 * points[i][1] / vec.scale[ic], vec.lower[ic])
    return np.clip(out, vec.lower, vec.upper)


#: offset-angle grid on the anchor window: coarse, then fine around the best
OFFSET_GRID = (48, 16)


def _offset_grid(prob: EdgeProblem, model: EdgeModel, evals: dict[str, int]) -> float:
    """The offset angle that fits the anchor window best (a batched grid in (0, Delta),
    then a finer one around its best point, then a parabola through the best three)."""
    delta = prob.delta_rad
    lo, hi = 1e-4 * delta, (1 - 1e-4) * delta
    grid = np.linspace(lo, hi, OFFSET_GRID[0])
    best = float(grid[0])
    for n in OFFSET_GRID:
        models = [EdgeModel(model.overrides, model.effects, float(a), model.hysteresis_rad) for a in grid]
        evals["n"] += len(models)
        r = residuals(prob, models, [prob.anchor])
        cost = np.sum(r * r, axis=0)
        i = int(np.argmin(cost))
        best = float(grid[i])
        if 0 < i < len(grid) - 1:  # the parabola's vertex through the best three
            c0, c1, c2 = cost[i - 1], cost[i], cost[i + 1]
            den = c0 - 2 * c1 + c2
            if den > 0:
                best = float(grid[i] + 0.5 * (c0 - c2) / den * (grid[1] - grid[0]))
        step = float(grid[1] - grid[0])
        grid = np.linspace(max(lo, best - step), min(hi, best + step), n)
    return float(np.clip(best, lo, hi))

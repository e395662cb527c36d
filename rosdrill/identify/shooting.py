"""Multiple shooting of K models at once: the windows of a run, each from the measured state.

K variants of one model (per-drill inertia, damping, Coulomb friction and effect
parameters) run as the K drills of one batched MuJoCo model (`rosdrill.sim.plant.Plant`)
under the same measured command: one call gives the K simulated trajectories, which is
what a finite-difference Jacobian needs (the parameter refinement,
`rosdrill.identify.refine`) and, for K = 1, what a replay reports.

Each window starts at the measured position. Its initial speed is not measured: it
is the one whose simulated first `FIT_SAMPLES` positions fit the measured ones best
(Gauss-Newton steps on one parameter per drill, the best iterate kept). A central difference of the
positions misses the speed by about (w dt)^2 / 6 of its value (0.4 % at 500 Hz and
20 kHz), and the nearly undamped rotor integrates that into a drift of several
percent of the stroke over a window; the fit reproduces a simulated run to 1e-13.
Command stages (a delay, a lag) start from the state the commands before the window
leave them in (`PRIME_SAMPLES` samples fed through them, without physics).
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Mapping
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from rosdrill.identify.simmodel import effect_hook
from rosdrill.sim.blocks import EffectHook, WindowedStage, command_sequence
from rosdrill.sim.loop import control_substeps
from rosdrill.sim.plant import Plant

__all__ = ["FIT_SAMPLES", "PRIME_SAMPLES", "Batch", "batched_least_squares", "shoot", "window_bounds"]

F64 = NDArray[np.float64]
#: samples at a window's start its initial speed is fitted to
FIT_SAMPLES = 8
#: Gauss-Newton steps of the initial-speed fit (the best iterate is kept: friction
#: makes the fit non-smooth where the rotor reverses or sticks in the first samples)
FIT_ITERATIONS = 4
#: samples of command history fed through the command stages before a window
PRIME_SAMPLES = 64


def window_bounds(
    n: int, window_samples: int, keep: NDArray[np.bool_] | None = None
) -> list[tuple[int, int]]:
    """[a, b) windows of ``window_samples`` over n samples; with ``keep``, only the
    windows whose every sample is kept."""
    w = max(2, int(window_samples))
    out = [(a, min(a + w, n)) for a in range(0, n, w)]
    out = [(a, b) for a, b in out if b - a >= 2]
    if keep is not None:
        out = [(a, b) for a, b in out if bool(np.all(keep[a:b]))]
    return out


class Batch:
    """K drills of one model under one command sequence."""

    def __init__(
        self,
        spec: mujoco.MjSpec,
        k: int,
        overrides: Mapping[str, Any],
        effects: Mapping[str, Mapping[str, Any]],
        dt: float,
        threads: int = 1,
    ) -> None:
        self.k = k
        self.plant = Plant(k, spec.copy(), overrides=dict(overrides) or None, threads=threads)
        self.hook: EffectHook | None = effect_hook(effects)
        h = float(self.plant.model.opt.timestep)
        self.n_sub = control_substeps(1.0 / dt, h)
        self.dt = dt
        self.m, self.d, self.drv = self.plant.models[0], self.plant.datas[0], self.plant.drives[0]
        self._theta = np.empty((self.n_sub, k))
        self._omega = np.empty((self.n_sub, k))
        self._cmd = np.empty(k)
        self._primed: list[Any] = []
        self._primed_at = -1

    def start(self, position: float | F64, speed: F64, command: F64, a: int) -> None:
        """The plant at (position, speed) and the stages primed for window start ``a``
        (primed once per window, then restored from a copy)."""
        m, d, drv = self.m, self.d, self.drv
        mujoco.mj_resetData(m, d)
        d.qpos[drv.qpos] = position
        d.qvel[drv.dof] = speed
        mujoco.mj_forward(m, d)
        if self.hook is not None:
            self.hook.reset(self.plant)
            if not self.hook.stages:
                return
            if self._primed_at != a:
                self._prime(command, a)
                self._primed = copy.deepcopy(self.hook.stages)
                self._primed_at = a
            else:
                self.hook.stages = copy.deepcopy(self._primed)

    def _prime(self, command: F64, start: int) -> None:
        assert self.hook is not None
        first = max(0, start - PRIME_SAMPLES)
        for stage in self.hook.stages:
            if isinstance(stage, WindowedStage):
                stage.start_at(first * self.n_sub)
        if not self.hook.stages:
            return
        sl = slice(0, self.k)
        for j in range(first, start):
            u = np.full(self.k, command[j])
            for _ in range(self.n_sub):
                x = u
                for stage in self.hook.stages:
                    x = stage.apply(x, sl)

    def run(self, command: F64, a: int, b: int, out: F64) -> None:
        """Samples a..b-1 into out[(b - a), K]: the state at each sample's start."""
        d, drv = self.d, self.drv
        for j in range(a, b):
            out[j - a] = d.qpos[drv.qpos]
            self._cmd[:] = command[j]
            self.plant.advance(self._cmd, self.n_sub, self._theta, self._omega, j * self.dt, self.hook)

    def run_fine(self, command: F64, a: int, b: int, q_out: F64, w_out: F64) -> None:
        """Samples a..b-1 at every physics step: q_out, w_out[(b - a) n_sub + 1, K], the
        state at the window's start first, then after each step."""
        d, drv, n = self.d, self.drv, self.n_sub
        q_out[0] = d.qpos[drv.qpos]
        w_out[0] = d.qvel[drv.dof]
        for j in range(a, b):
            self._cmd[:] = command[j]
            self.plant.advance(self._cmd, n, self._theta, self._omega, j * self.dt, self.hook)
            i = 1 + (j - a) * n
            q_out[i : i + n] = self._theta
            w_out[i : i + n] = self._omega

    # -- windows side by side: each drill its own window of the run --------------------------
    def start_states(self, position: F64, speed: F64) -> None:
        """Every drill at its own (position, speed); its command comes from `commands`."""
        plant = self.plant
        for m, d, sl, drv in zip(plant.models, plant.datas, plant.slices, plant.drives, strict=True):
            mujoco.mj_resetData(m, d)
            d.qpos[drv.qpos] = position[sl]
            d.qvel[drv.dof] = speed[sl]
            mujoco.mj_forward(m, d)
        if self.hook is not None:
            self.hook.reset(plant)

    def commands(self, command: F64, starts: NDArray[np.int64], n_samples: int) -> tuple[F64, F64]:
        """The amplifier's input at each physics step of ``n_samples`` samples from each
        drill's start sample (``starts``, one per drill), and each step's time: the command
        held per sample through the command stages, primed by the `PRIME_SAMPLES` samples
        before the start (those before the run's first count as zero: fresh stages); past
        the run's end the last sample is held. ((n_samples n_sub, K) each.)"""
        n, h, total = self.n_sub, float(self.plant.model.opt.timestep), len(command)
        rows = np.arange(-PRIME_SAMPLES, n_samples)
        j = starts[None, :] + rows[:, None]
        u = np.where(j >= 0, command[np.clip(j, 0, total - 1)], 0.0)
        u = np.repeat(u, n, axis=0)
        skip = PRIME_SAMPLES * n
        if self.hook is not None and self.hook.stages:
            u = command_sequence(self.hook.stages, h, u, (starts - PRIME_SAMPLES) * n)
        sample = starts[None, :] + np.repeat(np.arange(n_samples), n)[:, None]
        sub = np.tile(np.arange(n), n_samples)[:, None]
        return np.ascontiguousarray(u[skip:]), sample * self.dt + sub * h

    def run_steps(self, ctrl: F64, time_s: F64, q_out: F64, w_out: F64) -> None:
        """Physics steps under per-drill inputs ``ctrl`` (steps, K) at times ``time_s``:
        q_out, w_out[(steps + 1), K], the state at the start first, then after each step.
        The plant's chunks step in parallel (``threads``; mj_step releases the GIL)."""
        plant = self.plant
        if len(plant.models) == 1:
            self._run_chunk(0, ctrl, time_s, q_out, w_out)
        else:
            plant._each(lambda i: self._run_chunk(i, ctrl, time_s, q_out, w_out))

    def _run_chunk(self, i: int, ctrl: F64, time_s: F64, q_out: F64, w_out: F64) -> None:
        plant, hook = self.plant, self.hook
        m, d, sl, drv = plant.models[i], plant.datas[i], plant.slices[i], plant.drives[i]
        qpos, qvel, act, jq, jv = d.qpos, d.qvel, drv.actuator, drv.qpos, drv.dof
        u, t = ctrl[:, sl], time_s[:, sl]
        q_out[0, sl] = qpos[jq]
        w_out[0, sl] = qvel[jv]
        terms = hook is not None and bool(hook.terms)
        for s in range(u.shape[0]):
            d.ctrl[act] = u[s]
            if terms:
                assert hook is not None
                hook.joint_step(m, d, sl, drv, t[s])
            mujoco.mj_step(m, d)
            q_out[s + 1, sl] = qpos[jq]
            w_out[s + 1, sl] = qvel[jv]

    def close(self) -> None:
        self.plant.close()


def shoot(
    spec: mujoco.MjSpec,
    position: F64,
    command: F64,
    dt: float,
    bounds: list[tuple[int, int]],
    overrides: Mapping[str, Any] | None = None,
    effects: Mapping[str, Mapping[str, Any]] | None = None,
    k: int = 1,
    speeds: list[F64] | None = None,
) -> F64:
    """The simulated positions (len(position), K) over the windows ``bounds`` (NaN outside).

    ``overrides`` and the ``effects``' parameters are scalars or (K,) arrays (one model
    per drill). ``speeds``, where given, receives each window's fitted initial speeds.
    """
    batch = Batch(spec, k, overrides or {}, effects or {}, dt)
    guess = np.gradient(position, dt)
    out = np.full((len(position), k), np.nan)
    fit_q0 = np.empty((FIT_SAMPLES, k))
    fit_q1 = np.empty((FIT_SAMPLES, k))
    try:
        for a, b in bounds:
            v = np.full(k, float(guess[a]))
            m = min(FIT_SAMPLES, b - a)
            if m >= 3:
                target = position[a : a + m, None]
                scale = max(float(np.max(np.abs(v))), float(np.ptp(target)) / (m * dt), 1e-12)
                eps = 1e-4 * scale
                best_v, best_cost = v.copy(), np.full(k, np.inf)
                for _ in range(FIT_ITERATIONS):
                    batch.start(position[a], v, command, a)
                    batch.run(command, a, a + m, fit_q0[:m])
                    r = target - fit_q0[:m]
                    cost = np.sum(r * r, axis=0)
                    better = cost < best_cost
                    best_v, best_cost = np.where(better, v, best_v), np.where(better, cost, best_cost)
                    batch.start(position[a], v + eps, command, a)
                    batch.run(command, a, a + m, fit_q1[:m])
                    s = (fit_q1[:m] - fit_q0[:m]) / eps
                    ss = np.sum(s * s, axis=0)
                    v = v + np.where(ss > 0, np.sum(s * r, axis=0) / np.where(ss > 0, ss, 1.0), 0.0)
                v = best_v
            if speeds is not None:
                speeds.append(v.copy())
            batch.start(position[a], v, command, a)
            batch.run(command, a, b, out[a:b])
    finally:
        batch.close()
    return out


def batched_least_squares(
    sim: Callable[[F64], F64], upper: F64
) -> tuple[Callable[[F64], F64], Callable[[F64], F64], dict[bytes, F64]]:
    """``least_squares``'s residual and Jacobian from ``sim`` (rows of parameter vectors
    -> residual columns, one batched simulation): the residual of the last point is
    cached, and the Jacobian's p forward differences (1e-3 of each entry, backwards at
    an upper bound) are one call."""
    cache: dict[bytes, F64] = {}

    def fun(x: F64) -> F64:
        key = x.tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = sim(x[None, :])[:, 0]
        return cache[key]

    def jac(x: F64) -> F64:
        r0 = fun(x)
        h = 1e-3 * np.maximum(np.abs(x), 1e-2)
        h = np.where(x + h > upper, -h, h)
        return (sim(x[None, :] + np.diag(h)) - r0[:, None]) / h[None, :]

    return fun, jac, cache

"""N independent drills advanced together: batched plant, encoder and controllers.

The batched plant is the single-drill MJCF replicated N times in one model (built as
MJCF text and compiled through MjSpec): every copy is its own kinematic tree and its
own one-row friction constraint island, contacts are off, so the copies do not
interact and each performs exactly the arithmetic of the single model (both use the
PGS solver). The N copies are split into one model per thread; ``mj_step`` releases
the GIL, so the chunks step in parallel. Encoder and PID are vectorised over N in
numpy with the scalar blocks' formulas in the same order, so a batched run equals N
scalar runs (tested to 1e-12 rad; in practice bit for bit).

Arrays are (time, rotor): time on axis 0, one column per drill.
"""

from __future__ import annotations

import copy
import math
import os
import xml.etree.ElementTree as ET
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import mujoco
import numpy as np
from numpy.typing import NDArray

from controllers.base import Controller, LoopContext
from controllers.pid import DEFAULT_GAINS
from rosdrill.encoder import EdgeEvents, hermite, hermite_edge_times
from rosdrill.errors import InputError
from rosdrill.loop import SinusoidReference, control_substeps
from rosdrill.plant import DEFAULT_MODEL_PATH, OVERRIDABLE, MujocoPlant

__all__ = [
    "BatchEncoder",
    "BatchPID",
    "BatchPlant",
    "BatchResult",
    "ScalarBank",
    "build_batched_model",
    "run_batched_loop",
]

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


def build_batched_model(model_path: str | Path, n: int) -> mujoco.MjModel:
    """The single-joint model replicated n times in one MjModel (names prefixed dK_)."""
    if n < 1:
        raise InputError("batch.n", "an integer >= 1", n)
    spec = mujoco.MjSpec.from_file(str(model_path))
    root = ET.fromstring(spec.to_xml())
    world = root.find("worldbody")
    actuators = root.find("actuator")
    if (
        world is None
        or actuators is None
        or len(list(world.findall("body"))) != 1
        or len(list(actuators)) != 1
    ):
        raise InputError("plant.model", "a model with one top-level body and one actuator to replicate")
    compiler = root.find("compiler")
    if compiler is None or compiler.attrib.get("inertiafromgeom") != "false":
        raise InputError(
            "plant.model", 'a model with <compiler inertiafromgeom="false"> (explicit inertials) to batch'
        )
    body = world.findall("body")[0]
    motor = list(actuators)[0]
    world.remove(body)
    actuators.remove(motor)
    # Geoms are visual only here (contacts off, inertia explicit): the copies drop them,
    # which changes no arithmetic of the dynamics.
    for el in list(body.iter()):
        for g in list(el.findall("geom")):
            el.remove(g)
    for i in range(n):
        b = copy.deepcopy(body)
        for el in b.iter():
            if "name" in el.attrib:
                el.attrib["name"] = f"d{i}_{el.attrib['name']}"
        world.append(b)
        mo = copy.deepcopy(motor)
        mo.attrib["name"] = f"d{i}_{mo.attrib.get('name', 'motor')}"
        mo.attrib["joint"] = f"d{i}_{mo.attrib['joint']}"
        actuators.append(mo)
    return mujoco.MjSpec.from_string(ET.tostring(root, encoding="unicode")).compile()


class BatchPlant:
    """N drills in ``threads`` MuJoCo models, with per-drill physical parameters.

    Parameters
    ----------
    n : number of drills.
    model_path : the single-drill MJCF.
    overrides : name -> (n,) array (or scalar) for any of `rosdrill.plant.OVERRIDABLE`.
    threads : models stepped in parallel (default: the number of cores, at most n // 64).
    """

    def __init__(
        self,
        n: int,
        model_path: str | Path | None = None,
        overrides: dict[str, Any] | None = None,
        threads: int | None = None,
    ) -> None:
        self.n = int(n)
        self.model_path = Path(model_path) if model_path is not None else DEFAULT_MODEL_PATH
        single = MujocoPlant(self.model_path)  # validates the model and gives nominal values
        self.nominal = single.parameters
        if threads is None:
            threads = max(1, min(os.cpu_count() or 1, self.n // 64))
        threads = max(1, min(int(threads), self.n))
        bounds = np.linspace(0, self.n, threads + 1).round().astype(int)
        self.slices = [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
        cache: dict[int, mujoco.MjModel] = {}
        self.models: list[mujoco.MjModel] = []
        for sl in self.slices:
            size = sl.stop - sl.start
            if size not in cache:
                cache[size] = build_batched_model(self.model_path, size)
            self.models.append(copy.copy(cache[size]) if len(self.models) else cache[size])
        self.datas = [mujoco.MjData(m) for m in self.models]
        self._pool = ThreadPoolExecutor(max_workers=len(self.models)) if len(self.models) > 1 else None
        if overrides:
            self.set_parameters(**overrides)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def __del__(self) -> None:  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass

    def set_parameters(self, **values: Any) -> None:
        for name, value in values.items():
            if name not in OVERRIDABLE:
                raise InputError(f"plant.{name}", f"one of {', '.join(OVERRIDABLE)}")
            arr = np.broadcast_to(np.asarray(value, dtype=np.float64), (self.n,))
            for m, d, sl in zip(self.models, self.datas, self.slices, strict=True):
                part = arr[sl]
                if name == "viscous_Nm_s_per_rad":
                    m.dof_damping[:] = part
                elif name == "coulomb_Nm":
                    m.dof_frictionloss[:] = part
                elif name == "torque_per_volt_Nm_per_V":
                    m.actuator_gear[:, 0] = part
                elif name == "inertia_kg_m2":
                    mujoco.mj_forward(m, d)
                    full = np.zeros((m.nv, m.nv))
                    mujoco.mj_fullM(m, d, full)
                    scale = part / np.diag(full)
                    # body -> drill index through its tree's root body
                    root_of = m.body_rootid
                    roots = m.body_rootid[m.jnt_bodyid]  # root body of each joint's tree
                    for j, r in enumerate(roots):
                        bodies = np.nonzero(root_of == r)[0]
                        m.body_inertia[bodies] *= scale[j]
                        m.body_mass[bodies] *= scale[j]
                    m.dof_armature[:] *= scale
                mujoco.mj_setConst(m, d)

    def inertia_kg_m2(self) -> F64:
        out = np.empty(self.n)
        for m, sl in zip(self.models, self.slices, strict=True):
            d = mujoco.MjData(m)
            mujoco.mj_forward(m, d)
            full = np.zeros((m.nv, m.nv))
            mujoco.mj_fullM(m, d, full)
            out[sl] = np.diag(full)
        return out

    def reset(self) -> None:
        for m, d in zip(self.models, self.datas, strict=True):
            mujoco.mj_resetData(m, d)
            mujoco.mj_forward(m, d)

    @property
    def angle_rad(self) -> F64:
        return np.concatenate([d.qpos for d in self.datas])

    @property
    def velocity_rad_s(self) -> F64:
        return np.concatenate([d.qvel for d in self.datas])

    def advance(self, command_V: F64, n_sub: int, theta_out: F64, omega_out: F64) -> None:
        """Hold ``command_V`` for n_sub physics steps; write angles and speeds after each.

        ``theta_out``, ``omega_out``: (n_sub, n) arrays filled in place.
        """

        def work(i: int) -> None:
            m, d, sl = self.models[i], self.datas[i], self.slices[i]
            d.ctrl[:] = command_V[sl]
            for j in range(n_sub):
                mujoco.mj_step(m, d)
                theta_out[j, sl] = d.qpos
                omega_out[j, sl] = d.qvel

        if self._pool is None:
            work(0)
        else:
            list(self._pool.map(work, range(len(self.models))))

    def step_bare(self, n_steps: int) -> None:
        """Physics only (the benchmark's limit): n_steps mj_step on every chunk, in parallel."""

        def work(i: int) -> None:
            m, d = self.models[i], self.datas[i]
            for _ in range(n_steps):
                mujoco.mj_step(m, d)

        if self._pool is None:
            work(0)
        else:
            list(self._pool.map(work, range(len(self.models))))

    def warnings(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for d in self.datas:
            for i, w in enumerate(d.warning):
                if w.number:
                    key = mujoco.mjtWarning(i).name
                    out[key] = out.get(key, 0) + int(w.number)
        return out


@dataclass
class BatchEdges:
    """Edge events of many drills: rotor index, time, count after, direction."""

    rotor: I64 = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    time_s: F64 = field(default_factory=lambda: np.zeros(0))
    counts_after: I64 = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    direction: I64 = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    def __len__(self) -> int:
        return int(self.rotor.shape[0])

    @classmethod
    def concatenate(cls, parts: list[BatchEdges]) -> BatchEdges:
        if not parts:
            return cls()
        return cls(
            *(
                np.concatenate([getattr(p, f) for p in parts])
                for f in ("rotor", "time_s", "counts_after", "direction")
            )
        )

    def of(self, i: int) -> EdgeEvents:
        sel = self.rotor == i
        return EdgeEvents(self.time_s[sel], self.counts_after[sel], self.direction[sel])


class BatchEncoder:
    """The offset-angle encoder for N drills (one offset angle each)."""

    def __init__(self, counts_per_rev: int, offset_angle_rad: F64) -> None:
        if counts_per_rev <= 0:
            raise InputError("encoder.counts_per_rev", "a positive integer", counts_per_rev)
        self.counts_per_rev = int(counts_per_rev)
        self.resolution_rad = 2.0 * math.pi / self.counts_per_rev
        a = np.asarray(offset_angle_rad, dtype=np.float64)
        if np.any(~((a > 0) & (a < self.resolution_rad))):
            raise InputError("encoder.offset_angle", f"in (0, {self.resolution_rad:.6g}) rad for every drill")
        self.offset_angle_rad = a

    def counts(self, angle_rad: F64) -> I64:
        return np.floor((angle_rad + self.offset_angle_rad) / self.resolution_rad).astype(np.int64)

    def edges(self, t0_s: float, h: float, theta: F64, omega: F64, counts: I64) -> BatchEdges:
        """Edges of every drill over consecutive physics steps.

        ``theta``, ``omega``, ``counts``: (k + 1, n) states at t0, t0 + h, ..., t0 + k h.
        Monotone single crossings (nearly all) are solved at once, vectorised over
        steps and drills, on the cubic Hermite; steps whose speed changes sign or that
        cross more than one edge go through the scalar `hermite_edge_times`.
        """
        delta = self.resolution_rad
        c0, c1 = counts[:-1], counts[1:]
        om0, om1 = omega[:-1], omega[1:]
        changed = c0 != c1
        turning = om0 * om1 <= 0.0
        simple = changed & ~turning & (np.abs(c1 - c0) == 1)
        parts: list[BatchEdges] = []
        js, rs = np.nonzero(simple)
        if len(js):
            parts.append(self._solve_simple(js, rs, t0_s, h, theta, omega, c0, c1, delta))
        # A step whose speed changes sign but whose end counts agree has an edge only if
        # the cubic's interior extremum reaches another count: checked vectorised.
        quiet = turning & ~changed
        qj, qr = np.nonzero(quiet)
        if len(qj):
            recross = self._extremum_recrosses(qj, qr, h, theta, omega, c0, delta)
            quiet[qj[~recross], qr[~recross]] = False
            quiet[qj[recross], qr[recross]] = True
        oj, orr = np.nonzero((changed & ~simple) | quiet)
        for j, r in zip(oj.tolist(), orr.tolist(), strict=True):
            ta = t0_s + j * h
            ev = hermite_edge_times(
                ta,
                ta + h,
                float(theta[j, r]),
                float(theta[j + 1, r]),
                float(omega[j, r]),
                float(omega[j + 1, r]),
                delta,
                float(self.offset_angle_rad[r]),
            )
            if len(ev):
                parts.append(
                    BatchEdges(np.full(len(ev), r, dtype=np.int64), ev.time_s, ev.counts_after, ev.direction)
                )
        out = BatchEdges.concatenate(parts)
        if len(parts) > 1:  # time order within each drill, as the scalar loop reports them
            order = np.lexsort((out.time_s, out.rotor))
            out = BatchEdges(
                out.rotor[order], out.time_s[order], out.counts_after[order], out.direction[order]
            )
        return out

    def _extremum_recrosses(
        self, js: I64, rs: I64, h: float, theta: F64, omega: F64, c0: I64, delta: float
    ) -> NDArray[np.bool_]:
        p0, p1 = theta[js, rs], theta[js + 1, rs]
        m0, m1 = omega[js, rs] * h, omega[js + 1, rs] * h
        a = 6 * p0 + 3 * m0 - 6 * p1 + 3 * m1
        b = -6 * p0 - 4 * m0 + 6 * p1 - 2 * m1
        c = m0
        out = np.zeros(len(js), dtype=bool)
        disc = b * b - 4 * a * c
        with np.errstate(divide="ignore", invalid="ignore"):
            root = np.sqrt(np.maximum(disc, 0.0))
            cand = [(-b - root) / (2 * a), (-b + root) / (2 * a), -c / b]
        for k, sk in enumerate(cand):
            valid = np.isfinite(sk) & (sk > 0) & (sk < 1)
            valid &= (np.abs(a) > 1e-300) & (disc >= 0) if k < 2 else (np.abs(a) <= 1e-300)
            val, _ = hermite(sk, p0, p1, m0, m1)
            with np.errstate(invalid="ignore"):
                cnt = np.floor((val + self.offset_angle_rad[rs]) / delta)
            out |= valid & (cnt != c0[js, rs])
        return out

    def _solve_simple(
        self, js: I64, rs: I64, t0_s: float, h: float, theta: F64, omega: F64, c0: I64, c1: I64, delta: float
    ) -> BatchEdges:
        up = c1[js, rs] > c0[js, rs]
        k = np.where(up, c1[js, rs], c0[js, rs])
        target = k * delta - self.offset_angle_rad[rs]
        p0, p1 = theta[js, rs], theta[js + 1, rs]
        m0, m1 = omega[js, rs] * h, omega[js + 1, rs] * h
        lo, hi = np.zeros(len(js)), np.ones(len(js))
        f_lo = p0 - target
        s = np.full(len(js), 0.5)
        for _ in range(60):
            f, df = hermite(s, p0, p1, m0, m1)
            f = f - target
            same = (f > 0) == (f_lo > 0)
            lo = np.where(same, s, lo)
            f_lo = np.where(same, f, f_lo)
            hi = np.where(same, hi, s)
            with np.errstate(divide="ignore", invalid="ignore"):
                newton = s - f / df
            ok = (newton > lo) & (newton < hi) & np.isfinite(newton)
            done = (f == 0.0) | (hi - lo < 1e-15)
            s = np.where(done, s, np.where(ok, newton, 0.5 * (lo + hi)))
            # 1e-15 rad of angle is ~1e-14 s of edge time at a tenth of the peak speed.
            if done.all() or np.all(np.abs(f) <= 1e-15):
                break
        direction = np.where(up, 1, -1).astype(np.int64)
        times = t0_s + js * h + s * h
        return BatchEdges(rs.astype(np.int64), times, np.where(up, k, k - 1).astype(np.int64), direction)


class BatchController(Protocol):
    """A controller for N drills: arrays in, (n,) commands out."""

    def reset(self, context: LoopContext, n: int) -> None: ...

    def step(
        self, time_s: float, measured_angle_rad: F64, reference_rad: float, edges: BatchEdges
    ) -> F64: ...


class BatchPID:
    """The `controllers.pid.PID` law vectorised over N drills (gains scalar or (n,)).

    Same formulas, in the same order, as the scalar PID: a batched run reproduces the
    scalar runs to the last bit.
    """

    def __init__(
        self,
        kp_V_per_rad: Any = DEFAULT_GAINS["kp_V_per_rad"],
        ki_V_per_rad_s: Any = DEFAULT_GAINS["ki_V_per_rad_s"],
        kd_V_s_per_rad: Any = DEFAULT_GAINS["kd_V_s_per_rad"],
        derivative_filter_s: Any = DEFAULT_GAINS["derivative_filter_s"],
        command_limit_V: float | None = None,
    ) -> None:
        self.kp = np.asarray(kp_V_per_rad, dtype=np.float64)
        self.ki = np.asarray(ki_V_per_rad_s, dtype=np.float64)
        self.kd = np.asarray(kd_V_s_per_rad, dtype=np.float64)
        self.tf = np.asarray(derivative_filter_s, dtype=np.float64)
        self.command_limit_V = command_limit_V

    def reset(self, context: LoopContext, n: int) -> None:
        self._ts = context.control_period_s
        self._limit = self.command_limit_V if self.command_limit_V is not None else context.command_limit_V
        self._integral = np.zeros(n)
        self._derivative = np.zeros(n)
        self._previous: F64 | None = None

    def step(self, time_s: float, measured_angle_rad: F64, reference_rad: float, edges: BatchEdges) -> F64:
        error = reference_rad - measured_angle_rad
        previous = error if self._previous is None else self._previous
        self._previous = error
        tf_plus_ts = self.tf + self._ts
        self._derivative = (self.tf * self._derivative + self.kd * (error - previous)) / tf_plus_ts
        proportional = self.kp * error
        candidate = self._integral + self.ki * self._ts * error
        unsaturated = proportional + candidate + self._derivative
        winding_out = ((unsaturated > self._limit) & (error > 0)) | (
            (unsaturated < -self._limit) & (error < 0)
        )
        self._integral = np.where(winding_out, self._integral, candidate)
        command = proportional + self._integral + self._derivative
        return np.minimum(np.maximum(command, -self._limit), self._limit)


class ScalarBank:
    """Any scalar controllers (one per drill) behind the batch interface.

    Correct for every controller, vectorised for none: its cost is N Python calls per
    control period. Use a vectorised controller (`BatchPID`) where speed matters.
    """

    def __init__(self, controllers: list[Controller]) -> None:
        self.controllers = controllers

    def reset(self, context: LoopContext, n: int) -> None:
        if len(self.controllers) != n:
            raise InputError("controller", f"{n} scalar controllers, one per drill", len(self.controllers))
        for c in self.controllers:
            c.reset(context)

    def step(self, time_s: float, measured_angle_rad: F64, reference_rad: float, edges: BatchEdges) -> F64:
        out = np.empty(len(self.controllers))
        empty = EdgeEvents()
        by_rotor: dict[int, list[int]] = {}
        for idx, r in enumerate(edges.rotor.tolist()):
            by_rotor.setdefault(r, []).append(idx)
        for i, c in enumerate(self.controllers):
            rows = by_rotor.get(i)
            ev = (
                EdgeEvents(edges.time_s[rows], edges.counts_after[rows], edges.direction[rows])
                if rows
                else empty
            )
            out[i] = c.step(time_s, float(measured_angle_rad[i]), reference_rad, ev)
        return out


@dataclass
class BatchResult:
    """A batched run: (time, drill) arrays, time on axis 0."""

    time_s: F64
    angle_true_rad: F64
    encoder_counts: I64
    command_V: F64
    reference_rad: F64
    edges: BatchEdges
    offset_angle_rad: F64
    counts_per_rev: int
    parameters: dict[str, F64]
    metadata: dict[str, Any]

    def edges_of(self, i: int) -> EdgeEvents:
        return self.edges.of(i)

    def record(self, i: int) -> Any:
        """Drill i as a `rosdrill.record.RunRecord` (for the descriptors)."""
        from rosdrill.record import RunRecord

        return RunRecord(
            time_s=self.time_s,
            command_V=self.command_V[:, i].copy(),
            encoder_counts=self.encoder_counts[:, i].copy(),
            counts_per_rev=self.counts_per_rev,
            torque_per_volt_Nm_per_V=float(self.parameters["torque_per_volt_Nm_per_V"][i]),
            angle_true_rad=self.angle_true_rad[:, i].copy(),
            reference_rad=self.reference_rad,
            edges=self.edges.of(i),
            offset_angle_rad=float(self.offset_angle_rad[i]),
            model={k: float(v[i]) for k, v in self.parameters.items()},
            metadata=dict(self.metadata),
        )


def run_batched_loop(
    plant: BatchPlant,
    encoder: BatchEncoder,
    controller: BatchController,
    reference: SinusoidReference,
    *,
    control_rate_hz: float = 20_000.0,
    duration_s: float = 0.2,
    record_edges: bool = True,
) -> BatchResult:
    """The closed loop of `rosdrill.loop.run_closed_loop`, for N drills at once."""
    n_rot = plant.n
    if encoder.offset_angle_rad.shape != (n_rot,):
        raise InputError("encoder.offset_angle", f"one offset per drill ({n_rot})")
    h = plant.nominal.timestep_s
    n_sub = control_substeps(control_rate_hz, h)
    period_s = n_sub * h
    n = max(1, round(duration_s / period_s))
    plant.reset()
    limit = plant.nominal.command_limit_V
    controller.reset(
        LoopContext(period_s, encoder.resolution_rad, limit, reference.amplitude_rad, reference.frequency_hz),
        n_rot,
    )
    time_s = np.arange(n, dtype=np.float64) * period_s
    angle = np.empty((n, n_rot))
    counts = np.empty((n, n_rot), dtype=np.int64)
    command = np.empty((n, n_rot))
    ref = np.empty(n)
    theta_sub = np.empty((n_sub + 1, n_rot))
    omega_sub = np.empty((n_sub + 1, n_rot))
    theta_sub[0] = plant.angle_rad
    omega_sub[0] = plant.velocity_rad_s
    c_now = encoder.counts(theta_sub[0])
    edge_parts: list[BatchEdges] = []
    pending = BatchEdges()
    delta = encoder.resolution_rad
    for k in range(n):
        t_k = k * period_s
        angle[k] = theta_sub[0]
        counts[k] = c_now
        r_k = reference(t_k)
        ref[k] = r_k
        measured: F64 = (delta * c_now).astype(np.float64)
        u = controller.step(t_k, measured, r_k, pending)
        u = np.asarray(u, dtype=np.float64)
        command[k] = u
        plant.advance(u, n_sub, theta_sub[1:], omega_sub[1:])
        sub_counts = encoder.counts(theta_sub)
        pending = encoder.edges(t_k, h, theta_sub, omega_sub, sub_counts)
        if record_edges and len(pending):
            edge_parts.append(pending)
        c_now = sub_counts[-1]
        theta_sub[0] = theta_sub[-1]
        omega_sub[0] = omega_sub[-1]
    params = {
        "inertia_kg_m2": plant.inertia_kg_m2(),
        "viscous_Nm_s_per_rad": np.concatenate([m.dof_damping.copy() for m in plant.models]),
        "coulomb_Nm": np.concatenate([m.dof_frictionloss.copy() for m in plant.models]),
        "torque_per_volt_Nm_per_V": np.concatenate([m.actuator_gear[:, 0].copy() for m in plant.models]),
    }
    return BatchResult(
        time_s=time_s,
        angle_true_rad=angle,
        encoder_counts=counts,
        command_V=command,
        reference_rad=ref,
        edges=BatchEdges.concatenate(edge_parts),
        offset_angle_rad=encoder.offset_angle_rad.copy(),
        counts_per_rev=encoder.counts_per_rev,
        parameters=params,
        metadata={
            "control_rate_hz": 1.0 / period_s,
            "physics_substeps": n_sub,
            "mujoco_warnings": plant.warnings(),
            "threads": len(plant.models),
        },
    )

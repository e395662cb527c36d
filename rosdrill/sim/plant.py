"""The plant: N drills (rotor, holder, pipette on one joint) stepped by MuJoCo.

The plant block only integrates physics: it takes a command in volts per drill (the
amplifier input; torque = torque_per_volt x command) and exposes each drill's joint
angle and speed. Sampling, holding and sensing live in the loop and the encoder.

One drill is the MJCF as it is. N drills are the MJCF replicated N times in one
model (built as MJCF text and compiled through MjSpec): every copy is its own
kinematic tree and its own one-row friction constraint island, contacts are off, so
the copies do not interact and each performs exactly the arithmetic of the single
model (both use the PGS solver). The copies are split into one model per thread;
``mj_step`` releases the GIL, so the chunks step in parallel. A batched run equals N
single-drill runs bit for bit (tested).

Arrays are (time, drill): time on axis 0, one column per drill.
"""

from __future__ import annotations

import copy
import logging
import math
import os
import threading
import xml.etree.ElementTree as ET
from collections.abc import Iterator, Mapping
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Protocol

import mujoco
import numpy as np
from numpy.typing import NDArray

from rosdrill.io.errors import InputError

__all__ = [
    "DEFAULT_MODEL_PATH",
    "MAX_PHYSICS_STEP_S",
    "OVERRIDABLE",
    "PLANT_PARAMETERS",
    "MujocoPlant",
    "Plant",
    "PlantParameters",
    "StepHook",
    "asset_path",
    "available_threads",
    "build_batched_model",
    "check_plant_parameters",
    "load_spec",
    "mujoco_warnings_logged",
]

F64 = NDArray[np.float64]


def asset_path(relative: str) -> Path:
    """A file of assets/: from the checkout, else from the installed package data."""
    checkout = Path(__file__).resolve().parents[2] / "assets" / relative
    if checkout.is_file():
        return checkout
    from importlib.resources import files

    return Path(str(files("rosdrill_assets").joinpath(relative)))


DEFAULT_MODEL_PATH = asset_path("rosdrill/rosdrill.xml")
_INTEGRATORS = {int(v): k.removeprefix("mjINT_") for k, v in mujoco.mjtIntegrator.__members__.items()}

#: The physical parameters a run may set, with the range each must lie in (SI).
PLANT_PARAMETERS: dict[str, tuple[str, float]] = {
    "inertia_kg_m2": (">", 0.0),
    "viscous_Nm_s_per_rad": (">=", 0.0),
    "coulomb_Nm": (">=", 0.0),
    "torque_per_volt_Nm_per_V": (">", 0.0),
}
OVERRIDABLE = tuple(PLANT_PARAMETERS)
#: The coarsest physics step a run may take (a bench run, a configuration's
#: ``[plant] physics_step_s``): twice the asset's 2.5e-5 s.
MAX_PHYSICS_STEP_S = 5e-5


def load_spec(path: str | Path | None = None) -> mujoco.MjSpec:
    """The MJCF at ``path`` (None: the drill's asset) as an MjSpec; `InputError` naming
    ``plant.model`` where the file is missing or does not parse."""
    p = DEFAULT_MODEL_PATH if path is None else Path(path)
    if not p.is_file():
        raise InputError("plant.model", "an existing MJCF file", str(p))
    try:
        return mujoco.MjSpec.from_file(str(p))
    except ValueError as exc:  # in one line: MuJoCo's message runs over several
        first = " ".join(str(exc).split())[:80] or "parse error"
        raise InputError("plant.model", f"an MJCF file that parses ({first})", str(p)) from None


def physics_variant(
    timestep_s: float,
    integrator: mujoco.mjtIntegrator | None = None,
    source: str | Path | mujoco.MjSpec = DEFAULT_MODEL_PATH,
) -> mujoco.MjSpec:
    """The drill's MJCF (or ``source``: a file, or a spec, copied) with another physics
    step (MjSpec): ``option.timestep``, the integrator where given, and every joint's
    friction solref time constant 2 h, the least MuJoCo allows (the asset's choice at its
    own step; `scripts/timestep_study.py`)."""
    if not (isinstance(timestep_s, (int, float)) and math.isfinite(timestep_s) and timestep_s > 0):
        raise InputError("timestep_s", "a number of seconds > 0", timestep_s)
    spec = source.copy() if isinstance(source, mujoco.MjSpec) else mujoco.MjSpec.from_file(str(source))
    spec.option.timestep = float(timestep_s)
    if integrator is not None:
        spec.option.integrator = integrator
    for joint in spec.joints:
        joint.solref_friction = [2 * float(timestep_s), 1.0]
    return spec


def check_plant_parameters(
    values: Mapping[str, Any], n: int | None = None, section: str = "plant"
) -> dict[str, F64]:
    """The one validator of plant parameters: names, numbers, ranges; scalar or per drill.

    Returns float arrays (0-d for a scalar, or broadcast to ``(n,)`` where ``n`` is
    given). Raises `InputError` naming ``section.NAME`` and the allowed range.
    """
    out: dict[str, F64] = {}
    for name, value in values.items():
        if name not in PLANT_PARAMETERS:
            raise InputError(f"{section}.{name}", f"one of {', '.join(OVERRIDABLE)}")
        op, bound = PLANT_PARAMETERS[name]
        allowed = f"a finite number {op} {bound:g}"
        if isinstance(value, (bool, str, bytes)) or (
            isinstance(value, (list, tuple, np.ndarray)) and any(isinstance(v, (bool, str)) for v in value)
        ):
            raise InputError(f"{section}.{name}", allowed, value)
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError(f"{section}.{name}", allowed, value) from None
        if n is not None:
            try:
                arr = np.broadcast_to(arr, (n,))
            except ValueError:
                raise InputError(f"{section}.{name}", f"one value or {n} values (one per drill)") from None
        if arr.size == 0 or arr.ndim > 1:
            raise InputError(f"{section}.{name}", f"{allowed}, or one per drill", value)
        ok = np.isfinite(arr) & (arr > bound if op == ">" else arr >= bound)
        if not np.all(ok):
            raise InputError(f"{section}.{name}", allowed, float(arr.ravel()[np.argmin(ok.ravel())]))
        out[name] = arr
    return out


@dataclass(frozen=True)
class PlantParameters:
    """Physical parameters of one drill, SI units."""

    inertia_kg_m2: float
    viscous_Nm_s_per_rad: float
    coulomb_Nm: float
    torque_per_volt_Nm_per_V: float
    command_limit_V: float
    timestep_s: float
    integrator: str

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def _compile(source: str | Path | mujoco.MjSpec) -> tuple[mujoco.MjSpec, mujoco.MjModel]:
    if isinstance(source, mujoco.MjSpec):
        return source, source.compile()
    path = Path(source)
    if not path.is_file():
        raise InputError("plant.model", "an existing MJCF file", str(path))
    try:
        spec = mujoco.MjSpec.from_file(str(path))
        return spec, spec.compile()
    except ValueError as exc:  # MuJoCo raises ValueError on parse and compile errors
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else "compile error"
        raise InputError("plant.model", f"an MJCF file that compiles ({first})", str(path)) from None


def _drive(m: mujoco.MjModel) -> tuple[int, int]:
    """(actuator, joint) of the amplifier: the actuator named "amplifier", else the first."""
    if m.nu < 1:
        raise InputError("plant.model", "a model with a motor actuator (the amplifier)", "no actuators")
    names = [m.actuator(i).name for i in range(m.nu)]
    act = names.index("amplifier") if "amplifier" in names else 0
    if int(m.actuator_trntype[act]) != int(mujoco.mjtTrn.mjTRN_JOINT):
        raise InputError("plant.model", "an amplifier actuator that drives a joint")
    joint = int(m.actuator_trnid[act, 0])
    if int(m.jnt_type[joint]) not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
        raise InputError("plant.model", "a model whose driven joint is a hinge or a slide")
    return act, joint


def build_batched_model(source: str | Path | mujoco.MjSpec, n: int) -> mujoco.MjModel:
    """The drill model replicated n times in one MjModel (names prefixed dK_)."""
    if n < 1:
        raise InputError("batch.n", "an integer >= 1", n)
    spec = source if isinstance(source, mujoco.MjSpec) else mujoco.MjSpec.from_file(str(source))
    root = ET.fromstring(spec.to_xml())
    world = root.find("worldbody")
    actuators = root.find("actuator")
    if world is None or actuators is None or len(world.findall("body")) != 1:
        raise InputError("plant.model", "a model with one top-level body to replicate")
    compiler = root.find("compiler")
    if compiler is None or compiler.attrib.get("inertiafromgeom") != "false":
        raise InputError(
            "plant.model", 'a model with <compiler inertiafromgeom="false"> (explicit inertials) to batch'
        )
    body = world.findall("body")[0]
    motors = list(actuators)
    world.remove(body)
    for mo in motors:
        actuators.remove(mo)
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
        for motor in motors:
            mo = copy.deepcopy(motor)
            mo.attrib["name"] = f"d{i}_{mo.attrib.get('name', 'motor')}"
            mo.attrib["joint"] = f"d{i}_{mo.attrib['joint']}"
            actuators.append(mo)
    return mujoco.MjSpec.from_string(ET.tostring(root, encoding="unicode")).compile()


def available_threads() -> int:
    """Threads a process steps MuJoCo in at most: ``ROSDRILL_THREADS`` where set (a
    process among others on the same cores: a test worker, a job of a family run), else
    the number of cores."""
    raw = os.environ.get("ROSDRILL_THREADS", "").strip()
    if not raw:
        return os.cpu_count() or 1
    try:
        threads = int(raw)
    except ValueError:
        threads = 0
    if threads < 1:
        raise InputError("ROSDRILL_THREADS", "an integer >= 1", raw)
    return threads


_WARNING_LOCK = threading.Lock()
#: open `mujoco_warnings_logged` blocks, and the warning handler before the first
_warning_blocks: list[Any] = []


@contextmanager
def mujoco_warnings_logged(logger: logging.Logger, level: int = logging.DEBUG) -> Iterator[None]:
    """Within the block, MuJoCo's warnings go to ``logger`` at ``level`` instead of its
    own line on stderr ("WARNING: Nan, Inf or huge value in QACC ..."). For code that
    reads the warnings off ``mjData.warning`` and handles them: the edge fit scores a
    trial model MuJoCo cannot integrate, and an encoder-only calibration printed 1501
    such lines on one family. The handler is process-wide (MuJoCo's is a global): while
    any block is open, every thread's warnings go to the first block's logger; the
    handler before it returns when the last block closes."""
    with _WARNING_LOCK:
        if not _warning_blocks:
            _warning_blocks.append(mujoco.get_mju_user_warning())
            mujoco.set_mju_user_warning(lambda msg: logger.log(level, "MuJoCo: %s", msg))
        else:
            _warning_blocks.append(None)
    try:
        yield
    finally:
        with _WARNING_LOCK:
            before = _warning_blocks.pop()
            if not _warning_blocks:
                mujoco.set_mju_user_warning(before)


#: batched models compiled so far, by the single model's MJCF and the number of copies
#: (the edge fit builds plants of some ninety sizes some two thousand times in one
#: encoder-only calibration: the nineteenth encoder family's command_saturation-1), each
#: with its drills' inertia at qpos0; the oldest go first past `_BATCHED_MAX_BYTES` of
#: models. With 32 models at most, 308 of that run's 1883 plants were compiled again
#: (6.3 s of its 100)
_BATCHED: dict[tuple[str, int], tuple[mujoco.MjModel, F64]] = {}
_BATCHED_MAX_BYTES = 64e6


def _batched_model(spec: mujoco.MjSpec, n: int) -> tuple[mujoco.MjModel, F64]:
    """`build_batched_model`, compiled once per (MJCF, n), and the diagonal of its mass
    matrix at qpos0: the cached model, which the caller copies before changing it (a
    copy is the same model, bit for bit)."""
    key = (spec.to_xml(), n)
    if key not in _BATCHED:
        m = build_batched_model(spec, n)
        while _BATCHED and sum(c.nbuffer for c, _ in _BATCHED.values()) + m.nbuffer > _BATCHED_MAX_BYTES:
            _BATCHED.pop(next(iter(_BATCHED)))
        _BATCHED[key] = (m, _mass_diagonal(m, mujoco.MjData(m)))
    return _BATCHED[key]


def _mass_diagonal(m: mujoco.MjModel, d: mujoco.MjData) -> F64:
    """The diagonal of the joint-space mass matrix at ``d``'s positions (a scratch data)."""
    scratch = mujoco.MjData(m)
    scratch.qpos[:] = d.qpos
    mujoco.mj_forward(m, scratch)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, scratch, full)
    return np.asarray(np.diag(full), dtype=np.float64)


class StepHook(Protocol):
    """Acts before every physics step of a chunk of drills (effect blocks, `rosdrill.sim.blocks`).

    ``sl`` selects the chunk's drills, ``drive`` holds, per drill of the chunk, the
    (actuator, qpos address, dof address) of its amplifier and joint.
    """

    def before_step(
        self, m: mujoco.MjModel, d: mujoco.MjData, sl: slice, drive: Any, time_s: float, command_V: F64
    ) -> None: ...


@dataclass(frozen=True)
class _Drive:
    """Per drill of a chunk: its amplifier, and its joint's qpos and dof addresses.

    Each is a slice where the addresses are consecutive (the usual case: indexing by a
    slice is a view, by an array a copy).
    """

    actuator: Any
    qpos: Any
    dof: Any

    @staticmethod
    def index(addresses: NDArray[np.int64]) -> Any:
        a = addresses.astype(np.int64)
        if len(a) and np.all(np.diff(a) == 1):
            return slice(int(a[0]), int(a[-1]) + 1)
        return a


class Plant:
    """N drills in ``threads`` MuJoCo models, with per-drill physical parameters.

    Parameters
    ----------
    n : number of drills (1 by default).
    model : the single-drill MJCF file or an `mujoco.MjSpec`; the Ros-Drill model in
        ``assets/rosdrill`` by default.
    overrides : name -> value or (n,) values for any of `OVERRIDABLE`, SI units.
        Inertia is changed by scaling every body's inertia (and the joint armature) of
        the drill by one factor, so the mass distribution keeps its shape; MuJoCo's
        derived constants are then recomputed.
    threads : models stepped in parallel (default: the number of cores, at most n // 64).
    """

    def __init__(
        self,
        n: int = 1,
        model: str | Path | mujoco.MjSpec | None = None,
        overrides: Mapping[str, Any] | None = None,
        threads: int | None = None,
    ) -> None:
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise InputError("batch.n", "an integer >= 1", n)
        self.n = int(n)
        source = model if model is not None else DEFAULT_MODEL_PATH
        self.model_path = None if isinstance(source, mujoco.MjSpec) else Path(source)
        self.spec, single = _compile(source)
        _, joint = _drive(single)  # validates the amplifier and its joint
        hinge = int(single.jnt_type[joint]) == int(mujoco.mjtJoint.mjJNT_HINGE)
        self.joint_type = "hinge" if hinge else "slide"
        if threads is None:
            threads = max(1, min(available_threads(), self.n // 64))
        threads = max(1, min(int(threads), self.n))
        bounds = np.linspace(0, self.n, threads + 1).round().astype(int)
        self.slices = [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
        cache: dict[int, tuple[mujoco.MjModel, F64 | None]] = {1: (single, None)}
        self.models: list[mujoco.MjModel] = []
        # each model's mass diagonal while its inertia is as compiled (None: unknown)
        self._compiled_mass: list[F64 | None] = []
        for sl in self.slices:
            size = sl.stop - sl.start
            if size not in cache:
                cache[size] = _batched_model(self.spec, size)
            base, mass = cache[size]
            self.models.append(copy.copy(base) if self.models or size > 1 else base)
            self._compiled_mass.append(mass)
        self.datas = [mujoco.MjData(m) for m in self.models]
        self.drives = [
            self._drives_of(m, sl.stop - sl.start) for m, sl in zip(self.models, self.slices, strict=True)
        ]
        self._pool = ThreadPoolExecutor(max_workers=len(self.models)) if len(self.models) > 1 else None
        if overrides:
            self.set_parameters(**overrides)
        for m, d in zip(self.models, self.datas, strict=True):
            mujoco.mj_forward(m, d)

    @staticmethod
    def _drives_of(m: mujoco.MjModel, size: int) -> _Drive:
        if size == 1:
            act, joint = _drive(m)
            acts, joints = np.array([act]), np.array([joint])
        else:  # the replicated model: copy i's amplifier is the i-th of each copy's actuators
            per_copy = m.nu // size
            first, _ = _drive(m)
            acts = np.arange(size) * per_copy + first % per_copy
            joints = m.actuator_trnid[acts, 0].astype(np.int64)
        return _Drive(
            _Drive.index(acts), _Drive.index(m.jnt_qposadr[joints]), _Drive.index(m.jnt_dofadr[joints])
        )

    # -- one drill's view (the model as the MJCF defines it) -----------------------------
    @property
    def model(self) -> mujoco.MjModel:
        return self.models[0]

    @property
    def data(self) -> mujoco.MjData:
        return self.datas[0]

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def __del__(self) -> None:  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass

    # -- parameters ------------------------------------------------------------------
    def set_parameters(self, **values: Any) -> None:
        """Set physical parameters (SI), one value or one per drill; checked first."""
        checked = check_plant_parameters(values, self.n)
        if not checked:
            return
        for i, (m, d, sl, drv) in enumerate(
            zip(self.models, self.datas, self.slices, self.drives, strict=True)
        ):
            for name, arr in checked.items():
                part = arr[sl]
                if name == "viscous_Nm_s_per_rad":
                    m.dof_damping[drv.dof] = part
                elif name == "coulomb_Nm":
                    m.dof_frictionloss[drv.dof] = part
                elif name == "torque_per_volt_Nm_per_V":
                    m.actuator_gear[drv.actuator, 0] = part
                else:
                    mass = self._compiled_mass[i]
                    if mass is not None and np.array_equal(d.qpos, m.qpos0):
                        now = mass[drv.dof]  # as compiled, at qpos0: no forward pass
                    else:
                        now = self._inertia(m, d, drv)
                    _scale_drills(m, drv, part / now)
                    self._compiled_mass[i] = None
            # Derived constants (invweight0, used by the friction constraint's
            # regulariser): once, after the drills' parameters (computed from the model's
            # own fields and qpos0, whatever was set before)
            mujoco.mj_setConst(m, d)

    @staticmethod
    def _inertia(m: mujoco.MjModel, d: mujoco.MjData, drv: _Drive) -> F64:
        return _mass_diagonal(m, d)[drv.dof]

    def parameter_arrays(self) -> dict[str, F64]:
        """Each drill's physical parameters, (n,) arrays."""
        out: dict[str, list[F64]] = {k: [] for k in OVERRIDABLE}
        for m, d, drv in zip(self.models, self.datas, self.drives, strict=True):
            out["inertia_kg_m2"].append(self._inertia(m, d, drv))
            out["viscous_Nm_s_per_rad"].append(m.dof_damping[drv.dof].copy())
            out["coulomb_Nm"].append(m.dof_frictionloss[drv.dof].copy())
            out["torque_per_volt_Nm_per_V"].append(m.actuator_gear[drv.actuator, 0].copy())
        return {k: np.concatenate(v) for k, v in out.items()}

    @property
    def parameters(self) -> PlantParameters:
        """Drill 0's parameters (every drill's: `parameter_arrays`)."""
        m = self.model
        a = int(np.arange(self.model.nu)[self.drives[0].actuator][0])
        limited = bool(m.actuator_ctrllimited[a])
        arrays = self.parameter_arrays()
        return PlantParameters(
            **{k: float(v[0]) for k, v in arrays.items()},
            command_limit_V=float(np.max(np.abs(m.actuator_ctrlrange[a]))) if limited else math.inf,
            timestep_s=float(m.opt.timestep),
            integrator=_INTEGRATORS.get(int(m.opt.integrator), str(m.opt.integrator)),
        )

    # -- state -------------------------------------------------------------------------
    def reset(self, angle_rad: float = 0.0, velocity_rad_s: float = 0.0) -> None:
        for m, d, drv in zip(self.models, self.datas, self.drives, strict=True):
            mujoco.mj_resetData(m, d)
            d.qpos[drv.qpos] = angle_rad
            d.qvel[drv.dof] = velocity_rad_s
            mujoco.mj_forward(m, d)

    @property
    def time_s(self) -> float:
        return float(self.data.time)

    @property
    def angle_rad(self) -> F64:
        """(n,) joint angles."""
        return np.concatenate([d.qpos[drv.qpos] for d, drv in zip(self.datas, self.drives, strict=True)])

    @property
    def velocity_rad_s(self) -> F64:
        """(n,) joint speeds."""
        return np.concatenate([d.qvel[drv.dof] for d, drv in zip(self.datas, self.drives, strict=True)])

    def set_command(self, command_V: Any) -> None:
        u = np.broadcast_to(np.asarray(command_V, dtype=np.float64), (self.n,))
        for d, sl, drv in zip(self.datas, self.slices, self.drives, strict=True):
            d.ctrl[drv.actuator] = u[sl]

    def step(self) -> None:
        """One physics step of every drill."""
        self._each(lambda i: mujoco.mj_step(self.models[i], self.datas[i]))

    def advance(
        self,
        command_V: F64,
        n_sub: int,
        theta_out: F64,
        omega_out: F64,
        time_s: float = 0.0,
        hook: StepHook | None = None,
    ) -> None:
        """Hold ``command_V`` for n_sub physics steps; write angles and speeds after each.

        ``theta_out``, ``omega_out``: (n_sub, n) arrays filled in place. ``hook`` acts
        before every step (a command chain, joint torques), from ``time_s`` on.
        """
        h = float(self.model.opt.timestep)
        if self._pool is None:  # one chunk: no closure, no dispatch
            self._advance_chunk(0, command_V, n_sub, theta_out, omega_out, time_s, hook, h)
            return
        self._each(lambda i: self._advance_chunk(i, command_V, n_sub, theta_out, omega_out, time_s, hook, h))

    def _advance_chunk(
        self,
        i: int,
        command_V: F64,
        n_sub: int,
        theta_out: F64,
        omega_out: F64,
        time_s: float,
        hook: StepHook | None,
        h: float,
    ) -> None:
        m, d, sl, drv = self.models[i], self.datas[i], self.slices[i], self.drives[i]
        part = command_V[sl]
        d.ctrl[drv.actuator] = part
        qpos, qvel = d.qpos, d.qvel
        if sl.stop - sl.start == 1 and hook is None:  # one drill: scalar reads, a tenth of the cost
            q, v, col = drv.qpos.start, drv.dof.start, sl.start
            for j in range(n_sub):
                mujoco.mj_step(m, d)
                theta_out[j, col] = qpos[q]
                omega_out[j, col] = qvel[v]
            return
        for j in range(n_sub):
            if hook is not None:
                hook.before_step(m, d, sl, drv, time_s + j * h, part)
            mujoco.mj_step(m, d)
            theta_out[j, sl] = qpos[drv.qpos]
            omega_out[j, sl] = qvel[drv.dof]

    def step_bare(self, n_steps: int) -> None:
        """Physics only (the throughput limit): n_steps mj_step on every chunk, in parallel."""

        def work(i: int) -> None:
            m, d = self.models[i], self.datas[i]
            for _ in range(n_steps):
                mujoco.mj_step(m, d)

        self._each(work)

    def _each(self, work: Any) -> None:
        if self._pool is None:
            work(0)
        else:
            list(self._pool.map(work, range(len(self.models))))

    def warnings(self) -> dict[str, int]:
        """MuJoCo warnings raised since the last reset, by name, summed over drills."""
        out: dict[str, int] = {}
        for d in self.datas:
            for i, w in enumerate(d.warning):
                if w.number:
                    key = mujoco.mjtWarning(i).name
                    out[key] = out.get(key, 0) + int(w.number)
        return out


def _scale_drills(m: mujoco.MjModel, drv: _Drive, scale: F64) -> None:
    """Scale each drill's bodies' inertia and mass and its dofs' armature by its factor
    (``scale``, one per drill of ``drv``); a drill is the tree its joint's root holds."""
    roots = np.atleast_1d(m.body_rootid[m.jnt_bodyid[m.dof_jntid[drv.dof]]])
    if len(np.unique(roots)) < len(roots):  # drills sharing a tree: scaled one after another
        for j, r in enumerate(roots):
            bodies = np.nonzero(m.body_rootid == r)[0]
            m.body_inertia[bodies] *= scale[j]
            m.body_mass[bodies] *= scale[j]
            dofs = np.nonzero(m.body_rootid[m.dof_bodyid] == r)[0]
            m.dof_armature[dofs] *= scale[j]
        return
    drill = np.full(m.nbody, -1)
    drill[roots] = np.arange(len(roots))
    of_body = drill[m.body_rootid]
    bodies = np.nonzero(of_body >= 0)[0]
    m.body_inertia[bodies] *= scale[of_body[bodies], None]
    m.body_mass[bodies] *= scale[of_body[bodies]]
    of_dof = drill[m.body_rootid[m.dof_bodyid]]
    dofs = np.nonzero(of_dof >= 0)[0]
    m.dof_armature[dofs] *= scale[of_dof[dofs]]


def MujocoPlant(  # noqa: N802 - the one-drill plant, by its historical name
    model_path: str | Path | mujoco.MjSpec | None = None, overrides: Mapping[str, Any] | None = None
) -> Plant:
    """One drill: ``Plant(1, model_path, overrides)``."""
    return Plant(1, model_path, overrides)

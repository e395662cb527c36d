"""Parameter sweeps: a grid or random design of runs, batched, resumable, on Dask.

The sweep file (TOML)::

    [sweep]
    design = "random"          # or "grid"
    runs = 10000               # random design: number of runs
    seed = 0
    duration_s = 0.2
    judge_cycles = 20          # outcome over the last cycles
    batch_size = 500           # drills per task (one batched MuJoCo model)

    [fixed]                    # parameters every run shares (defaults: the Ros-Drill case)
    amplitude_deg = 0.2
    frequency_hz = 500.0
    controller = "pid"

    [vary]                     # random: {uniform = [lo, hi]}, {loguniform = [lo, hi]}, {choice = [...]}
    offset_over_resolution = {uniform = [0.0, 1.0]}
    # grid: a list of values, or {linspace = [lo, hi, n]}; the design is the product

Parameters: ``offset_over_resolution`` (a / Delta, in (0, 1)), ``amplitude_deg``,
``frequency_hz``, ``counts_per_rev``, ``controller``, plant parameters
(``inertia_kg_m2``, ``viscous_Nm_s_per_rad``, ``coulomb_Nm``,
``torque_per_volt_Nm_per_V``, or ``*_factor`` times the nominal value), the physics step
``physics_step_s`` (in (0, 5e-5] s dividing the 5e-5 s control period: the asset at that
step, `rosdrill.sim.plant.physics_variant`; default the model's own, 2.5e-5 s; every row
of the results says the step it ran at) and controller parameters as ``param.NAME``
(e.g. ``param.kp_V_per_rad``).

Output in DIR: ``design.parquet`` (every run's parameters, with its ``run_id``),
``parts/part-NNNNN.parquet`` (one per finished task, written to a temporary name and
renamed), ``results.parquet`` (all rows, sorted by run_id) and ``sweep.json`` (the
sweep file's hash and settings). Restarted on the same DIR with the same sweep file,
it runs only the tasks without a part: nothing already written is redone or lost.
Runs that share reference, encoder resolution and controller are batched together
(one `rosdrill.sim.plant.Plant` of N drills); a vectorised law (the PID) drives them
with per-drill parameter arrays, any other runs one instance per drill.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import re
import tomllib
from collections.abc import Callable
from concurrent.futures import as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rosdrill.case import CONTROL_RATE_HZ
from rosdrill.io import termination
from rosdrill.io.errors import InputError
from rosdrill.scale.workers import process_pool

__all__ = ["SweepSpec", "load_sweep", "run_sweep", "run_task"]

PLANT_KEYS = ("inertia_kg_m2", "viscous_Nm_s_per_rad", "coulomb_Nm", "torque_per_volt_Nm_per_V")
RUN_KEYS = {"offset_over_resolution", "amplitude_deg", "frequency_hz", "counts_per_rev", "controller"}
RUN_KEYS |= set(PLANT_KEYS) | {f"{k}_factor" for k in PLANT_KEYS} | {"physics_step_s"}
GROUP_KEYS = ("amplitude_deg", "frequency_hz", "counts_per_rev", "controller", "physics_step_s")
DEFAULTS: dict[str, Any] = {
    "amplitude_deg": 0.2,
    "frequency_hz": 500.0,
    "counts_per_rev": 4000,
    "controller": "pid",
}


@dataclass
class SweepSpec:
    design: str
    runs: int
    seed: int
    duration_s: float
    judge_cycles: int
    batch_size: int
    fixed: dict[str, Any]
    vary: dict[str, Any]
    source_hash: str

    def settings(self) -> dict[str, Any]:
        return {
            "design": self.design,
            "runs": self.runs,
            "seed": self.seed,
            "duration_s": self.duration_s,
            "judge_cycles": self.judge_cycles,
            "batch_size": self.batch_size,
            "fixed": self.fixed,
            "vary": self.vary,
            "source_hash": self.source_hash,
        }


def _check_key(section: str, key: str) -> None:
    if key in RUN_KEYS or key.startswith("param."):
        return
    raise InputError(f"{section}.{key}", f"a run parameter: {', '.join(sorted(RUN_KEYS))} or param.NAME")


def load_sweep(path: str | Path) -> SweepSpec:
    path = Path(path)
    try:
        text = path.read_bytes()
        raw = tomllib.loads(text.decode("utf-8"))
    except OSError as exc:
        raise InputError("SWEEP.toml", f"a readable file ({exc.strerror})", str(path)) from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError("SWEEP.toml", f"valid TOML ({exc})", str(path)) from None
    for section in raw:
        if section not in ("sweep", "fixed", "vary"):
            raise InputError(section, "one of the sections [sweep], [fixed], [vary]")
    sw = raw.get("sweep", {})
    allowed = {"design", "runs", "seed", "duration_s", "judge_cycles", "batch_size"}
    for key in sw:
        if key not in allowed:
            raise InputError(f"sweep.{key}", f"one of {', '.join(sorted(allowed))}")
    design = sw.get("design", "grid")
    if design not in ("grid", "random"):
        raise InputError("sweep.design", '"grid" or "random"', design)
    ints = {
        "runs": sw.get("runs", 0),
        "seed": sw.get("seed", 0),
        "judge_cycles": sw.get("judge_cycles", 20),
        "batch_size": sw.get("batch_size", 500),
    }
    for key, value in ints.items():
        if (
            isinstance(value, bool)
            or not isinstance(value, int)
            or value < (0 if key in ("seed", "runs") else 1)
        ):
            raise InputError(
                f"sweep.{key}",
                "a non-negative integer" if key in ("seed", "runs") else "an integer >= 1",
                value,
            )
    if design == "random" and ints["runs"] < 1:
        raise InputError("sweep.runs", "an integer >= 1 for a random design", ints["runs"])
    duration = sw.get("duration_s", 0.2)
    if not _is_number(duration) or not duration > 0:
        raise InputError("sweep.duration_s", "a finite number > 0", duration)
    fixed = dict(raw.get("fixed", {}))
    vary = dict(raw.get("vary", {}))
    for key in fixed:
        _check_key("fixed", key)
    for key, spec in vary.items():
        _check_key("vary", key)
        if design == "grid":
            if not (isinstance(spec, list) and spec) and not (
                isinstance(spec, dict) and set(spec) == {"linspace"}
            ):
                raise InputError(
                    f"vary.{key}", "a non-empty list of values or {linspace = [lo, hi, n]} for a grid"
                )
        elif not (
            isinstance(spec, dict)
            and len(spec) == 1
            and next(iter(spec)) in ("uniform", "loguniform", "choice")
        ):
            raise InputError(
                f"vary.{key}", "{uniform = [lo, hi]}, {loguniform = [lo, hi]} or {choice = [...]}"
            )
        _check_vary(design, key, spec)
    return SweepSpec(
        design,
        ints["runs"],
        ints["seed"],
        float(duration),
        ints["judge_cycles"],
        ints["batch_size"],
        fixed,
        vary,
        hashlib.sha256(text).hexdigest(),
    )


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _check_vary(design: str, key: str, spec: Any) -> None:
    """The form of one [vary] entry: the numbers it needs, in a usable order."""
    field = f"vary.{key}"
    if isinstance(spec, dict) and set(spec) == {"linspace"}:
        arg = spec["linspace"]
        ok = isinstance(arg, list) and len(arg) == 3 and all(_is_number(x) for x in arg[:2])
        if not ok or isinstance(arg[2], bool) or not isinstance(arg[2], int) or arg[2] < 1:
            raise InputError(field, "{linspace = [lo, hi, n]} with finite lo, hi and an integer n >= 1", arg)
        return
    if design == "grid":
        return
    kind, arg = next(iter(spec.items()))
    if kind == "choice":
        if not isinstance(arg, list) or not arg:
            raise InputError(field, "{choice = [...]} with at least one value", arg)
        return
    ok = isinstance(arg, list) and len(arg) == 2 and all(_is_number(x) for x in arg) and arg[0] < arg[1]
    if not ok or (kind == "loguniform" and not arg[0] > 0):
        low = "0 < lo < hi" if kind == "loguniform" else "lo < hi"
        raise InputError(field, f"{{{kind} = [lo, hi]}} with finite numbers, {low}", arg)


def _values(key: str, spec: Any) -> list[Any]:
    if isinstance(spec, dict):
        lo, hi, num = spec["linspace"]
        return list(np.linspace(float(lo), float(hi), int(num)))
    return list(spec)


_RUN_CHECKS: dict[str, tuple[str, Any]] = {
    "amplitude_deg": ("a finite number >= 0", lambda v: _is_number(v) and v >= 0),
    "frequency_hz": ("a finite number > 0", lambda v: _is_number(v) and v > 0),
    "counts_per_rev": (
        "a positive integer",
        lambda v: isinstance(v, int) and not isinstance(v, bool) and v > 0,
    ),
    "offset_over_resolution": ("a number in (0, 1)", lambda v: _is_number(v) and 0 < v < 1),
    "controller": ("a controller name (a string)", lambda v: isinstance(v, str)),
    **{f"{k}_factor": ("a finite number > 0", lambda v: _is_number(v) and v > 0) for k in PLANT_KEYS},
    "physics_step_s": (
        f"a number of seconds in (0, 5e-05] that divides the control period {1 / CONTROL_RATE_HZ:g} s a "
        "whole number of times",
        lambda v: _is_number(v) and _is_physics_step(v),
    ),
}


def _is_physics_step(step: float) -> bool:
    from rosdrill.config import check_physics_step

    try:
        check_physics_step(step, CONTROL_RATE_HZ)
    except InputError:
        return False
    return True


def validate_rows(spec: SweepSpec, rows: list[dict[str, Any]]) -> None:
    """Every run's parameters checked before anything runs or is written.

    A value is named by where it came from (``fixed.KEY`` or ``vary.KEY``); plant
    values go through the plant's own validator, controller names and parameters
    through the controller registry (one controller built per distinct parameter set).
    """
    from rosdrill.sim.control import make_controller
    from rosdrill.sim.plant import check_plant_parameters

    def where(key: str) -> str:
        return f"vary.{key}" if key in spec.vary else f"fixed.{key}" if key in spec.fixed else key

    seen: set[str] = set()
    for row in rows:
        for key, (allowed, ok) in _RUN_CHECKS.items():
            if key in row and not ok(row[key]):
                raise InputError(where(key), allowed, row[key])
        plant = {k: row[k] for k in PLANT_KEYS if k in row}
        for key, value in plant.items():  # one number per run; the plant checks the range
            if not _is_number(value):
                raise InputError(where(key), "a finite number", value)
        try:
            check_plant_parameters(plant)
        except InputError as exc:
            key = exc.field.split(".", 1)[1]
            raise InputError(where(key), exc.allowed, exc.got) from None
        params = {k[6:]: v for k, v in row.items() if k.startswith("param.")}
        signature = repr((row["controller"], sorted(params.items())))
        if signature not in seen:
            seen.add(signature)
            try:
                make_controller(str(row["controller"]), **params)
            except InputError as exc:
                key = exc.field.removeprefix("controller.params.")
                raise InputError(
                    where(f"param.{key}") if key != exc.field else where("controller"), exc.allowed, exc.got
                ) from None


def expand_design(spec: SweepSpec) -> list[dict[str, Any]]:
    """Every run's parameters, in run_id order."""
    base = {**DEFAULTS, **spec.fixed}
    rows: list[dict[str, Any]] = []
    if spec.design == "grid":
        keys = list(spec.vary)
        grids = [_values(k, spec.vary[k]) for k in keys]
        for combo in itertools.product(*grids) if keys else [()]:
            rows.append({**base, **dict(zip(keys, combo, strict=True))})
    else:
        rng = np.random.default_rng(spec.seed)
        draws: dict[str, list[Any]] = {}
        for key, sp in spec.vary.items():
            kind, arg = next(iter(sp.items()))
            if kind == "uniform":
                draws[key] = list(rng.uniform(float(arg[0]), float(arg[1]), spec.runs))
            elif kind == "loguniform":
                draws[key] = list(np.exp(rng.uniform(math.log(arg[0]), math.log(arg[1]), spec.runs)))
            else:
                draws[key] = [arg[i] for i in rng.integers(0, len(arg), spec.runs)]
        for i in range(spec.runs):
            rows.append({**base, **{k: v[i] for k, v in draws.items()}})
    for i, row in enumerate(rows):
        row["run_id"] = i
        if "offset_over_resolution" not in row:
            # Offsets drawn per run from its own seeded generator when not a swept parameter.
            row["offset_over_resolution"] = float(np.random.default_rng([spec.seed, i]).uniform(0.0, 1.0))
    validate_rows(spec, rows)
    return rows


def make_tasks(rows: list[dict[str, Any]], batch_size: int) -> list[list[dict[str, Any]]]:
    """Group runs that can share one batched loop, then cut groups into tasks."""
    groups: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for row in rows:
        groups.setdefault(tuple(row.get(k) for k in GROUP_KEYS), []).append(row)
    tasks = []
    for key in sorted(groups, key=lambda k: tuple(str(x) for x in k)):
        g = groups[key]
        tasks += [g[i : i + batch_size] for i in range(0, len(g), batch_size)]
    return tasks


def _plant_overrides(rows: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    """Per-run plant parameters: the value given, else the nominal one times its factor."""
    from rosdrill.sim.plant import Plant

    nominal = Plant().parameters
    overrides: dict[str, np.ndarray] = {}
    for key in PLANT_KEYS:
        vals = np.full(len(rows), getattr(nominal, key))
        for i, r in enumerate(rows):
            if key in r:
                vals[i] = float(r[key])
            elif f"{key}_factor" in r:
                vals[i] = vals[i] * float(r[f"{key}_factor"])
        overrides[key] = vals
    return overrides


def run_task(
    rows: list[dict[str, Any]], duration_s: float, judge_cycles: int, threads: int = 1, seed: int = 0
) -> list[dict[str, Any]]:
    """Simulate one task (runs sharing reference, controller and physics step) and judge
    each run."""
    from rosdrill.analysis.outcome import judge
    from rosdrill.sim.control import make_batch_controller
    from rosdrill.sim.encoder import Encoder
    from rosdrill.sim.loop import run_closed_loop
    from rosdrill.sim.plant import Plant, physics_variant
    from rosdrill.sim.reference import SinusoidReference

    first = rows[0]
    n = len(rows)
    cpr = int(first["counts_per_rev"])
    delta = 2 * math.pi / cpr
    overrides = _plant_overrides(rows)
    step = first.get("physics_step_s")
    plant = Plant(
        n, None if step is None else physics_variant(float(step)), overrides=overrides, threads=threads
    )
    timestep_s = float(plant.model.opt.timestep)
    offsets = np.array([float(r["offset_over_resolution"]) * delta for r in rows])
    per_drill = [{k[6:]: v for k, v in r.items() if k.startswith("param.")} for r in rows]
    controller = make_batch_controller(str(first["controller"]), n, per_drill)
    amp = math.radians(float(first["amplitude_deg"]))
    freq = float(first["frequency_hz"])
    res = run_closed_loop(
        plant,
        Encoder(cpr, offsets if n > 1 else float(offsets[0])),
        controller,
        SinusoidReference(amp, freq),
        control_rate_hz=CONTROL_RATE_HZ,
        duration_s=duration_s,
    )
    plant.close()
    versions = res.metadata["versions"]
    provenance = {
        "sweep_seed": seed,
        "model_file": res.metadata["model_file"],
        "physics_step_s": timestep_s,
        "mujoco_version": versions["mujoco"],
        "rosdrill_version": versions["rosdrill"],
        "numpy_version": versions["numpy"],
    }
    out = []
    for i, (r, rec) in enumerate(zip(rows, res.drills(), strict=True)):
        outcome = judge(rec, freq, judge_cycles, tail_only=True)
        row = {k: v for k, v in r.items()}
        row.update(
            {
                "offset_angle_rad": float(offsets[i]),
                **{f"{k}_used": float(overrides[k][i]) for k in PLANT_KEYS},
                "a12_true_rad": outcome.a12_rad,
                "stroke_error": outcome.stroke_error(2 * amp),
                "bias_true_rad": outcome.bias_rad,
                "bias_error_rad": outcome.bias_error_rad,
                "a12_reconstructed_rad": outcome.a12_reconstructed_rad,
                "counts_max": outcome.counts_max,
                "counts_min": outcome.counts_min,
                "a_enc_counts": outcome.a_enc_counts,
                "symmetric_fraction": outcome.symmetric_fraction,
                "command_peak_V": outcome.command_peak_V,
                **provenance,
            }
        )
        out.append(row)
    return out


def _task_entry(args: tuple[list[dict[str, Any]], float, int, int, int]) -> list[dict[str, Any]]:
    return run_task(*args)


def _write_parquet(rows: Any, path: Path) -> None:
    """Rows (list of dicts or a DataFrame) to Parquet, via a temporary name and a rename."""
    import pandas as pd

    frame = rows if isinstance(rows, pd.DataFrame) else pd.DataFrame(rows)
    tmp = path.with_name(f".{path.name}.partial")
    try:
        frame.to_parquet(tmp, index=False)
        termination.check()  # stopped while writing: nothing is committed
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _connect(scheduler: str) -> Any:
    """A client of the running Dask scheduler at ``scheduler`` (tcp://HOST:PORT)."""
    if not re.fullmatch(r"(tcp|tls|inproc|ucx)://[^\s/]+(:\d+)?", scheduler):
        raise InputError("--scheduler", "the address of a running Dask scheduler, tcp://HOST:PORT", scheduler)
    from distributed import Client

    try:
        return Client(scheduler, timeout="10s")
    except (OSError, ValueError, TimeoutError) as exc:
        raise InputError(
            "--scheduler", f"the address of a running Dask scheduler ({exc})", scheduler
        ) from None


def run_sweep(
    spec: SweepSpec,
    out_dir: Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    on_task_done: Callable[[int], None] | None = None,
) -> dict[str, Any]:
    """Run the missing tasks of the sweep into out_dir; return a summary."""
    import pandas as pd

    manifest = out_dir / "sweep.json"
    if manifest.exists():
        old = json.loads(manifest.read_text())
        if old.get("source_hash") != spec.source_hash:
            raise InputError(
                "--out",
                "an empty directory or one holding this same sweep (its sweep.json differs)",
                str(out_dir),
            )
    rows = expand_design(spec)  # every run checked before anything is written
    tasks = make_tasks(rows, spec.batch_size)
    client = _connect(scheduler) if scheduler else None
    out_dir.mkdir(parents=True, exist_ok=True)
    parts = out_dir / "parts"
    parts.mkdir(exist_ok=True)
    for stale in [*out_dir.glob(".*.partial"), *parts.glob(".*.partial")]:
        stale.unlink(missing_ok=True)  # a write cut short by a kill; redone below
    from rosdrill.io.record import write_files_atomically

    write_files_atomically(
        {
            manifest: json.dumps(
                {**spec.settings(), "tasks": len(tasks), "runs_total": len(rows)}, indent=2, default=str
            )
            + "\n"
        }
    )
    design_path = out_dir / "design.parquet"
    if not design_path.exists():
        _write_parquet(rows, design_path)
    todo = [i for i in range(len(tasks)) if not (parts / f"part-{i:05d}.parquet").exists()]
    bar: Any = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(
            total=len(rows),
            initial=sum(len(tasks[i]) for i in range(len(tasks)) if i not in set(todo)),
            unit="run",
            desc="sweep",
            dynamic_ncols=True,
        )

    def done(i: int, result: list[dict[str, Any]]) -> None:
        _write_parquet(result, parts / f"part-{i:05d}.parquet")
        if bar is not None:
            bar.update(len(result))
        if on_task_done is not None:
            on_task_done(i)

    args = [(tasks[i], spec.duration_s, spec.judge_cycles, 1, spec.seed) for i in todo]
    if client is not None:
        try:
            futures = {client.submit(_task_entry, a, pure=False): i for i, a in zip(todo, args, strict=True)}
            from distributed import as_completed as dask_completed

            for fut in dask_completed(futures):
                done(futures[fut], fut.result())
        finally:
            client.close()
    elif todo:
        nproc = workers or os.cpu_count() or 1
        if nproc == 1 or len(todo) == 1:
            for i, a in zip(todo, args, strict=True):
                done(i, _task_entry(a))
        else:
            with process_pool(min(nproc, len(todo))) as pool:
                futs = {pool.submit(_task_entry, a): i for i, a in zip(todo, args, strict=True)}
                for f in as_completed(futs):
                    done(futs[f], f.result())
    if bar is not None:
        bar.close()
    frames = [pd.read_parquet(parts / f"part-{i:05d}.parquet") for i in range(len(tasks))]
    table = pd.concat(frames, ignore_index=True).sort_values("run_id").reset_index(drop=True)
    _write_parquet(table, out_dir / "results.parquet")
    return {
        "runs": len(table),
        "tasks": len(tasks),
        "tasks_run_now": len(todo),
        "results": str(out_dir / "results.parquet"),
    }

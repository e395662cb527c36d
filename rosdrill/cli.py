"""The ``rosdrill`` command line.

Bad input gets one line on stderr naming the field and what is allowed, exit status 2,
no traceback, and nothing written.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

from rosdrill.io import termination
from rosdrill.io.errors import InputError

__all__ = ["main"]


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit 2
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("rosdrill")
    except PackageNotFoundError:  # running from a checkout that was not installed
        return "unknown (not installed)"


def _fail(exc: InputError) -> int:
    print(f"rosdrill: error: {exc}", file=sys.stderr)
    return 2


def _check_out_dir_creatable(out: Path) -> None:
    """An output directory that exists and is writable, or can be made (checked, not made)."""
    if out.exists():
        if not out.is_dir() or not os.access(out, os.W_OK):
            raise InputError("--out", "a writable directory", str(out))
        return
    parent = out.resolve().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK):
        raise InputError("--out", "a directory that can be created (its parent is not writable)", str(out))


def _check_out_dir(out: Path) -> list[Path]:
    """Make the output directory (and its parents); return the ones this call created."""
    missing = [p for p in [out, *out.parents] if not p.exists()]
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError("--out", f"a directory that can be created ({exc.strerror})", str(out)) from None
    if not out.is_dir() or not os.access(out, os.W_OK):
        raise InputError("--out", "a writable directory", str(out))
    return missing


def _remove_empty(created: list[Path]) -> None:
    """Undo `_check_out_dir` after a failure: remove the directories it made, if still empty."""
    for d in created:  # deepest first
        try:
            d.rmdir()
        except OSError:
            return


def _check_out_file(path: str | None, flag: str) -> None:
    """An output file's path, checked before any work: not a directory, in a directory
    that exists and is writable (nothing is created on the way)."""
    if path is None:
        return
    p = Path(path)
    if p.is_dir():
        raise InputError(flag, "a file path, not a directory", path)
    parent = p.resolve().parent
    if not parent.is_dir():
        raise InputError(flag, "a path in an existing directory", path)
    if not os.access(parent, os.W_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise InputError(flag, "a path in a writable directory", path)
    from rosdrill.io.record import temporary_sibling

    try:  # the probe a permission bit cannot answer (/proc, a read-only mount, a full disk)
        fd, probe = temporary_sibling(p)
        os.close(fd)
        probe.unlink()
    except OSError as exc:
        raise InputError(flag, f"a path in a writable directory ({exc.strerror})", path) from None


def _write_json(path: str, data: Any, indent: str = "", flag: str = "--json") -> None:
    """Write JSON output atomically and say so."""
    from rosdrill.io.record import write_files_atomically

    write_files_atomically({Path(path): json.dumps(data, indent=2) + "\n"}, field=flag)
    print(f"{indent}wrote {path}")


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--seed must be an integer >= 0 (got {text!r})") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"--seed must be an integer >= 0 (got {text!r})")
    return value


def _sensor(text: str) -> tuple[str, float]:
    """'truth' | 'none' | 'bench:NOISE_RAD' -> (kind, noise)."""
    if text in ("truth", "none"):
        return text, 0.0
    if text.startswith("bench:"):
        try:
            noise = float(text[6:])
        except ValueError:
            noise = -1.0
        if noise >= 0 and noise == noise and noise != float("inf"):
            return "bench", noise
    raise argparse.ArgumentTypeError(
        f"--sensor must be truth, none or bench:NOISE_RAD with NOISE_RAD a number >= 0 (got {text!r})"
    )


def _apply_sensor(record: Any, sensor: tuple[str, float], seed: int) -> None:
    """What the run file holds of the angle: the simulation's truth, a bench sensor's
    reading (the truth plus white noise, seeded by the run's seed), or nothing (the
    encoder only, as on a Ros-Drill)."""
    kind, noise = sensor
    if kind == "truth":
        return
    if kind == "bench":
        import numpy as np

        rng = np.random.default_rng([seed, 7])  # the noise stream: the run's seed, stream 7
        record.angle_ref_rad = record.angle_true_rad + (
            rng.normal(0.0, noise, len(record.time_s)) if noise else 0.0
        )
        record.metadata["bench_sensor_noise_rad"] = noise
    record.angle_true_rad = None


def cmd_simulate(args: argparse.Namespace) -> int:
    from rosdrill.config import ExperimentConfig, load_config
    from rosdrill.experiment import Experiment
    from rosdrill.io.rerun_log import RerunSink, ViewWindow, parse_mode, run_info, viewer_command

    start0 = time.perf_counter()
    config = load_config(args.config) if args.config else ExperimentConfig()
    if args.physics_step_s is not None:  # over the configuration's [plant] physics_step_s
        from rosdrill.config import check_physics_step

        config.physics_step_s = check_physics_step(
            args.physics_step_s, config.control_rate_hz, "--physics-step-s"
        )
    out = Path(args.out)
    if args.name in ("", ".", "..") or "/" in args.name:
        raise InputError("--name", "a plain file name without '/'", args.name)
    rerun_mode = args.rerun if args.rerun is not None else f"save:{out / (args.name + '.rrd')}"
    if rerun_mode != "none":
        kind, target = parse_mode(rerun_mode)
        if kind == "save" and args.rerun is not None:
            _check_out_file(target, "--rerun")
    _check_out_file(args.summary_json, "--summary-json")
    experiment = Experiment(config, seed=args.seed)
    created = _check_out_dir(out)
    sink = None
    from rosdrill.sim.edges import warm_up

    warm_up()  # numba's one-time start, reported as start-up, not as the run's wall time
    wall0 = time.perf_counter()
    try:
        if rerun_mode != "none":
            sink = RerunSink(
                rerun_mode,
                fallback_path=out / (args.name + ".rrd"),
                resolution_rad=experiment.encoder.resolution_rad,
                offset_angle_rad=float(experiment.encoder.offset_angle_rad),
                window=ViewWindow(config.duration_s, config.frequency_hz),
                notify=lambda msg: print(msg, file=sys.stderr),
            )
            sink.log_run_info(run_info(config, experiment.encoder, experiment.seed))
        wall0 = time.perf_counter()  # the recording's start (importing rerun) is start-up too
        record = experiment.run(sink=sink)
    except BaseException:
        if sink is not None:
            sink.abort()
        _remove_empty(created)
        raise
    wall = time.perf_counter() - wall0
    startup = wall0 - start0
    try:
        sine = config.reference_kind == "sine"  # the per-cycle judge is the operating sine's
        if sine:
            described = experiment.describe(record)  # once, for the judge and the recording
            summary = experiment.summary(record, described)  # judged before anything is written
            if sink is not None:
                sink.log_cycles(described.cycles, desired_a12_rad=2 * math.radians(config.amplitude_deg))
        else:
            summary = experiment.basic_summary(record)
        summary["wall_time_s"] = wall
        summary["startup_s"] = startup
        summary["simulated_s"] = float(record.time_s[-1] + record.sample_period_s)
        _apply_sensor(record, args.sensor, experiment.seed)
        from rosdrill.io.record import quantise_edges

        quantise_edges(record, args.edge_resolution_s)
        extra = {}
        if args.summary_json:  # written with the run files, all or nothing
            extra[Path(args.summary_json)] = (json.dumps(summary, indent=2) + "\n", "--summary-json")
        paths = record.save(out / args.name, extra=extra)
    except BaseException:
        if sink is not None:
            sink.abort()
        _remove_empty(created)
        raise
    if sink is not None:
        sink.close()
    print(
        f"rosdrill simulate: {summary['simulated_s']:.3f} s simulated in {wall:.2f} s wall "
        f"(controller {config.controller}, seed {experiment.seed}; start-up {startup:.2f} s: "
        "configuration, model, compiled edge solver, recording)"
    )
    print(
        f"  offset angle a   = {summary['offset_angle_deg']:.5f} deg "
        f"({summary['offset_angle_over_resolution']:.3f} resolution)"
    )
    if not sine:
        lo, hi = summary["counts_range"]
        print(
            f"  reference        = {config.reference_kind} (no per-cycle judge: it is the operating sine's)"
        )
        print(
            f"  reading          = {lo:+d} .. {hi:+d} counts; command peak {summary['command_peak_V']:.2f} V"
        )
    else:
        print(
            f"  A_enc            = {summary['a_enc_counts']} counts "
            f"(reading {summary['counts_range'][0]:+d} .. {summary['counts_range'][1]:+d}), last "
            f"{summary['cycles']} cycles, "
            f"symmetric in {100 * summary['symmetric_fraction']:.0f} %"
        )
        print(
            f"  stroke A12       = {summary['a12_deg']:.4f} deg, mean per cycle (desired "
            f"{summary['desired_a12_deg']:.4f})"
        )
        lo, hi = summary["bias_range_deg"]
        print(
            f"  bias A12-b       = {summary['bias_deg']:+.4f} deg, mean per cycle, "
            f"range {lo:+.4f} .. {hi:+.4f} "
            f"(ideal (Δ-2a)/2 = {summary['ideal_bias_deg']:+.4f})"
        )
        print(f"  command peak     = {summary['command_peak_V']:.2f} V")
        if summary["a_enc_counts"] == 0:
            print(
                "rosdrill simulate: warning: the encoder reading never changed in the judged cycles "
                "(A_enc 0): the stroke is below one resolution step, so the run says nothing about it",
                file=sys.stderr,
            )
    warnings = record.metadata.get("mujoco_warnings") or {}
    if warnings:
        print(f"  MuJoCo warnings: {warnings}")
    print("  wrote " + ", ".join(str(p) for p in paths))
    if sink is not None and sink.kind == "save" and sink.path is not None:
        print(f"  recording {sink.path} (open with: {viewer_command(sink.path)})")
    if sink is not None and sink.kind == "serve":
        print("  serving the recording; press Ctrl-C to stop", flush=True)
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
    return 0


def _fmt(value: Any, unit: str) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if unit == "deg":
        return f"{float(value) * 180.0 / 3.141592653589793:+.5f}"
    if unit == "us":
        return f"{float(value) * 1e6:.2f}"
    if unit == "frac":
        return f"{float(value):.2f}"
    return f"{value:g}" if isinstance(value, float) else str(value)


def cmd_descriptors(args: argparse.Namespace) -> int:
    from rosdrill.analysis.descriptors import PER_CYCLE_KEYS, describe
    from rosdrill.io.record import load_run
    from rosdrill.sim.encoder import check_record

    _check_out_file(args.json, "--json")
    record = check_record(load_run(args.run), f"{Path(args.run).stem}.json")
    result = describe(record, args.frequency_hz)
    data = result.as_dict()
    data["run"] = str(args.run)
    columns = [
        ("cycle", "index", ""),
        ("A_enc", "a_enc_counts", ""),
        ("sym", "symmetric", ""),
        ("w1 us", "w1_s", "us"),
        ("w2 us", "w2_s", "us"),
        ("A12 rec deg", "a12_reconstructed_rad", "deg"),
        ("E_b rec deg", "bias_error_rad", "deg"),
        ("A12 true deg", "a12_true_rad", "deg"),
        ("bias true deg", "bias_true_rad", "deg"),
    ]
    print(
        f"{args.run}: {len(result.cycles)} cycles at {result.frequency_hz:.4f} Hz "
        f"({result.frequency_source}), "
        f"dwell times from {result.dwell_source}, settled from cycle {result.settled_from_cycle}"
    )
    print("  ".join(f"{name:>13}" for name, _, _ in columns))
    rows = data["cycles"]
    shown = rows if len(rows) <= 12 else rows[:5] + [None] + rows[-6:]
    for row in shown:
        if row is None:
            print("  ".join(f"{'...':>13}" for _ in columns))
            continue
        print("  ".join(f"{_fmt(row.get(key), unit):>13}" for _, key, unit in columns))
    mean = data["mean"]
    print("mean (settled):")
    units = {"w1_s": "us", "w2_s": "us", "symmetric": "frac"}
    for key in PER_CYCLE_KEYS:
        unit = units.get(key, "deg" if key.endswith("_rad") else "")
        label = key.replace("_rad", "_deg").replace("_s", "_us") if unit in ("deg", "us") else key
        if key == "symmetric":
            label = "symmetric (fraction)"
        print(f"  {label:<26} {_fmt(mean.get(key), unit)}")
    if args.json:
        _write_json(args.json, data)
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    from rosdrill.analysis.claims import paper_table, reproduce_all

    out = Path(args.out)
    _check_out_dir(out)
    t0 = time.perf_counter()
    results = reproduce_all(out, quick=args.quick)
    wall = time.perf_counter() - t0
    rows = paper_table(results)
    w0 = max(len(r[0]) for r in rows)
    w1 = max(len(r[1]) for r in rows)
    print(f"{'claim':<{w0}}  {'paper':<{w1}}  reproduced")
    for label, paper, ours in rows:
        print(f"{label:<{w0}}  {paper:<{w1}}  {ours}")
    print(
        f"wrote {out / 'reproduce.json'} and the figures in {out} ({wall:.1f} "
        f"s{', quick' if args.quick else ''})"
    )
    return 0


def _positive_int(name: str) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer >= 1 (got {text!r})") from None
        if value < 1:
            raise argparse.ArgumentTypeError(f"{name} must be an integer >= 1 (got {text!r})")
        return value

    return parse


def cmd_montecarlo(args: argparse.Namespace) -> int:
    from rosdrill.scale.montecarlo import MonteCarloSettings, run_montecarlo

    params: dict[str, Any] = {}
    for item in args.param or []:
        if "=" not in item:
            raise InputError("--param", "NAME=VALUE", item)
        key, text = item.split("=", 1)
        try:
            params[key] = json.loads(text)
        except json.JSONDecodeError:
            params[key] = text
    step = None
    if args.physics_step_s is not None:
        from rosdrill.case import CONTROL_RATE_HZ
        from rosdrill.config import check_physics_step

        step = check_physics_step(args.physics_step_s, CONTROL_RATE_HZ, "--physics-step-s")
    settings = MonteCarloSettings(
        args.controller, tuple(sorted(params.items())), duration_s=args.duration_s, physics_step_s=step
    )
    _check_out_file(args.json, "--json")

    def progress(done: int, total: int) -> None:
        if done == total or done % max(1, total // 20) == 0:
            print(f"\r  {done}/{total} trials", end="" if done < total else "\n", file=sys.stderr, flush=True)

    result = run_montecarlo(settings, args.trials, args.seed, workers=args.workers, progress=progress)
    delta_deg = 360.0 / settings.counts_per_rev
    print(
        f"rosdrill montecarlo: controller {args.controller}, {result['trials']} trials, seed {args.seed}, "
        f"offset a ~ U(0, Δ), plant ±{100 * settings.spread:.0f} %, {settings.duration_s} s each, "
        f"physics step {result['physics_step_s']:g} s"
    )
    print(
        f"  stroke error |A12 - 2A_d|/(2A_d): p50 {100 * result['stroke_error_p50']:.2f} %, "
        f"p95 {100 * result['stroke_error_p95']:.2f} %, max {100 * result['stroke_error_max']:.2f} %"
    )
    print(
        f"  bias error |E_b| p95: {result['bias_p95_rad'] * 180 / 3.141592653589793:.4f} deg "
        f"({result['bias_p95_over_resolution']:.3f} Δ, Δ = {delta_deg:g} deg); "
        f"|A12-b| p95 {result['bias_abs_p95_rad'] * 180 / 3.141592653589793:.4f} deg"
    )
    print(
        f"  symmetric {2 * settings.n_steps}-step reading in all judged cycles: "
        f"{100 * result['symmetric_fraction']:.1f} % of runs"
    )
    print(
        f"  settling time (5-cycle mean within ±{100 * settings.settle_band:.0f} % of the final "
        f"stroke): median {1e3 * result['settling_time_s']:.1f} ms, "
        f"p95 {1e3 * result['settling_time_p95_s']:.1f} ms, unsettled "
        f"{100 * result['unsettled_fraction']:.1f} %"
    )
    print(f"  wall time {result['wall_time_s']:.1f} s on {result['workers']} processes")
    if args.json:
        _write_json(args.json, result, "  ")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from rosdrill.scale.throughput import run_bench

    _check_out_file(args.json, "--json")
    r = run_bench(n=args.n, threads=args.threads, quick=args.quick)
    print(
        f"rosdrill bench: simulated drill-seconds per wall second, timestep {r['timestep_s']:g} s, "
        f"N = {r['n']} batched on {r['threads']} threads, {r['machine']['cpu_count']} cores"
    )
    rows = [
        ("scalar closed loop (N = 1)", "scalar", "scalar_sim_s_per_s"),
        (f"batched closed loop (N = {r['n']})", "batched", "batched_sim_s_per_s"),
        ("physics limit (bare mj_step)", "physics_limit", "physics_limit_sim_s_per_s"),
        ("scipy solve_ivp closed loop", "scipy", "scipy_sim_s_per_s"),
    ]
    for label, name, key in rows:
        acc = r["accuracy"][name]
        check = (
            f"500 Hz check: amplitude {acc['amplitude_error']:+.2e}, phase {acc['phase_error_deg']:+.3f} deg"
        )
        if r[key] is None:
            print(f"  {label:<34} FAILS the accuracy check, not timed ({check})")
            continue
        lo, hi = r["spread"][name]
        print(f"  {label:<34} {r[key]:10.4g}  (range {lo:.4g}-{hi:.4g}; {check})")
    for label, key, target in [
        ("batched / scalar", "batched_over_scalar", ">= 10"),
        ("batched / limit ", "batched_over_limit", ">= 0.6"),
        ("batched / scipy ", "batched_over_scipy", ">= 100"),
    ]:
        value = "n/a (a loop failed its check)" if r[key] is None else f"{r[key]:9.2f}"
        print(f"  {label} = {value}   (target {target})")
    print(f"  median of {r['repeats']} runs each, interleaved")
    if args.json:
        _write_json(args.json, r, "  ")
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    from rosdrill.scale.sweep import load_sweep, run_sweep

    spec = load_sweep(args.sweep)
    out = Path(args.out)
    _check_out_dir_creatable(out)  # made by the sweep once every run has been checked
    t0 = time.perf_counter()
    summary = run_sweep(
        spec, out, scheduler=args.scheduler, workers=args.workers, progress=not args.no_progress
    )
    wall = time.perf_counter() - t0
    print(
        f"rosdrill sweep: {summary['runs']} runs in {summary['tasks']} tasks "
        f"({summary['tasks_run_now']} run now, the rest found done) in {wall:.1f} s"
        + (f" on {args.scheduler}" if args.scheduler else "")
    )
    print(f"  wrote {summary['results']}")
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    from rosdrill.identify.calibration import calibrate
    from rosdrill.identify.library import EFFECTS
    from rosdrill.identify.report import held_note, write_report

    nominal = None
    if args.nominal:
        nominal = [x.strip() for x in args.nominal.split(",") if x.strip()]
        for name in nominal:
            if name not in EFFECTS or EFFECTS[name].kind == "encoder":
                allowed = ", ".join(n for n, c in EFFECTS.items() if c.kind != "encoder")
                raise InputError("--nominal", f"a comma-separated list of: {allowed}", name)
    out = Path(args.report)
    if out.exists() and not out.is_dir():
        raise InputError("--report", "a directory", str(out))
    parent = out.resolve().parent
    if not parent.is_dir() or not os.access(parent, os.W_OK):
        raise InputError("--report", "a directory in a writable place", str(out))
    from rosdrill.identify.encoder_calibration import parse_fixed

    fixed = parse_fixed(args.fix)
    t0 = time.perf_counter()
    result = calibrate(
        args.run,
        validate=args.validate,
        nominal=nominal,
        simulate=not args.no_simulate,
        refine=not args.no_refine,
        fixed=fixed or None,
        physics_step_s=args.physics_step_s,
    )
    wall = time.perf_counter() - t0
    write_report(result, out)  # every file made first; out created only then
    report = result.public()
    print(
        f"rosdrill calibrate: {args.run}"
        + (f" (held out: {args.validate})" if args.validate else "")
        + f", {wall:.1f} s"
    )
    print(f"  metric: {report['metric']}")
    print(
        f"  error before: {report['error_before']:.3f} %   after: {report['error_after']:.3f} %  (held out)"
    )
    for i, step in enumerate(report["steps"], 1):
        ps = ", ".join(f"{k} = {v:.5g}" for k, v in step["parameters"].items())
        sign = "-" if step.get("action") == "removed" else "+"
        print(f"  step {i}: {sign} {step['effect']:<22} held-out {step['held_out_error']:.3f} %   {ps}")
    if report["effects_removed"]:
        print(f"  removed again: {', '.join(report['effects_removed'])}")
    if report["encoder_mismatch_before"] is not None:
        print(
            f"  encoder mismatch: {100 * report['encoder_mismatch_before']:.3f} % -> "
            f"{100 * report['encoder_mismatch_after']:.3f} %"
        )
    print(
        f"  residual white: {'yes' if report['residual_white'] else 'no'}; unexplained: "
        f"{report['unexplained'] or 'none'}"
    )
    for note in report["look_alike"]:
        print(f"  note: {note}")
    held = held_note(report)
    if held:
        print(f"  note: {held}")
    for caution in report.get("cautions", []):
        print(f"  caution: {caution}")
    if report.get("encoder_only") is not None:
        _print_encoder_only(report)
    else:
        _print_simulation(report)
    toml = f", {out / 'calibrated.toml'}" if report.get("sim_effects") is not None else ""
    print(f"  wrote {out / 'report.md'}, {out / 'report.json'}, {out / 'calibrated.xml'}{toml}")
    return 0


def cmd_excite(args: argparse.Namespace) -> int:
    import numpy as np

    from rosdrill.config import ExperimentConfig, load_config
    from rosdrill.identify.excite import design
    from rosdrill.io.record import write_files_atomically
    from rosdrill.sim.plant import MujocoPlant

    _check_out_file(args.out, "--out")
    _check_out_file(args.toml, "--toml")
    if args.toml is not None and Path(args.toml).resolve() == Path(args.out).resolve():
        raise InputError("--toml", "a path other than --out", args.toml)
    config = load_config(args.config) if args.config else ExperimentConfig()
    plant = MujocoPlant(config.model, overrides=config.plant_overrides or None)
    try:
        par = plant.parameters
    finally:
        plant.close()
    exc = design(
        par.inertia_kg_m2,
        par.viscous_Nm_s_per_rad,
        par.coulomb_Nm,
        par.torque_per_volt_Nm_per_V,
        counts_per_rev=config.counts_per_rev,
        max_volts=args.max_volts,
        stroke_rad=math.radians(args.stroke_deg),
        f_min_hz=args.f_min,
        f_max_hz=args.f_max,
        lines=args.lines,
        duration_s=args.duration_s,
        sample_rate_hz=config.control_rate_hz,
        draws=args.draws,
        seed=args.seed,
    )
    t, q, qd, qdd = exc.trajectory()
    u = (par.inertia_kg_m2 * qdd + par.viscous_Nm_s_per_rad * qd + par.coulomb_Nm * np.sign(qd)) / (
        par.torque_per_volt_Nm_per_V
    )
    import io

    buf = io.StringIO()
    buf.write("time_s,reference_rad,reference_speed_rad_s,nominal_command_V\n")
    np.savetxt(buf, np.column_stack([t, q, qd, u]), delimiter=",", fmt="%.10g")
    files: dict[Path, str] = {Path(args.out): buf.getvalue()}
    fields = {Path(args.out): "--out"}
    if args.toml:
        files[Path(args.toml)] = exc.toml()
        fields[Path(args.toml)] = "--toml"
    write_files_atomically(files, fields=fields)
    info = exc.public()
    print(
        f"rosdrill excite: a {len(exc.components)}-line multisine, {args.f_min:g}-{args.f_max:g} Hz, "
        f"{exc.duration_s:g} s (best of {exc.draws} phase draws, seed {args.seed})"
    )
    print(
        f"  condition number {exc.condition:.3g} of the scaled regressor (inertia, viscous, Coulomb, bias, "
        f"stiffness, asymmetric viscous, Stribeck); a single 500 Hz sine: {exc.single_sine_condition:.3g}"
    )
    print(
        f"  nominal command peak {exc.peak_command_V:.2f} V (limit {args.max_volts:g}), stroke "
        f"{info['stroke_deg']:.3f} deg = {info['stroke_counts']:.1f} counts, "
        f"peak speed {exc.peak_speed_rad_s:.2f} rad/s"
    )
    for note in exc.notes:
        print(f"  note: {note}")
    print("  wrote " + ", ".join(str(p) for p in files))
    return 0


def _print_encoder_only(report: dict[str, Any]) -> None:
    e = report["encoder_only"]

    def terms(x: dict[str, Any]) -> str:
        t = x.get("edge_time_error_rms_s")
        parts = [f"edge residual {x['edge_residual_rms_counts']:.4g} counts rms"]
        if t is not None:
            parts.append(
                f"edge time {1e6 * t:.3g} us rms ({x['edges_missed']} of "
                f"{x['edges_matched'] + x['edges_missed']} edges unmatched)"
            )
        if x.get("counts_agreement") is not None:
            parts.append(f"counts agree {100 * x['counts_agreement']:.2f} %")
        return ", ".join(parts)

    print(
        f"  encoder-only: {e['target_count']} edge instants from the {e['targets']} "
        f"(timing within {1e6 * e['timing_resolution_s']:.3g} us); IDIM on the reconstruction proposed "
        f"{', '.join(e['proposed_by_idim']) or 'nothing'}"
    )
    for step in e["steps"][1:]:
        print(
            f"    {step['action']:8s} {step['effect']:<22} held-out edge residual "
            f"{step['held_out_rms_counts_before']:.4g} -> {step['held_out_rms_counts']:.4g} counts"
        )
    print(f"    before (nominal): {terms(e['before'])}")
    print(f"    after:            {terms(e['after'])}")
    p = report["parameters"]
    print(
        f"    offset angle a = {p['offset_angle_rad']:.6g} rad "
        f"({p['offset_angle_rad'] / (2 * math.pi / 4000):.4f} of a count at 4000 counts/rev)"
        if "offset_angle_rad" in p
        else "    offset angle: not fitted"
    )
    ident = e["identifiability"]
    if ident.get("undetermined"):
        for u in ident["undetermined"]:
            print(
                f"    not determined by this run: {u['combination']} (95 % half-width "
                f"{100 * u['relative_half_width']:.3g} %); separate with {u['separate_with']}"
            )
    else:
        print(f"    every fitted parameter determined (condition number {ident['condition']:.3g})")
    cl = report.get("sim_error_closed_loop") or {}
    if cl.get("before") is not None:

        def line(x: dict[str, Any]) -> str:
            out = f"counts agree {100 * x['counts_agreement']:.2f} %"
            if x.get("edge_time_error_rms_s") is not None:
                out += f", edge time {1e6 * x['edge_time_error_rms_s']:.3g} us rms"
            return out

        print(
            f"  closed loop with the run's controller: before {line(cl['before'])}; after {line(cl['after'])}"
        )


def _print_simulation(report: dict[str, Any]) -> None:
    if report.get("sim_mode") is None:
        return

    def line(e: dict[str, Any] | None) -> str:
        if e is None:
            return "not simulated"
        parts = [f"position {e['position_error_pct']:.4g} %", f"velocity {e['velocity_error_pct']:.4g} %"]
        if e.get("torque_error_pct") is not None:
            parts.append(f"command {e['torque_error_pct']:.4g} %")
        if e.get("counts_agreement") is not None:
            parts.append(f"counts agree {100 * e['counts_agreement']:.2f} %")
        return ", ".join(parts)

    print("  simulation error (multiple shooting, held out):")
    print(f"    before: {line(report['sim_error_before'])}")
    print(f"    after:  {line(report['sim_error_after'])}")
    cl = report.get("sim_error_closed_loop") or {}
    if cl.get("before") is not None:
        print("  simulation error (closed loop with the run's controller, whole run):")
        print(f"    before: {line(cl['before'])}")
        print(f"    after:  {line(cl['after'])}")
    if cl.get("before_held_out") is not None:
        print("  simulation error (closed loop, validation run):")
        print(f"    before: {line(cl['before_held_out'])}")
        print(f"    after:  {line(cl['after_held_out'])}")
    ref = report.get("refinement")
    if ref:
        print(
            f"  refinement by output error: {ref['reason']} "
            f"({ref['iterations']} iterations, {ref['wall_s']:.1f} s"
            + (", from the friction scan's start" if (ref.get("friction_scan") or {}).get("taken") else "")
            + ")"
        )


def cmd_replay(args: argparse.Namespace) -> int:
    from rosdrill.config import load_config
    from rosdrill.identify.replay import load_replay_run, model_from_config, model_from_run, replay
    from rosdrill.io.rerun_log import ReplayRecording, parse_mode, viewer_command

    _check_out_file(args.json, "--json")
    if args.rerun != "none":
        kind, target = parse_mode(args.rerun)
        if kind == "save":
            _check_out_file(target, "--rerun")
    run = load_replay_run(args.run)
    model = model_from_config(load_config(args.config), args.config) if args.config else model_from_run(run)
    t0 = time.perf_counter()
    result = replay(run, model, args.mode, args.window_s)
    wall = time.perf_counter() - t0
    report = {**result.public(), "run": args.run, "wall_s": wall}
    if args.rerun != "none":
        sink = ReplayRecording(
            args.rerun,
            fallback_path=Path(args.run).with_suffix(".replay.rrd"),
            notify=lambda msg: print(msg, file=sys.stderr),
            recording_name="rosdrill-replay",
        )
        try:
            sink.log_replay(result, run.joint)
        except BaseException:
            sink.abort()
            raise
        sink.close()
    e = result.errors

    def pct(key: str) -> str:
        v = e[key]
        return "n/a" if v is None else f"{v:.4g} %"

    window = f", windows of {result.window_s:g} s" if result.window_s else ""
    print(f"rosdrill replay: {args.run} through {model.source} ({result.mode}{window}), {wall:.1f} s")
    print(
        f"  position {pct('position_error_pct')}   velocity {pct('velocity_error_pct')}   "
        f"acceleration {pct('acceleration_error_pct')}   command {pct('torque_error_pct')}"
    )
    if e["counts_agreement"] is not None:
        print(f"  counts agree on {100 * e['counts_agreement']:.3f} % of the samples")
    if e["edge_time_error_rms_s"] is not None:
        print(f"  edge times: rms error {e['edge_time_error_rms_s']:.3g} s")
    for note in result.notes:
        print(f"  note: {note}")
    if args.json:
        _write_json(args.json, report, indent="  ")
    if args.rerun.startswith("save:"):
        print(f"  recording {args.rerun[5:]} (open with: {viewer_command(args.rerun[5:])})")
    return 0


def _positive_float(name: str) -> Callable[[str], float]:
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number > 0 (got {text!r})") from None
        if not value > 0 or value != value or value == float("inf"):
            raise argparse.ArgumentTypeError(f"{name} must be a number > 0 (got {text!r})")
        return value

    return parse


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="rosdrill", description="Physics-simulated testbed for the Ros-Drill micro-injector."
    )
    parser.add_argument("--version", action="version", version=f"rosdrill {_version()}")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser, required=True)

    sim = sub.add_parser("simulate", help="run one closed-loop experiment and write the run file")
    sim.add_argument(
        "--config", metavar="FILE.toml", help="experiment configuration (default: the Ros-Drill case)"
    )
    sim.add_argument("--out", default="runs", metavar="DIR", help="output directory (default: runs)")
    sim.add_argument("--name", default="run", help="base name of the run file (default: run)")
    sim.add_argument(
        "--rerun",
        metavar="MODE",
        help="save:PATH | spawn | serve[:PORT] | none (default: save:DIR/NAME.rrd)",
    )
    sim.add_argument("--seed", type=_seed, help="seed of the offset-angle draw (overrides [run] seed)")
    sim.add_argument("--summary-json", metavar="PATH", help="also write the summary as JSON")
    sim.add_argument(
        "--sensor",
        type=_sensor,
        default=("truth", 0.0),
        metavar="truth|none|bench:NOISE_RAD",
        help="what the run file holds of the angle: angle_true_rad (truth, the default), a bench "
        "sensor's angle_ref_rad with white noise of NOISE_RAD (no truth: a bench run to calibrate), or "
        "none (the encoder only)",
    )
    sim.add_argument(
        "--edge-resolution-s",
        type=_positive_float("--edge-resolution-s"),
        metavar="S",
        help="edge times latched by a capture timer of this resolution (default: exact)",
    )
    sim.add_argument(
        "--physics-step-s",
        default=None,
        metavar="H",
        help="the physics step, in (0, 5e-5] s dividing the control period (default: the configuration's "
        "[plant] physics_step_s, else the model's, 2.5e-5 s for the asset; the friction's time constant "
        "becomes 2 H)",
    )
    sim.set_defaults(func=cmd_simulate)

    desc = sub.add_parser(
        "descriptors", help="per-cycle descriptors of a run file (stroke, bias, dwell times)"
    )
    desc.add_argument("run", metavar="RUN.csv", help="run file (NAME.csv with NAME.json beside it)")
    desc.add_argument(
        "--frequency-hz",
        type=_positive_float("--frequency-hz"),
        help="oscillation frequency (default: estimated)",
    )
    desc.add_argument("--json", metavar="OUT", help="write per-cycle values and their means as JSON")
    desc.set_defaults(func=cmd_descriptors)

    rep = sub.add_parser("reproduce", help="reproduce every claim of the paper by simulation, with figures")
    rep.add_argument(
        "--out", default="reproduce", metavar="DIR", help="output directory (default: reproduce)"
    )
    rep.add_argument("--quick", action="store_true", help="fewer draws and shorter runs (what the tests use)")
    rep.set_defaults(func=cmd_reproduce)

    mc = sub.add_parser("montecarlo", help="Monte Carlo of a controller over offset angle and plant spread")
    mc.add_argument("--controller", default="pid", help="controller name (default: pid)")
    mc.add_argument(
        "--trials", type=_positive_int("--trials"), default=200, help="number of closed loops (default: 200)"
    )
    mc.add_argument("--seed", type=_seed, default=0, help="seed (default: 0)")
    mc.add_argument("--json", metavar="OUT", help="write the summary and every run as JSON")
    mc.add_argument("--workers", type=_positive_int("--workers"), help="processes (default: all cores)")
    mc.add_argument(
        "--duration-s", type=_positive_float("--duration-s"), default=0.24, help="simulated time per run"
    )
    mc.add_argument(
        "--param", action="append", metavar="NAME=VALUE", help="controller parameter (repeatable)"
    )
    mc.add_argument(
        "--physics-step-s",
        default=None,
        metavar="H",
        help="the physics step, in (0, 5e-5] s dividing the 5e-5 s control period (default: the model's, "
        "2.5e-5 s; the friction's time constant becomes 2 H)",
    )
    mc.set_defaults(func=cmd_montecarlo)

    be = sub.add_parser("bench", help="closed-loop throughput: scalar, batched, physics limit, scipy")
    be.add_argument("--json", metavar="OUT", help="write the figures as JSON")
    be.add_argument("--n", type=_positive_int("--n"), default=1000, help="batched drills (default: 1000)")
    be.add_argument(
        "--threads", type=_positive_int("--threads"), help="threads for the batch (default: cores)"
    )
    be.add_argument("--quick", action="store_true", help="shorter runs")
    be.set_defaults(func=cmd_bench)

    sw = sub.add_parser("sweep", help="grid or random sweep of run parameters to Parquet (resumable, Dask)")
    sw.add_argument("sweep", metavar="SWEEP.toml", help="the sweep file")
    sw.add_argument("--out", default="sweep", metavar="DIR", help="output directory (default: sweep)")
    sw.add_argument(
        "--scheduler", metavar="ADDRESS", help="a running Dask scheduler, e.g. tcp://127.0.0.1:8786"
    )
    sw.add_argument("--workers", type=_positive_int("--workers"), help="local processes (default: all cores)")
    sw.add_argument("--no-progress", action="store_true", help="no progress bar")
    sw.set_defaults(func=cmd_sweep)

    cal = sub.add_parser("calibrate", help="fit the model to a measured run, trace the residual, add effects")
    cal.add_argument(
        "run",
        metavar="RUN",
        help="a run file (NAME.csv; with angle_ref_rad, or encoder-only: command_V, encoder_counts and "
        "optionally NAME.edges.csv) or an EMPS .mat file",
    )
    cal.add_argument(
        "--validate", metavar="OTHER", help="held-out run (default: 30 %% of RUN in interleaved blocks)"
    )
    cal.add_argument(
        "--nominal",
        metavar="EFFECTS",
        help="starting effects, comma-separated (default: inertia,viscous_damping,coulomb_friction)",
    )
    cal.add_argument(
        "--report", default="calibration", metavar="DIR", help="report directory (default: calibration)"
    )
    cal.add_argument(
        "--no-simulate",
        action="store_true",
        help="skip the simulation error and the refinement (the IDIM fit only; no calibrated.toml)",
    )
    cal.add_argument(
        "--no-refine", action="store_true", help="report the simulation error, but keep the IDIM values"
    )
    cal.add_argument(
        "--fix",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="an encoder-only run: hold a known parameter (SI): inertia_kg_m2, viscous_Nm_s_per_rad, "
        "coulomb_Nm, offset_angle, or EFFECT.KEY (e.g. torsional_stiffness.stiffness); repeatable",
    )
    cal.add_argument(
        "--physics-step-s",
        default=None,
        metavar="H",
        help="the physics step of the model's simulations (edge fit, replays, refinement, calibrated.xml), "
        "in [1e-6, 5e-5] s dividing the run's sample period (default: the asset's, 2.5e-5 s; "
        "README: issue 14, the replay's step)",
    )
    cal.set_defaults(func=cmd_calibrate)

    ex = sub.add_parser("excite", help="design an identification trajectory (a multisine) for the drill")
    ex.add_argument(
        "--out", required=True, metavar="TRAJ.csv", help="the trajectory (time_s, reference_rad, ...)"
    )
    ex.add_argument("--toml", metavar="OUT.toml", help="also write the [reference] section that runs it")
    ex.add_argument("--config", metavar="FILE.toml", help="the drill's nominal model (default: the asset)")
    ex.add_argument("--max-volts", type=float, default=10.0, help="command limit, in (0, 10] V (default 10)")
    ex.add_argument(
        "--stroke-deg", type=float, default=2.0, help="peak-to-peak stroke limit, deg (default 2)"
    )
    ex.add_argument("--f-min", type=float, default=20.0, help="lowest line, Hz (default 20)")
    ex.add_argument("--f-max", type=float, default=600.0, help="highest line, Hz (default 600)")
    ex.add_argument("--lines", type=int, default=8, help="number of lines, 2..64 (default 8)")
    ex.add_argument("--duration-s", type=float, default=2.0, help="length, s (default 2)")
    ex.add_argument("--draws", type=_positive_int("--draws"), default=64, help="phase draws (default 64)")
    ex.add_argument("--seed", type=int, default=0, help="the phase draws' seed (default 0)")
    ex.set_defaults(func=cmd_excite)

    rp = sub.add_parser("replay", help="simulate a run through a model and report the simulation error")
    rp.add_argument(
        "run", metavar="RUN", help="a run file (NAME.csv with NAME.json beside it) or an EMPS .mat file"
    )
    rp.add_argument(
        "--config",
        metavar="MODEL.toml",
        help="the model: an experiment config (default: the model the run's sidecar records; "
        "assets/emps/emps.toml for an EMPS file)",
    )
    rp.add_argument(
        "--mode",
        choices=("closed-loop", "shooting"),
        help="closed-loop (the run's controller on the simulated sensor) or shooting (windows from the "
        "measured state, driven by the measured command); default: closed-loop where the run declares "
        "its controller",
    )
    rp.add_argument(
        "--window-s",
        type=_positive_float("--window-s"),
        help="shooting window (default: 0.01 s for a rotary run, 1 s for a linear one)",
    )
    rp.add_argument("--json", metavar="OUT", help="write the errors as JSON")
    rp.add_argument(
        "--rerun",
        default="none",
        metavar="MODE",
        help="recording of measured against simulated: save:PATH, spawn, serve or serve:PORT (default: none)",
    )
    rp.set_defaults(func=cmd_replay)

    return parser


def _terminated(signum: int, frame: Any) -> None:
    """SIGTERM unwinds like an interrupt, so partial output is removed on the way out.

    Recorded too: where the exit raised here is dropped (the handler ran inside code that
    C calls and whose errors C discards), the loop and the output commit raise it again.
    """
    termination.request(signum)
    raise SystemExit(128 + signum)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _terminated)
        termination.quiet_dropped_exits()
        if hasattr(signal, "pthread_sigmask"):
            # a SIGTERM blocked by the parent (the mask is inherited) would stay pending
            # while the run goes on to its end and exits 0
            signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGTERM})
    try:
        rc = int(args.func(args))
        signum = termination.requested()  # a stop that came after the last check point
        return rc if signum is None else 128 + signum
    except InputError as exc:
        return _fail(exc)
    except KeyboardInterrupt:
        print("rosdrill: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into head and the like
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())

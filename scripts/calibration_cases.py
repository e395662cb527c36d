"""Calibrate every run of a bench family and score it against issue 12's targets.

Each case of the family (`rosdrill.identify.families`) is simulated on the real loop
(`rosdrill.identify.benchsim`), saved as a run file, and calibrated as a user would
(`rosdrill calibrate RUN.csv`: nothing says which effect it holds). With ``--twins``
the same plant without its effects is calibrated too, for the torque-error target.

Usage:
    python scripts/calibration_cases.py --family heldout [--jobs 2] [--out DIR] [--json F]
    python scripts/calibration_cases.py --family tuning --only stribeck
    python scripts/calibration_cases.py --family heldout5 --kind step-hold --no-twins --json F
    python scripts/calibration_cases.py --legacy     # the single-multisine cases of tests/test_calibration.py
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np


def _tune() -> None:
    """Module constants set from ROSDRILL_TUNE (JSON {"module.NAME": value}), for tuning
    runs on the tuning family; the shipped values are the modules' own."""
    import importlib
    import os

    for key, value in json.loads(os.environ.get("ROSDRILL_TUNE", "{}")).items():
        mod, name = key.rsplit(".", 1)
        module = importlib.import_module(f"rosdrill.identify.{mod}")
        assert hasattr(module, name), key
        setattr(module, name, value)


def _one(args: tuple[dict[str, Any], str, bool, float | None]) -> dict[str, Any]:
    _tune()
    from rosdrill.identify.benchsim import BenchCase, run_case
    from rosdrill.identify.calibration import calibrate
    from rosdrill.identify.report import public_report
    from rosdrill.identify.scoring import score
    from rosdrill.io.errors import InputError

    case_d, root, twins, step = args
    case = BenchCase.from_dict(case_d)
    path = Path(root) / f"{case.name}.csv"
    if not path.exists():
        run_case(case, physics_step_s=step).save(Path(root) / case.name)
    clean_error = None
    if twins and case.outside is None:
        twin = dataclasses.replace(
            case, name=f"{case.name}.twin", hidden={}, windows_s={}, saturation_share=None
        )
        tpath = Path(root) / f"{twin.name}.csv"
        if not tpath.exists():
            run_case(twin, physics_step_s=step).save(Path(root) / twin.name)
        try:
            clean_error = public_report(calibrate(tpath, candidates=["torque_bias"], simulate=False))[
                "error_after"
            ]
        except InputError:
            clean_error = None
    t0 = time.perf_counter()
    try:
        rep = public_report(calibrate(path, simulate=False))
    except InputError as exc:  # a refusal is a failure of the case, not of the table
        return {"case": case.name, "refused": str(exc), "calibration_s": time.perf_counter() - t0}
    wall = time.perf_counter() - t0
    row = score(case, rep, clean_error)
    row["calibration_s"] = wall
    row["parameters"] = rep["parameters"]
    row["look_alike"] = rep["look_alike"]
    row["predictable_drop_pp"] = rep["residual_tests"]["predictable_drop_pp"]
    row["steps"] = [
        (st["effect"], st["action"], st.get("relative_drop"), st.get("held_out_error")) for st in rep["steps"]
    ]
    row["excluded"] = rep["processing"].get("excluded")
    row["rest_share"] = rep["processing"].get("rest_share")
    row["dither_share"] = rep["processing"].get("dither_share")
    row["holdout_over"] = rep["processing"].get("holdout_over")
    return row


def _fmt(x: float | None, spec: str) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def run_family(
    name: str,
    out: Path,
    jobs: int,
    twins: bool,
    only: str | None,
    kind: str | None = None,
    physics_step_s: float | None = None,
) -> list[dict[str, Any]]:
    from rosdrill.identify.families import load_family

    cases = [
        c
        for c in load_family(name)
        if (only is None or only in c.name) and (kind is None or c.trajectory["kind"] == kind)
    ]
    work = [(c.as_dict(), str(out), twins, physics_step_s) for c in cases]
    if jobs > 1:
        with ProcessPoolExecutor(jobs) as pool:
            return list(pool.map(_one, work))
    return [_one(w) for w in work]


def print_family(rows: list[dict[str, Any]]) -> None:
    from rosdrill.identify.scoring import summarise

    print(
        "| case | trajectory | controller | added | named | spurious | unexplained | inertia | "
        "held-out error before -> after (clean twin) | time |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    refused = [r for r in rows if "refused" in r]
    rows = [r for r in rows if "refused" not in r]
    for r in refused:
        print(f"| {r['case']} | refused: {r['refused']} |")
    for r in rows:
        named = ", ".join(f"{k} {'yes' if v else 'NO'}" for k, v in r["named"].items()) or "-"
        print(
            f"| {r['case']} | {r['trajectory']} | {r['controller']} | {', '.join(r['added']) or 'none'} | "
            f"{named} | {', '.join(r['spurious']) or '-'} | {'yes' if r['unexplained'] else 'no'} | "
            f"{_fmt(r['inertia_error_pct'], '+.1f')} % | {r['error_before']:.2f} % -> "
            f"{r['error_after']:.2f} % ({_fmt(r['clean_error'], '.2f')} %) | {r['calibration_s']:.1f} s |"
        )
    print()
    print("| target | measured | required |")
    print("|---|---|---|")
    if refused:
        print(f"| calibrations refused | {len(refused)} | 0 |")
    for label, ok, n, need in summarise(rows):
        print(f"| {label} | {ok} of {n} ({100 * ok / max(n, 1):.0f} %) | {need} |")
    times = [r["calibration_s"] for r in rows]
    print(f"\ncalibration time per run: median {np.median(times):.1f} s, max {max(times):.1f} s")


def main() -> None:
    from rosdrill.identify.benchsim import PHYSICS_STEP_HELP, physics_step_from_cli

    ap = argparse.ArgumentParser()
    ap.add_argument("--family", default="heldout", help="heldout, tuning, or a family JSON file")
    ap.add_argument("--out", help="keep the runs here (default: a temporary directory); reused when present")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--no-twins", action="store_true", help="skip the clean twins (no torque-error ratio)")
    ap.add_argument("--only", help="cases whose name contains this")
    ap.add_argument("--kind", help="cases of this trajectory kind only (chirp, multisine, step-hold, ...)")
    ap.add_argument("--json", help="write the rows here")
    ap.add_argument("--legacy", action="store_true", help="the single-multisine cases of the test suite")
    ap.add_argument(
        "--physics-step-s",
        type=float,
        default=None,
        help=PHYSICS_STEP_HELP,
    )
    args = ap.parse_args()
    step = physics_step_from_cli(args.physics_step_s, "calibration_cases")
    if args.legacy:
        return legacy(args.out)
    root = Path(args.out) if args.out else Path(tempfile.mkdtemp())
    root.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    rows = run_family(args.family, root, args.jobs, not args.no_twins, args.only, args.kind, step)
    print_family(rows)
    print(f"family {args.family}: {len(rows)} runs in {time.perf_counter() - t0:.0f} s ({args.jobs} jobs)")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1, default=float) + "\n")


LEGACY = [
    "torque_bias",
    "torsional_stiffness",
    "command_saturation",
    "cogging_torque",
    "periodic_disturbance",
    "encoder_hysteresis",
    "asymmetric_friction",
    "input_delay",
    "motor_inductance",
    "stribeck_friction",
]


def legacy(out: str | None) -> None:
    from rosdrill.identify.bench import bench_run, draw_hidden
    from rosdrill.identify.calibration import calibrate
    from rosdrill.identify.report import public_report

    root = Path(out) if out else Path(tempfile.mkdtemp())
    root.mkdir(parents=True, exist_ok=True)
    cases: dict[str, dict] = {"none": {}}
    for name in LEGACY:
        cases[name] = {name: draw_hidden(name, np.random.default_rng(11))}
    rng = np.random.default_rng(12)
    cases["two"] = {
        "torque_bias": draw_hidden("torque_bias", rng),
        "periodic_disturbance": draw_hidden("periodic_disturbance", rng),
    }
    cases["second_mode"] = {}
    print("| case | hidden | added | recovered | held-out error before -> after | calibration time |")
    print("|---|---|---|---|---|---|")
    for name, hidden in cases.items():
        rec = bench_run(hidden, seed=4, second_mode=name == "second_mode")
        rec.save(root / name)
        t0 = time.perf_counter()
        r = public_report(calibrate(root / f"{name}.csv", simulate=False))
        wall = time.perf_counter() - t0
        hid = (
            "; ".join(f"{k}: " + ", ".join(f"{a} = {b:.4g}" for a, b in v.items()) for k, v in hidden.items())
            or "-"
        )
        keep = {
            k: v
            for k, v in r["parameters"].items()
            if k not in ("inertia_kg_m2", "viscous_Nm_s_per_rad", "coulomb_Nm", "offset_angle_rad")
        }
        got = ", ".join(f"{k} = {v:.4g}" for k, v in keep.items()) or "-"
        extra = " (unexplained structure reported)" if r["unexplained"] else ""
        print(
            f"| {name} | {hid} | {', '.join(r['effects_added']) or 'none'} | {got} | "
            f"{r['error_before']:.3f} % -> {r['error_after']:.3f} %{extra} | {wall:.1f} s |"
        )


if __name__ == "__main__":
    main()

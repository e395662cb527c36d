"""The undeclared-effect cases of tests/test_calibration.py, as a table.

Generates the same seeded bench runs (one hidden effect each, the no-effect run, two
effects, a second torsional mode), calibrates each without saying which effect it
holds, and prints hidden against recovered parameters and the held-out errors.
Usage: python scripts/calibration_cases.py [--out DIR]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from rosdrill.identify.bench import bench_run, draw_hidden
from rosdrill.identify.calibration import calibrate
from rosdrill.identify.report import public_report

CASES = [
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


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", help="keep the runs here (default: a temporary directory)")
    args = ap.parse_args()
    root = Path(args.out) if args.out else Path(tempfile.mkdtemp())
    root.mkdir(parents=True, exist_ok=True)
    cases: dict[str, dict] = {"none": {}}
    for name in CASES:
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
        r = public_report(calibrate(root / f"{name}.csv"))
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

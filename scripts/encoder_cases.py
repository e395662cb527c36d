"""Encoder-only calibration on a frozen family (issue 14): truth against what the edges give.

Each case of the family (``encoder_heldout``, ``encoder_tuning``: tests/families) is
generated exactly (`rosdrill.identify.benchsim.run_case`: no reference sensor, edges
latched at 1 us), then calibrated as ``rosdrill calibrate RUN.csv`` does it. With
``--counts-only`` the edges file is left out (the counts alone). Prints per case the
relative errors of inertia, viscous damping and Coulomb friction, the offset-angle
error in counts, the effects added against the truth, the held-out rms residual at the
edges before and after, whether the report names undetermined combinations, and the
wall time; then the summary against the issue's targets.

    python scripts/encoder_cases.py --family encoder_heldout --jobs 2 [--counts-only] [--only X] [--json F]
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

#: the issue's tolerances (edges); counts only: twice these
TOLERANCE = {"inertia": 0.05, "viscous": 0.20, "coulomb": 0.10, "offset_counts": 0.02}
#: the parameter each figure is of, as the report's undetermined combinations name it
PARAMETER = {
    "inertia": "inertia_kg_m2",
    "viscous": "viscous_Nm_s_per_rad",
    "coulomb": "coulomb_Nm",
    "offset_counts": "offset_angle_rad",
}


def _one(args: tuple[dict[str, Any], str, bool, float | None, float | None]) -> dict[str, Any]:
    from rosdrill.identify.benchsim import BenchCase, run_case
    from rosdrill.identify.calibration import calibrate
    from rosdrill.io.errors import InputError

    case_d, root, counts_only, step, replay_step = args
    case = BenchCase.from_dict(case_d)
    stem = Path(root) / case.name
    if not stem.with_suffix(".csv").exists():
        rec = run_case(case, physics_step_s=step)
        if counts_only:
            rec.edges = None
        rec.save(stem)
    t0 = time.perf_counter()
    try:
        r = calibrate(stem.with_suffix(".csv"), physics_step_s=replay_step)
    except InputError as exc:
        return {"case": case.name, "refused": str(exc)}
    except Exception as exc:  # a failure is a row of the table, not the end of the family
        import traceback

        return {
            "case": case.name,
            "refused": f"FAILED {type(exc).__name__}: {exc} | {traceback.format_exc(limit=-2)}",
        }
    wall = time.perf_counter() - t0
    p, e = r.parameters, r.encoder_only or {}
    delta = 2 * math.pi / 4000
    a_true = case.offset_over_resolution * delta

    def rel(key: str, truth: float) -> float | None:
        v = p.get(key)
        return None if v is None or truth == 0 else float(v / truth - 1)

    ident = e.get("identifiability") or {}
    return {
        "case": case.name,
        "trajectory": case.trajectory["kind"],
        "controller": case.controller,
        "effects": case.effects + ([case.outside] if case.outside else []),
        "proposed": e.get("proposed_by_idim"),
        "added": r.effects_added,
        "removed": e.get("effects_removed"),
        "steps": [
            [
                st["effect"],
                st["action"],
                st.get("held_out_rms_counts_before"),
                st["held_out_rms_counts"],
                *([st["start"]] if "start" in st else []),
            ]
            for st in e.get("steps", [])[1:]
        ],
        "look_alike": list(r.look_alike),
        "inertia": rel("inertia_kg_m2", case.inertia_kg_m2),
        "viscous": rel("viscous_Nm_s_per_rad", case.viscous_Nm_s_per_rad),
        "coulomb": rel("coulomb_Nm", case.coulomb_Nm),
        "offset_counts": None
        if "offset_angle_rad" not in p
        else float((p["offset_angle_rad"] - a_true) / delta),
        "rms_before": (e.get("before") or {}).get("edge_residual_rms_counts"),
        "rms_after": (e.get("after") or {}).get("edge_residual_rms_counts"),
        "edge_time_after_s": (e.get("after") or {}).get("edge_time_error_rms_s"),
        "undetermined": [u["combination"] for u in ident.get("undetermined", [])],
        "wall_s": wall,
    }


def _replay_step_from_cli(value: str | None) -> float | None:
    """``--replay-step-s`` checked before anything runs (a family's runs are 20 kHz):
    one line on stderr and exit status 2 where it is not a calibration's step."""
    from rosdrill.identify.calibration import check_replay_step
    from rosdrill.io.errors import exit_on_input_error

    if value is None:
        return None
    return exit_on_input_error("encoder_cases", check_replay_step, value, 5e-5, "--replay-step-s")


def _named(row: dict[str, Any]) -> bool:
    e = row["effects"][0]
    sentences = row.get("look_alike", [])
    return e in row["added"] or any(e in s and a in s for a in row["added"] for s in sentences)


def _num(x: float | None) -> str:
    return "-" if x is None else f"{x:.4f}"


def _fmt(x: float | None, pct: bool = True) -> str:
    if x is None:
        return "   -  "
    return f"{100 * x:+6.1f}" if pct else f"{x:+.4f}"


def main() -> None:
    from rosdrill.identify.benchsim import PHYSICS_STEP_HELP, physics_step_from_cli

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--family", default="encoder_tuning")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--counts-only", action="store_true")
    ap.add_argument("--only", default=None, help="comma-separated case names, or a prefix ending in *")
    ap.add_argument("--json", default=None)
    ap.add_argument(
        "--summarize", default=None, help="print the table of an earlier run's output (its JSON lines)"
    )
    ap.add_argument(
        "--physics-step-s",
        type=float,
        default=None,
        help=PHYSICS_STEP_HELP,
    )
    ap.add_argument(
        "--replay-step-s",
        default=None,
        help="the calibration's physics step (rosdrill calibrate --physics-step-s; default the asset's)",
    )
    args = ap.parse_args()
    step = physics_step_from_cli(args.physics_step_s, "encoder_cases")
    replay_step = _replay_step_from_cli(args.replay_step_s)
    from rosdrill.identify.families import load_family

    cases = load_family(args.family)
    if args.only:
        names = args.only.split(",")
        cases = [
            c
            for c in cases
            if c.name in names or any(n.endswith("*") and c.name.startswith(n[:-1]) for n in names)
        ]
    t0 = time.perf_counter()
    if args.summarize:
        rows = [json.loads(x) for x in Path(args.summarize).read_text().splitlines() if x.startswith("{")]
        rows = [r for r in rows if not args.only or r["case"] in {c.name for c in cases}]
        _report(rows, args, time.perf_counter() - t0)
        return
    with tempfile.TemporaryDirectory() as root, ProcessPoolExecutor(args.jobs) as pool:
        rows = []
        for row in pool.map(_one, [(c.as_dict(), root, args.counts_only, step, replay_step) for c in cases]):
            rows.append(row)
            print(json.dumps(row), flush=True)  # as they come: a long family is watched
    _report(rows, args, time.perf_counter() - t0)


def _report(rows: list[dict[str, Any]], args: argparse.Namespace, total: float) -> None:
    print(f"{'case':28s} {'traj':11s} {'J %':>6s} {'b %':>6s} {'Fc %':>6s} {'a cnt':>7s}  added (truth)")
    for row in rows:
        if "refused" in row:
            print(f"{row['case']:28s} refused: {row['refused']}")
            continue
        und = f"  undetermined: {'; '.join(row['undetermined'])}" if row["undetermined"] else ""
        print(
            f"{row['case']:28s} {row['trajectory']:11s} {_fmt(row['inertia'])} {_fmt(row['viscous'])} "
            f"{_fmt(row['coulomb'])} {_fmt(row['offset_counts'], False)}  {row['added']} ({row['effects']}) "
            f"rms {_num(row['rms_before'])} -> {_num(row['rms_after'])} counts, {row['wall_s']:.0f} s{und}"
        )
    factor = 2.0 if args.counts_only else 1.0
    ok = [r for r in rows if "refused" not in r]
    clean = [r for r in ok if not r["effects"]]
    one = [
        r for r in ok if len(r["effects"]) == 1 and r["effects"][0] not in ("second_mode", "quadratic_drag")
    ]

    def within(r: dict[str, Any], key: str) -> bool:
        v = r[key]
        return v is not None and abs(v) <= factor * TOLERANCE[key]

    print(f"\n{args.family}{' (counts only)' if args.counts_only else ''}: {len(rows)} cases, {total:.0f} s")
    for key in TOLERANCE:
        n = sum(within(r, key) for r in clean)
        print(f"  clean: {key:14s} within {factor * TOLERANCE[key]:g}: {n}/{len(clean)}")
    print(f"  clean: nothing added: {sum(not r['added'] for r in clean)}/{len(clean)}")

    def accounted(r: dict[str, Any], key: str) -> bool:
        # within its tolerance, or in a combination the report names as not determined
        return within(r, key) or any(PARAMETER[key] in u for u in r["undetermined"])

    print(
        f"  clean: every figure within, or in a combination named as undetermined: "
        f"{sum(all(accounted(r, k) for k in TOLERANCE) for r in clean)}/{len(clean)}"
    )
    # named: added, or named by the report as a look-alike of one it added (issue 12's rule)
    named = sum(_named(r) for r in one)
    alike = sum(_named(r) and r["effects"][0] not in r["added"] for r in one)
    print(f"  one library effect: named {named}/{len(one)} ({alike} of them as a look-alike of one added)")
    walls = [r["wall_s"] for r in ok]
    if walls:
        print(f"  wall: median {np.median(walls):.0f} s, max {max(walls):.0f} s (jobs {args.jobs})")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()

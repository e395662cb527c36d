"""The simulation error of calibrated models on a bench family (issue 13).

Each case of the family is calibrated as ``rosdrill calibrate RUN.csv`` does it: the
IDIM selection, then the nominal and the calibrated model replayed against the run
(multiple shooting on the held-out blocks, and the closed loop with the run's
controller), and the output-error refinement. Prints per case the held-out shooting
and closed-loop position errors before and after, whether the refinement was kept,
the inertia error of the IDIM and of the final values against the truth, and the
wall time; then the summary.

    python scripts/simulation_cases.py --family heldout2 [--jobs 2] [--only X] [--json F]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np


def _one(args: tuple[dict[str, Any], str, float | None]) -> dict[str, Any]:
    from rosdrill.identify.benchsim import BenchCase, run_case
    from rosdrill.identify.calibration import calibrate
    from rosdrill.io.errors import InputError

    case_d, root, step = args
    case = BenchCase.from_dict(case_d)
    path = Path(root) / f"{case.name}.csv"
    if not path.exists():
        run_case(case, physics_step_s=step).save(Path(root) / case.name)
    t0 = time.perf_counter()
    try:
        r = calibrate(path)
    except InputError as exc:
        return {"case": case.name, "refused": str(exc)}
    wall = time.perf_counter() - t0

    def pos(e: dict[str, Any] | None) -> float | None:
        return None if e is None else e.get("position_error_pct")

    ref = r.refinement or {}
    idim_j = (ref.get("before") or {}).get("plant.inertia_kg_m2")
    final_j = r.parameters.get("inertia_kg_m2")
    cl = r.sim_error_closed_loop or {}
    return {
        "case": case.name,
        "effects": case.effects + ([case.outside] if case.outside else []),
        "added": r.effects_added,
        "shoot_before": pos(r.sim_error_before),
        "shoot_after": pos(r.sim_error_after),
        "cl_before": pos(cl.get("before")),
        "cl_after": pos(cl.get("after")),
        "kept": bool(ref.get("kept")),
        "inertia_idim_pct": None if idim_j is None else 100 * (idim_j / case.inertia_kg_m2 - 1),
        "inertia_final_pct": None if final_j is None else 100 * (final_j / case.inertia_kg_m2 - 1),
        "coulomb_final_pct": (
            None
            if r.parameters.get("coulomb_Nm") is None or not case.coulomb_Nm
            else 100 * (r.parameters["coulomb_Nm"] / case.coulomb_Nm - 1)
        ),
        # the friction scan's start: None where it was not fitted from (see refine._scan_fit_reason)
        "scan": None
        if not ref.get("friction_scan")
        else ("taken" if ref["friction_scan"]["taken"] else "not taken"),
        "trajectory": case.trajectory["kind"],
        "wall_s": wall,
        "refine_s": ref.get("wall_s"),
    }


def _f(x: float | None, spec: str = ".3g") -> str:
    return "-" if x is None else format(x, spec)


def main() -> None:
    from rosdrill.identify.benchsim import PHYSICS_STEP_HELP, physics_step_from_cli

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--family", default="heldout2")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--only")
    ap.add_argument("--kind", help="cases of this trajectory kind only (chirp, multisine, step-hold, ...)")
    ap.add_argument("--out", help="directory for the runs (default: a temporary one)")
    ap.add_argument("--json", help="write the rows as JSON")
    ap.add_argument(
        "--physics-step-s",
        type=float,
        default=None,
        help=PHYSICS_STEP_HELP,
    )
    args = ap.parse_args()
    step = physics_step_from_cli(args.physics_step_s, "simulation_cases")
    from rosdrill.identify.families import load_family

    cases = [
        c
        for c in load_family(args.family)
        if (args.only is None or args.only in c.name)
        and (args.kind is None or c.trajectory["kind"] == args.kind)
    ]
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.out or tmp)
        root.mkdir(parents=True, exist_ok=True)
        work = [(c.as_dict(), str(root), step) for c in cases]
        t0 = time.perf_counter()
        if args.jobs > 1:
            with ProcessPoolExecutor(args.jobs) as pool:
                rows = list(pool.map(_one, work))
        else:
            rows = [_one(w) for w in work]
        total = time.perf_counter() - t0
    print(
        "| case | added | shooting before -> after | closed loop before -> after | refined kept | "
        "friction scan | inertia IDIM -> final | Coulomb final | time |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    ok = [r for r in rows if "refused" not in r]
    for r in rows:
        if "refused" in r:
            print(f"| {r['case']} | refused: {r['refused']} |")
            continue
        print(
            f"| {r['case']} | {', '.join(r['added']) or 'none'} | {_f(r['shoot_before'])} % -> "
            f"{_f(r['shoot_after'])} % | {_f(r['cl_before'])} % -> {_f(r['cl_after'])} % | "
            f"{'yes' if r['kept'] else 'no'} | {r.get('scan') or '-'} | "
            f"{_f(r['inertia_idim_pct'], '+.2f')} % -> "
            f"{_f(r['inertia_final_pct'], '+.2f')} % | {_f(r.get('coulomb_final_pct'), '+.2f')} % | "
            f"{r['wall_s']:.0f} s |"
        )
    lower = [r for r in ok if r["shoot_after"] is not None and r["shoot_before"] is not None]
    inside = [r for r in ok if "second_mode" not in r["effects"] and "quadratic_drag" not in r["effects"]]

    def within(key: str) -> int:
        return sum(1 for r in inside if r[key] is not None and abs(r[key]) <= 5.0)

    print(
        f"\n{len(ok)} cases calibrated ({len(rows) - len(ok)} refused), {total:.0f} s with {args.jobs} jobs"
    )
    print(
        "held-out shooting error lower after than before: "
        f"{sum(r['shoot_after'] < r['shoot_before'] for r in lower)}/{len(lower)}"
    )
    ratios = [r["shoot_after"] / r["shoot_before"] for r in lower if r["shoot_before"]]
    print(f"median after/before: {np.median(ratios):.3g}" if ratios else "no ratios")
    print(f"refinement kept: {sum(r['kept'] for r in ok)}/{len(ok)}")
    print(
        "friction scan fitted: "
        f"{sum(r.get('scan') is not None for r in ok)}/{len(ok)}, "
        f"taken {sum(r.get('scan') == 'taken' for r in ok)}"
    )
    print(
        f"inertia within 5 % (library effects only): IDIM {within('inertia_idim_pct')}/{len(inside)}, "
        f"final {within('inertia_final_pct')}/{len(inside)}"
    )
    walls = [r["wall_s"] for r in ok]
    print(
        f"calibration with simulation and refinement: median {np.median(walls):.1f} s, max {max(walls):.1f} s"
    )
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()

"""The IDIM selection's windowed first step, timed side by side against the selection
without it, in one run.

At the first step where a candidate passes over the whole run, `Calibrator._forward`
also fits the windowed candidates and takes the best of them where it at least halves
the whole-run choice's held-out error (`calibration.WINDOWED_OVER_WHOLE = 0.5`, of
89f0f98). Setting it to 0 gives the selection before that commit. This script simulates
the runs of a bench family once, then calibrates each run (`calibrate(RUN,
simulate=False)`, what `scripts/calibration_cases.py` scores) with the rule and without
it, alternating which goes first, ``--repeats`` times each, and prints the median wall
time of each, their ratio per run, the ratio of the summed medians, and the runs whose
added effects differ between the two.

    python scripts/bench_first_step.py [--family tuning] [--only NAME] [--limit N] [--repeats 1]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np


def _calibrate(path: Path, share: float) -> tuple[float, list[str]]:
    from rosdrill.identify import calibration as cal
    from rosdrill.identify.report import public_report

    saved = cal.WINDOWED_OVER_WHOLE
    cal.WINDOWED_OVER_WHOLE = share
    try:
        t0 = time.perf_counter()
        rep = public_report(cal.calibrate(path, simulate=False))
        wall = time.perf_counter() - t0
    finally:
        cal.WINDOWED_OVER_WHOLE = saved
    return wall, list(rep["effects_added"])


def main() -> None:
    from rosdrill.identify import calibration as cal
    from rosdrill.identify.benchsim import run_case
    from rosdrill.identify.families import load_family

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--family", default="tuning", help="a family name or JSON file (default: tuning)")
    ap.add_argument("--only", help="cases whose name contains this")
    ap.add_argument("--limit", type=int, help="the first N cases only")
    ap.add_argument("--repeats", type=int, default=1, help="calibrations of each run each way (default: 1)")
    args = ap.parse_args()
    rule = cal.WINDOWED_OVER_WHOLE
    cases = [c for c in load_family(args.family) if args.only is None or args.only in c.name]
    cases = cases[: args.limit] if args.limit else cases
    print(f"family {args.family}: {len(cases)} runs; WINDOWED_OVER_WHOLE {rule:g} (with) against 0 (without)")
    print("| case | trajectory | with, s | without, s | ratio | added with | added without |")
    print("|---|---|---|---|---|---|---|")
    with_s, without_s, differ = [], [], []
    with tempfile.TemporaryDirectory() as root:
        for i, case in enumerate(cases):
            run_case(case).save(Path(root) / case.name)
            path = Path(root) / f"{case.name}.csv"
            times: dict[float, list[float]] = {rule: [], 0.0: []}
            added: dict[float, list[str]] = {}
            for r in range(args.repeats):
                order = (rule, 0.0) if (i + r) % 2 == 0 else (0.0, rule)
                for share in order:
                    wall, added[share] = _calibrate(path, share)
                    times[share].append(wall)
            a, b = float(np.median(times[rule])), float(np.median(times[0.0]))
            with_s.append(a)
            without_s.append(b)
            if added[rule] != added[0.0]:
                differ.append(case.name)
            print(
                f"| {case.name} | {case.trajectory['kind']} | {a:.2f} | {b:.2f} | {a / b:.2f} | "
                f"{', '.join(added[rule]) or 'none'} | {', '.join(added[0.0]) or 'none'} |",
                flush=True,
            )
    ratios = np.array(with_s) / np.array(without_s)
    print(
        f"\nwith / without: summed {sum(with_s):.1f} s / {sum(without_s):.1f} s = "
        f"{sum(with_s) / sum(without_s):.2f}; per run median {np.median(ratios):.2f}, "
        f"max {ratios.max():.2f}"
    )
    print(f"runs whose added effects differ: {len(differ)} of {len(cases)} ({', '.join(differ) or 'none'})")


if __name__ == "__main__":
    main()

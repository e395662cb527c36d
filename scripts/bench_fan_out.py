"""Encoder-only calibrations with their independent fits side by side against one at a
time, in one run.

`rosdrill.identify.encoder_calibration` fits a round's candidates, and the candidates it
fits afresh, in forked worker processes (`rosdrill.scale.workers.fan_out`): each of
those fits starts from window states it is given, not from those the fit before it left,
so the result is the same either way. The reference is the same calibration with every
fit in this process, one after another (what it did before).

For each case of a frozen encoder family (``--cases``; by default the nineteenth
family's four runs that took over 2 minutes), it runs ``rosdrill.identify.calibrate``
both ways, alternating which goes first, and prints each wall time, their ratio, and
whether the two reports agree: the fitted parameters, the effects added, every step's
held-out rms and the closed loop's errors, compared exactly.

    python scripts/bench_fan_out.py [--family encoder_heldout19] [--cases a,b]
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

SLOW = "asymmetric_friction-1,cogging_torque-1,input_delay-1,command_saturation-1"


def _serial(tasks: Sequence[Callable[[], Any]], workers: int | None = None) -> list[Any]:
    return [task() for task in tasks]


def _report(r: Any) -> str:
    e = r.encoder_only
    return json.dumps(
        {
            "parameters": {k: float(v) for k, v in r.parameters.items()},
            "added": r.effects_added,
            "steps": e["steps"],
            "after": e["after"],
            "closed_loop": r.sim_error_closed_loop,
        },
        sort_keys=True,
        default=str,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--family", default="encoder_heldout19")
    ap.add_argument("--cases", default=SLOW)
    args = ap.parse_args()
    import rosdrill.identify.encoder_calibration as ec
    from rosdrill.identify.benchsim import run_case
    from rosdrill.identify.calibration import calibrate
    from rosdrill.identify.families import load_family
    from rosdrill.sim.plant import available_threads

    fanned = ec.fan_out
    cases = {c.name: c for c in load_family(args.family)}
    names = args.cases.split(",")
    print(
        f"{args.family}, {available_threads()} threads; wall s: one at a time | side by side | ratio | same"
    )
    ratios = []
    with tempfile.TemporaryDirectory() as root:
        for i, name in enumerate(names):
            stem = Path(root) / name
            run_case(cases[name]).save(stem)
            walls, reports = {}, {}
            for way in ("serial", "fanned") if i % 2 == 0 else ("fanned", "serial"):
                ec.fan_out = _serial if way == "serial" else fanned
                t0 = time.perf_counter()
                r = calibrate(stem.with_suffix(".csv"))
                walls[way] = time.perf_counter() - t0
                reports[way] = _report(r)
            ec.fan_out = fanned
            ratio = walls["serial"] / walls["fanned"]
            ratios.append(ratio)
            same = reports["serial"] == reports["fanned"]
            print(f"{name:28s} {walls['serial']:7.1f} | {walls['fanned']:7.1f} | {ratio:5.2f} | {same}")
            if not same:  # where they part: the first differing entry of each report
                a, b = json.loads(reports["serial"]), json.loads(reports["fanned"])
                for key in a:
                    if a[key] != b[key]:
                        print(f"  {key}: one at a time {a[key]}\n  {key}: side by side {b[key]}")
    print(f"ratio, median of {len(ratios)}: {statistics.median(ratios):.2f}")


if __name__ == "__main__":
    main()

"""Does each effect the IDIM selection adds to a step-and-hold run earn its place by
output error?

For each run of a family (the runs `scripts/calibration_cases.py --out DIR` wrote) of one
trajectory kind that gets an effect: `calibrate` as the CLI does (simulation and
refinement), then the nominal structure refined the same way (from the nominal IDIM
fit) and, where two or more effects were added, the structure less each one (from the
calibrated values less that effect's block), each with its held-out shooting error
after `refine`. The full structure's refined held-out error is read from the
refinement's reason (it is refined whether kept or not). One JSON row per run on
stdout; README ("What falls short", issue 12: "Tried and not kept: each effect added to
a step-and-hold run checked by output error") counts them.

Usage:
    python scripts/calibration_cases.py --family heldout42 --out runs42 --json h42.json
    OMP_NUM_THREADS=1 python scripts/dither_effect_check.py heldout42 runs42 > check42.jsonl
"""

from __future__ import annotations

import argparse
import json
import re
import time
from pathlib import Path
from typing import Any

from rosdrill.identify import refine as R
from rosdrill.identify.calibration import CalibrationResult, calibrate

ROOT = Path(__file__).resolve().parent.parent


def _position(errors: dict[str, Any] | None) -> float | None:
    return None if not errors else round(float(errors["position_error_pct"]), 5)


def refined_error(r: CalibrationResult, params: dict[str, float], structure: list[str]) -> dict[str, Any]:
    """The held-out shooting error of ``structure`` with ``params``, before and after `refine`."""
    model = R.simulation_model(r, params, structure, "a structure checked")
    before = R.sim_errors(r, model, r.validate, closed_loop=False, parts=("held_out",))
    refined, info = R.refine(r, model)
    after = R.sim_errors(r, refined, r.validate, closed_loop=False, parts=("held_out",))
    return {
        "unrefined": _position(before["held_out"]),
        "refined": _position(after["held_out"]),
        "est_after": info.shooting_error_estimation_after,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("family", help="a frozen family name (tests/families/NAME.json)")
    ap.add_argument("runs", help="the directory the family's runs were written to")
    ap.add_argument("--kind", default="step-hold", help="trajectory kind (default step-hold)")
    ap.add_argument("--only", help="cases whose name contains this")
    args = ap.parse_args()
    cases = json.loads((ROOT / "tests" / "families" / f"{args.family}.json").read_text())
    picked = [c for c in cases if c["trajectory"]["kind"] == args.kind and (args.only or "") in c["name"]]
    for c in picked:
        t0 = time.perf_counter()
        r = calibrate(Path(args.runs) / f"{c['name']}.csv")
        if not r.effects_added:
            continue
        ref = r.refinement or {}
        m = re.search(r"-> ([0-9.]+) % \(refined\)", ref.get("reason") or "")
        row: dict[str, Any] = {
            "fam": args.family,
            "case": c["name"],
            "controller": c["controller"],
            "truth": list(c["hidden"]) + ([c["outside"]] if c.get("outside") else []),
            "added": r.effects_added,
            "before": _position(r.sim_error_before),
            "after": _position(r.sim_error_after),
            "kept": ref.get("kept"),
            "full_refined": float(m.group(1)) if m else None,
            "reason": ref.get("reason"),
            "nominal": refined_error(r, R.nominal_parameters(r), list(r.nominal)),
        }
        if len(r.effects_added) >= 2:
            full = list(dict.fromkeys([*r.nominal, *r.effects_added]))
            for e in r.effects_added:
                row["less_" + e] = refined_error(r, r.parameters, [s for s in full if s != e])
        row["wall_s"] = round(time.perf_counter() - t0, 1)
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()

"""Scoring a calibration against the bench case it came from (issue 12's targets).

- an effect is **named** when the calibration added it, or when the report names it
  as a look-alike of an effect it added (one of the ``look_alike`` sentences holds
  both names);
- an added effect is **spurious** when the case does not hold it and the report does
  not name it as a look-alike of one the case holds;
- a run with an effect **outside** the library must report unexplained structure and
  add at most one effect;
- the **inertia error** is that of the fitted inertia against the plant's, where the
  plant's effects are all in the library;
- the **torque error ratio** compares the held-out error after fitting with the error
  of the same plant without its effects (its "twin", calibrated with the nominal model).
"""

from __future__ import annotations

import math
from typing import Any

from rosdrill.identify.benchsim import BenchCase

__all__ = ["score", "summarise"]


def _mentions(report: dict[str, Any], a: str, b: str) -> bool:
    return any(a in s and b in s for s in report.get("look_alike", []))


def score(case: BenchCase, report: dict[str, Any], clean_error: float | None = None) -> dict[str, Any]:
    """How the calibration of ``case`` did (a row of the family table)."""
    truth = set(case.effects)
    added = list(report["effects_added"])
    named = {e: e in added or any(_mentions(report, e, a) for a in added) for e in sorted(truth)}
    spurious = [a for a in added if a not in truth and not any(_mentions(report, a, e) for e in truth)]
    inertia = report["parameters"].get("inertia_kg_m2")
    in_library = case.outside is None
    inertia_err = (
        100.0 * (inertia / case.inertia_kg_m2 - 1.0) if inertia is not None and in_library else math.nan
    )
    ratio = (
        report["error_after"] / clean_error if clean_error and clean_error > 0 and in_library else math.nan
    )
    return {
        "case": case.name,
        "group": "outside" if case.outside else {0: "clean", 1: "one"}.get(len(truth), "two"),
        "trajectory": case.trajectory["kind"],
        "controller": case.controller,
        "truth": sorted(truth) + ([case.outside] if case.outside else []),
        "added": added,
        "named": named,
        "all_named": all(named.values()),
        "spurious": spurious,
        "unexplained": report.get("unexplained") is not None,
        "inertia_error_pct": inertia_err,
        "error_before": report["error_before"],
        "error_after": report["error_after"],
        "clean_error": clean_error,
        "error_ratio": ratio,
    }


def _share(rows: list[dict[str, Any]], test: Any) -> tuple[int, int]:
    return sum(1 for r in rows if test(r)), len(rows)


def summarise(rows: list[dict[str, Any]]) -> list[tuple[str, int, int, str]]:
    """(target, passed, of, the target's threshold) for each of issue 12's targets.

    The torque ratio is left out where no row has one (runs without clean twins,
    ``--no-twins``): not measured is not a miss. A row without one among rows with one
    (its twin refused) counts as a miss."""
    g = {k: [r for r in rows if r["group"] == k] for k in ("clean", "one", "two", "outside")}
    lib = [r for r in rows if r["group"] != "outside"]
    out = [
        ("clean: nothing added", *_share(g["clean"], lambda r: not r["added"]), ">= 95 %"),
        ("one effect: named", *_share(g["one"], lambda r: r["all_named"]), ">= 90 %"),
        ("one effect: no spurious effect", *_share(g["one"], lambda r: not r["spurious"]), ">= 90 %"),
        ("one effect: at most one spurious", *_share(g["one"], lambda r: len(r["spurious"]) <= 1), "100 %"),
        ("two effects: both named", *_share(g["two"], lambda r: r["all_named"]), ">= 80 %"),
        (
            "outside: unexplained, <= 1 added",
            *_share(g["outside"], lambda r: r["unexplained"] and len(r["added"]) <= 1),
            "100 %",
        ),
        ("inertia within 5 %", *_share(lib, lambda r: abs(r["inertia_error_pct"]) <= 5.0), "100 %"),
        (
            "torque error <= 1.5 x clean twin",
            *_share(lib, lambda r: not math.isnan(r["error_ratio"]) and r["error_ratio"] <= 1.5),
            "100 %",
        ),
    ]
    if not any(not math.isnan(r["error_ratio"]) for r in lib):
        out = out[:-1]
    return out

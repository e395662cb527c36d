"""Would a higher relative margin on runs in dither separate true from spurious effects?

Reads the rows `scripts/calibration_cases.py --json` writes (each with its steps, the
relative drop of every added effect, and the run's share of samples in dither) and, over
the runs with at least ``--share`` of their samples in dither, counts the effects added
that the plant has (named, look-alikes included) and those it does not (spurious), by
the relative drop that added them, and for each margin how many of each it would have
kept out. A first-order count: an effect kept out can let another in, which only a
rerun shows.

Usage:
    python scripts/calibration_cases.py --family heldout5 --kind step-hold --no-twins --json h5.json
    python scripts/dither_margins.py h5.json [more.json ...] [--share 0.9]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

EDGES = (0.0, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 1.01)
MARGINS = (0.2, 0.3, 0.4, 0.5, 0.6)


def additions(rows: list[dict[str, Any]], share: float) -> tuple[list[float], list[float], int]:
    """(relative drops of the true additions, of the spurious ones, runs counted)."""
    true, spurious, runs = [], [], 0
    for r in rows:
        if "refused" in r or r.get("dither_share") is None or r["dither_share"] < share:
            continue
        runs += 1
        for effect, action, drop, _ in r["steps"]:
            if action == "added" and drop is not None:
                (spurious if effect in r["spurious"] else true).append(float(drop))
    return true, spurious, runs


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("rows", nargs="+", help="JSON files of calibration_cases.py rows")
    ap.add_argument("--share", type=float, default=0.9, help="runs with at least this share in dither")
    args = ap.parse_args()
    rows: list[dict[str, Any]] = []
    for path in args.rows:
        rows += json.loads(Path(path).read_text())
    true, spurious, runs = additions(rows, args.share)
    print(f"{runs} runs with at least {args.share:g} of their samples in dither")
    print("\n| relative drop | true effects added | spurious effects added |\n|---|---|---|")
    for lo, hi in zip(EDGES[:-1], EDGES[1:], strict=True):
        t = sum(lo <= d < hi for d in true)
        s = sum(lo <= d < hi for d in spurious)
        print(f"| {lo:.1f} to {min(hi, 1.0):.1f} | {t} | {s} |")
    print(f"| all | {len(true)} | {len(spurious)} |")
    print("\n| margin | true effects kept out | spurious effects kept out |\n|---|---|---|")
    for m in MARGINS:
        print(f"| {m:.1f} | {sum(d < m for d in true)} | {sum(d < m for d in spurious)} |")


if __name__ == "__main__":
    main()

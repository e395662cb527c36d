"""A run compared with a golden file: write it once, compare every later run against it.

    python scripts/examples/golden_compare.py [--out DIR]

In a pytest test the same call finds ``golden/`` beside the test file and
``pytest --rosdrill-update-golden`` writes it; here the directory is given.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import rosdrill
from rosdrill.testing import assert_matches_golden


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=Path("."))
    args = ap.parse_args()
    case = {"encoder.offset_angle_deg": 0.03, "loop.duration_s": 0.1}
    path = assert_matches_golden(rosdrill.run(**case), "pid_003", directory=args.out, update=True)
    print(f"wrote the golden run {path}")
    assert_matches_golden(rosdrill.run(**case), "pid_003", position_tol_rad=1e-12, directory=args.out)
    print("the same configuration reproduces it (angles within 1e-12 rad, counts exactly)")
    try:
        changed = {**case, "encoder.offset_angle_deg": 0.031}
        assert_matches_golden(rosdrill.run(**changed), "pid_003", position_tol_rad=1e-12, directory=args.out)
    except AssertionError as exc:
        print(f"another offset angle does not: {exc}")
    else:
        raise SystemExit("a different run matched the golden file")


if __name__ == "__main__":
    main()

"""Offset sweep with a plot: 16 drills at once, stroke and bias error against the offset angle.

python scripts/examples/offset_sweep.py [--out DIR]
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import rosdrill
from rosdrill.testing import offsets


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=Path("."))
    args = ap.parse_args()

    runs = rosdrill.run_many(offsets(16, seed=0), **{"controller.name": "pid"})
    delta = runs[0].resolution_rad
    a = [r.offset_angle_rad / delta for r in runs]
    stroke = [math.degrees(r.outcome.a12_rad) for r in runs]
    eb = [r.outcome.bias_error_rad / delta for r in runs]
    for x, s, e, r in zip(a, stroke, eb, runs, strict=True):
        print(
            f"a = {x:.3f} Δ: A12 {s:.4f} deg, E_b {e:+.4f} Δ, "
            f"symmetric {100 * r.outcome.symmetric_fraction:.0f} %"
        )

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(6, 5))
    ax1.plot(a, stroke, "o-")
    ax1.axhline(math.degrees(runs[0].desired_a12_rad), color="k", lw=0.8, label="desired 2 A_d")
    ax1.set_ylabel("true stroke A12 (deg)")
    ax1.legend()
    ax2.plot(a, eb, "o-")
    ax2.set_ylabel("bias error E_b (Δ)")
    ax2.set_xlabel("offset angle a (Δ)")
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "offset_sweep.png"
    fig.savefig(path, dpi=100, bbox_inches="tight")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()

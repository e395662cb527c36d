"""A controller of your own in the loop: a proportional law with feed-forward.

    python scripts/examples/custom_controller.py [--out DIR]

Any object with ``reset(context)`` and ``step(time_s, measured_angle_rad,
reference_rad, edges) -> command_V`` is a controller (`rosdrill.sim.control.Controller`);
register it under the ``rosdrill.controllers`` entry point to use it by name in TOML.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import rosdrill
from rosdrill.sim.control import LoopContext


class FeedForwardP:
    """u = kp (theta_d - theta_enc) + the open-loop command for the reference."""

    def __init__(
        self, kp_V_per_rad: float = 150.0, inertia_kg_m2: float = 1.2e-6, kt_Nm_per_V: float = 0.012
    ):
        self.kp = kp_V_per_rad
        self.j, self.kt = inertia_kg_m2, kt_Nm_per_V

    def reset(self, context: LoopContext) -> None:
        self.limit = context.command_limit_V
        self.w = 2 * math.pi * context.reference_frequency_hz
        self.amp = context.reference_amplitude_rad

    def step(self, time_s: float, measured_angle_rad: float, reference_rad: float, edges: object) -> float:
        ff = -self.j * self.w**2 * self.amp * math.sin(self.w * time_s) / self.kt  # J theta_d'' / kt
        u = self.kp * (reference_rad - measured_angle_rad) + ff
        return max(-self.limit, min(self.limit, u))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=Path("."))
    args = ap.parse_args()
    run = rosdrill.run(controller=FeedForwardP(), **{"encoder.offset_angle_deg": 0.03})
    o = run.outcome
    print(
        f"FeedForwardP: A12 {math.degrees(o.a12_rad):.4f} deg "
        f"(desired {math.degrees(run.desired_a12_rad):.4f}), "
        f"reading {o.a_enc_counts} steps, symmetric {100 * o.symmetric_fraction:.0f} %, "
        f"command peak {o.command_peak_V:.2f} V"
    )
    files = run.save(args.out, "feedforward_p")
    print("wrote " + ", ".join(str(p) for p in files))


if __name__ == "__main__":
    main()

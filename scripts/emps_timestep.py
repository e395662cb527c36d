"""The EMPS asset's timestep and integrator, chosen from measurements.

Replays both EMPS runs in closed loop (the published cascade, the published IDIM-LS
parameters) with each integrator and timestep, the friction constraint's time
constant kept at 2 x timestep, and prints every error beside the 1e-5 s RK4
reference, with the wall time. The asset uses the cheapest setting whose errors all
lie within 0.2 % (relative) of the reference.

    python scripts/emps_timestep.py [--quick]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import mujoco

from rosdrill.config import load_config
from rosdrill.identify.replay import load_replay_run, model_from_config, replay
from rosdrill.sim.plant import asset_path

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "emps"
KEYS = ("position_error_pct", "velocity_error_pct", "acceleration_error_pct", "torque_error_pct")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="skip the 1e-5 s reference (takes 40 s a run)")
    args = ap.parse_args()
    settings = [("RK4", 1e-5), ("RK4", 1e-4), ("RK4", 2e-4), ("RK4", 5e-4), ("RK4", 1e-3), ("Euler", 5e-4)]
    if args.quick:
        settings = settings[1:]
    base = model_from_config(load_config(asset_path("emps/emps.toml")), "assets/emps/emps.toml")
    for name in ("DATA_EMPS.mat", "DATA_EMPS_PULSES.mat"):
        run = load_replay_run(DATA / name)
        ref = None
        print(f"\n{name}: closed-loop replay errors (%), relative change from the first row")
        print("integrator  timestep   position   velocity   acceleration   force    wall")
        for integrator, h in settings:
            model = model_from_config(load_config(asset_path("emps/emps.toml")), "study")
            model.spec = base.spec.copy()
            model.spec.option.timestep = h
            model.spec.option.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{integrator.upper()}")
            model.spec.joint("axis").solref_friction = [2 * h, 1.0]
            t0 = time.perf_counter()
            e = replay(run, model, "closed-loop").errors
            wall = time.perf_counter() - t0
            values = [float(e[k] or 0.0) for k in KEYS]
            ref = ref or values
            rel = max(abs(v / r - 1) for v, r in zip(values, ref, strict=True))
            cells = "  ".join(f"{v:9.5f}" for v in values)
            print(f"{integrator:<10}  {h:8.0e}  {cells}  {wall:5.1f} s   (max change {100 * rel:.2f} %)")


if __name__ == "__main__":
    main()

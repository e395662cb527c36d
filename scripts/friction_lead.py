"""What the friction's early reversal in the simulator does to a calibration, on clean runs.

    python scripts/friction_lead.py                                  # heldout35's clean runs
    python scripts/friction_lead.py --family heldout36 --cases clean-0 clean-3 --steps 2.5e-5 5e-6

MuJoCo's friction constraint takes the sign of the end-of-step velocity, so the Coulomb
torque changes sign about one physics step early at each turnaround (the asset's
README, "Integrator, timestep, solver"). The stroke checks of `timestep_study.py` pass
at 2.5e-5 s; this script measures what the early reversal does to the IDIM of issue 12.

For each clean case of a family (noise off) and each physics step (RK4, friction solref
2 h: `rosdrill.sim.plant.physics_variant`):

- the bench run at that step (`run_case(model=...)`);
- the exact held-input solution for the same run's command (J, b, Fc with stick, closed
  form per interval: `rosdrill.analysis.exact.zoh_coulomb_response`; no MuJoCo), in
  place of its angle;
- the IDIM on each (`Calibrator`, an input delay as its only candidate): the held-out
  torque error, the delay it fits where it adds one, the viscous friction against the
  truth.

Output: one row per case and step, side by side, and the wall seconds of each run.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rosdrill.analysis.exact import zoh_coulomb_response  # noqa: E402
from rosdrill.identify.benchsim import BenchCase, check_physics_step, run_case  # noqa: E402
from rosdrill.identify.calibration import Calibrator  # noqa: E402
from rosdrill.identify.families import load_family  # noqa: E402
from rosdrill.identify.signals import load_dataset  # noqa: E402
from rosdrill.io.errors import InputError  # noqa: E402
from rosdrill.sim.plant import physics_variant  # noqa: E402


def idim(path: Path) -> dict[str, float | None]:
    r = Calibrator(candidates=["input_delay"]).fit(load_dataset(path)).result_
    return {
        "error_pct": r.error_after,
        "delay_us": 1e6 * r.nonlinear["input_delay"] if "input_delay" in r.effects_added else None,
        "viscous": r.parameters["viscous_Nm_s_per_rad"],
    }


def one(case: BenchCase, step_s: float, root: Path) -> dict[str, object]:
    case = dataclasses.replace(case, noise_rad=0.0, name=f"{case.name}.{step_s:g}")
    t0 = time.perf_counter()
    rec = run_case(case, model=physics_variant(step_s))
    wall = time.perf_counter() - t0
    rec.save(root / case.name)
    sim = idim(root / f"{case.name}.csv")
    exact = zoh_coulomb_response(
        rec.command_V,
        rec.sample_period_s,
        case.inertia_kg_m2,
        case.viscous_Nm_s_per_rad,
        case.coulomb_Nm,
        case.torque_per_volt_Nm_per_V,
    )[:-1]
    assert rec.angle_ref_rad is not None
    lead = float(max(abs(rec.angle_ref_rad - exact))) / (2 * math.pi / 4000)
    rec.angle_ref_rad = exact
    rec.save(root / f"{case.name}.exact")
    ref = idim(root / f"{case.name}.exact.csv")
    return {"case": case, "step": step_s, "wall": wall, "sim": sim, "exact": ref, "drift": lead}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--family", default="heldout35")
    ap.add_argument("--cases", nargs="*", help="case names (default: the family's clean runs)")
    ap.add_argument("--steps", nargs="*", type=float, default=[2.5e-5, 5e-6])
    args = ap.parse_args(argv)
    try:
        try:
            family = load_family(args.family)
        except OSError:
            raise InputError("--family", "a name in tests/families or a path to one", args.family) from None
        cases = [c for c in family if (c.name in args.cases if args.cases else not c.hidden)]
        cases = [c for c in cases if c.outside is None]
        if not cases:
            raise InputError("--cases", "names of the family's cases without an outside effect", args.cases)
        for s in args.steps:
            check_physics_step(s, "--steps")
    except InputError as exc:
        print(f"friction_lead: {exc}", file=sys.stderr)
        return 2
    print(
        "| case | trajectory, controller | step | IDIM error: MuJoCo / exact | delay fitted: MuJoCo / exact "
        "| viscous / truth: MuJoCo / exact | sim s |"
    )
    print("|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for case in cases:
            for step in args.steps:
                r = one(case, step, Path(tmp))
                s, e = r["sim"], r["exact"]
                assert isinstance(s, dict) and isinstance(e, dict)

                def delay(x: dict[str, float | None]) -> str:
                    return "none" if x["delay_us"] is None else f"{x['delay_us']:.1f} µs"

                tv = case.viscous_Nm_s_per_rad
                print(
                    f"| {case.name} | {case.trajectory['kind']}, {case.controller} | {step:g} s | "
                    f"{s['error_pct']:.3f} % / {e['error_pct']:.3f} % | {delay(s)} / {delay(e)} | "
                    f"{s['viscous'] / tv:.2f} / {e['viscous'] / tv:.2f} | {r['wall']:.1f} |",
                    flush=True,
                )
    return 0


if __name__ == "__main__":
    sys.exit(main())

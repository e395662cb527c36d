"""How the EMPS output-error refinement depends on the windows it fits.

Calibrates DATA_EMPS.mat (held out: DATA_EMPS_PULSES.mat) by IDIM, then refines the
chosen structure by the multiple-shooting error on different window choices, and
prints each refined model's closed-loop errors on both runs beside the published
IDIM-LS model's in the same simulator (`assets/emps/emps.toml`). The first row of
choices is the default (`rosdrill.identify.refine.REFINE_SAMPLES` samples in windows
of `WINDOW_S`).

    python scripts/emps_refine_windows.py            # about 5 minutes on 2 cores
"""

from __future__ import annotations

import time
from pathlib import Path

from rosdrill.config import load_config
from rosdrill.identify.calibration import calibrate
from rosdrill.identify.refine import _structure, closed_loop_errors, refine, simulation_model
from rosdrill.identify.replay import load_replay_run, model_from_config, replay
from rosdrill.sim.plant import asset_path

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "emps"
LABELS = {"position_error_pct": "position", "velocity_error_pct": "velocity", "torque_error_pct": "force"}
KEYS = tuple(LABELS)
#: (window length s, samples fitted): the default first
CHOICES = [(1.0, 4800), (1.0, 8000), (1.0, 12000), (0.5, 4800), (0.25, 4800)]


def _cells(errors: dict[str, float | None]) -> str:
    return "  ".join(f"{float(errors[k] or 0.0):8.5f}" for k in KEYS)


def main() -> None:
    est, val = DATA / "DATA_EMPS.mat", DATA / "DATA_EMPS_PULSES.mat"
    published = model_from_config(load_config(asset_path("emps/emps.toml")), "assets/emps/emps.toml")
    ref = {p: replay(load_replay_run(p), published, "closed-loop").errors for p in (est, val)}
    res = calibrate(est, validate=val, simulate=False)
    structure = _structure(res, True)
    idim = simulation_model(res, res.parameters, structure, "the calibrated IDIM fit")
    print("closed-loop errors (%): position, velocity, force; estimation run | validation run")
    print(f"{'published IDIM-LS model':<34} {_cells(ref[est])} | {_cells(ref[val])}")
    rows = [("IDIM values (no refinement)", idim, 0.0, "-")]
    for window_s, samples in CHOICES:
        t0 = time.perf_counter()
        model, info = refine(res, idim, window_s=window_s, samples=samples)
        mass = info.after.get("plant.inertia_kg_m2", float("nan"))
        rows.append(
            (f"{info.windows} windows of {window_s:g} s", model, time.perf_counter() - t0, f"M {mass:.2f} kg")
        )
    for label, model, wall, note in rows:
        cl = closed_loop_errors(res, model, str(val))
        e, v = cl["closed_loop_estimation"], cl["closed_loop_held_out"]
        assert e is not None and v is not None
        worse = [
            f"{run} {LABELS[k]}"
            for run, errs, base in (("estimation", e, ref[est]), ("validation", v, ref[val]))
            for k in KEYS
            if float(errs[k] or 0.0) > float(base[k] or 0.0)
        ]
        verdict = "all at or below" if not worse else "above on " + ", ".join(worse)
        print(f"{label:<34} {_cells(e)} | {_cells(v)}  {note}, {wall:.0f} s; {verdict}")


if __name__ == "__main__":
    main()

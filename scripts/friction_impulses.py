"""The IDIM's friction column against the plant's own friction, measured.

The run is simulated while the plant's velocity is recorded at every control instant
(a wrapper around `Plant.advance`; the run file does not hold it). The command is held
over each control period, so the momentum balance gives the friction the simulator
applied over each period exactly, up to the viscous term's quadrature:

    F_k = kt u_k - J (v_{k+1} - v_k) / T_c - b (v_k + v_{k+1}) / 2.

At each sample instant the IDIM's aligned torque is the mean of the two holds around
it, so the friction there is (F_{k-1} + F_k) / 2. The script then fits the nominal
model the way `rosdrill calibrate` does (`Calibrator._problem`: the bench angle
filtered, rest and unsure-sign samples left out, the interleaved hold-out), three ways:

- ``idim``: the IDIM's own columns (inertia, viscous, Coulomb; on the Stribeck run of
  ``--legacy`` also the Stribeck column at the run's true Stribeck velocity);
- ``impulse``: the friction columns replaced by the plant's friction, decimated the
  same way (one column; its coefficient should be 1);

and prints the held-out torque error of each, with the coefficients over the plant's,
and where the IDIM's law misses the plant's friction: the rms of (F_k minus the law on
the recorded velocities, linear in each period) by speed, decimated, over the rms
torque.

With ``--stuck`` (``--legacy`` only) it also fits the IDIM's own columns with the
target and the friction columns zeroed at the control instants where the plant is stuck
(its speed under a threshold at both ends of the periods around it): there the friction
is the applied torque and the inertial terms vanish, so the filtered equation stays
exact without the friction law. It measures how much of the Stribeck run's gap the
sticks at the reversals hold.

Usage:
    python scripts/friction_impulses.py --legacy [--stuck]    # tests/test_calibration.py's runs
    python scripts/friction_impulses.py --family tuning [--only clean] [--kind step-hold]
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

SPEED_BINS = ((0.0, 1.0), (1.0, 3.0), (3.0, 6.0), (6.0, np.inf))


def _recorded(simulate: Any) -> tuple[Any, np.ndarray]:
    """Run ``simulate()`` and return its record and the plant's velocity at the end of
    every control period (one drill)."""
    from rosdrill.sim.plant import Plant

    ends: list[float] = []
    orig = Plant.advance

    def advance(self: Any, u: Any, n_sub: int, theta: Any, omega: Any, t: float, hook: Any) -> Any:
        out = orig(self, u, n_sub, theta, omega, t, hook)
        ends.append(float(omega[-1, 0]))
        return out

    Plant.advance = advance  # type: ignore[method-assign]
    try:
        rec = simulate()
    finally:
        Plant.advance = orig  # type: ignore[method-assign]
    return rec, np.asarray(ends)


def _measure(
    label: str, stem: str, rec: Any, v_end: np.ndarray, root: Path, law: dict[str, float] | None
) -> None:
    from rosdrill.identify.calibration import Calibrator
    from rosdrill.identify.library import NOMINAL, library
    from rosdrill.identify.signals import load_dataset

    rec.save(root / stem)
    ds = load_dataset(root / f"{stem}.csv")
    prob = Calibrator()._problem(ds, None)[0]
    est = prob.est
    m = rec.model
    j, b, fc = m["inertia_kg_m2"], m["viscous_Nm_s_per_rad"], m["coulomb_Nm"]
    kt, h = ds.torque_per_volt, ds.dt
    v0 = np.concatenate([[0.0], v_end[:-1]])
    friction = kt * np.asarray(ds.command_V) - j * (v_end - v0) / h - b * 0.5 * (v0 + v_end)
    at_instants = 0.5 * (np.concatenate([[friction[0]], friction[:-1]]) + friction)
    lib = library()
    cols: dict[str, np.ndarray] = {}
    for name in NOMINAL:
        cols.update(est.effect_columns(lib[name], None))
    if law is not None:
        cols.update(est.effect_columns(lib["stribeck_friction"], law["stribeck_velocity"]))
    y = est.torque([])
    est_sel, held_sel = prob.est_sel, prob.held_sel

    def fit(x: np.ndarray) -> tuple[np.ndarray, float]:
        c = np.linalg.lstsq(x[est_sel], y[est_sel], rcond=None)[0]
        r = y[held_sel] - x[held_sel] @ c
        return c, float(100 * np.linalg.norm(r) / np.linalg.norm(y[held_sel]))

    names = [k for k in cols if k not in ("qdd", "qd")]
    c_idim, e_idim = fit(np.column_stack([cols["qdd"], cols["qd"], *[cols[k] for k in names]]))
    c_imp, e_imp = fit(np.column_stack([cols["qdd"], cols["qd"], est.dec(at_instants)]))
    # where the law misses the plant: the law on the recorded velocities (linear in a period)
    s = (np.arange(32) + 0.5) / 32
    vv = v0[:, None] * (1 - s) + v_end[:, None] * s
    fs, vs = (law["stribeck"], law["stribeck_velocity"]) if law else (0.0, 1.0)
    pred = np.mean((fc + fs * np.exp(-((vv / vs) ** 2))) * np.sign(vv), axis=1)
    miss = friction - pred
    speed = np.minimum(np.abs(v0), np.abs(v_end))
    norm = float(np.linalg.norm(y[est_sel]))
    shares = []
    for lo, hi in SPEED_BINS:
        part = np.where((speed >= lo) & (speed < hi), miss, 0.0)
        part = 0.5 * (np.concatenate([[part[0]], part[:-1]]) + part)
        shares.append(100 * float(np.linalg.norm(est.dec(part)[est_sel])) / norm)
    print(
        f"| {label} | {e_idim:.3f} % | {c_idim[0] / j:.4f}, {c_idim[2] / fc:.3f} | {e_imp:.3f} % | "
        f"{c_imp[0] / j:.4f}, {c_imp[2]:.4f} | " + " | ".join(f"{x:.3f} %" for x in shares) + " |"
    )


def _stuck(
    label: str, stem: str, rec: Any, v_end: np.ndarray, root: Path, law: dict[str, float] | None
) -> None:
    """The IDIM's columns with the target and friction columns zeroed where the plant is stuck."""
    from rosdrill.identify.calibration import Calibrator
    from rosdrill.identify.library import NOMINAL, library
    from rosdrill.identify.signals import load_dataset

    rec.save(root / stem)
    prob = Calibrator()._problem(load_dataset(root / f"{stem}.csv"), None)[0]
    est, lib = prob.est, library()
    full: dict[str, np.ndarray] = {}
    for name in NOMINAL:
        full.update(lib[name].columns(est.sig, None))
    if law is not None:
        full.update(lib["stribeck_friction"].columns(est.sig, law["stribeck_velocity"]))
    y_full = est.sig.torque_per_volt * est._aligned(est.sig.u)
    v0 = np.concatenate([[0.0], v_end[:-1]])
    y_ref = est.dec(y_full)
    for eps in (0.0, 1e-3, 1e-2, 3e-2, 1e-1):
        moving = (~((np.abs(v0) < eps) & (np.abs(v_end) < eps))).astype(float)
        y = est.dec(y_full * moving)
        x = np.column_stack(
            [est.dec(full["qdd"]), est.dec(full["qd"])]
            + [est.dec(full[k] * moving) for k in full if k not in ("qdd", "qd")]
        )
        c = np.linalg.lstsq(x[prob.est_sel], y[prob.est_sel], rcond=None)[0]
        r = y[prob.held_sel] - x[prob.held_sel] @ c
        err = 100 * float(np.linalg.norm(r) / np.linalg.norm(y_ref[prob.held_sel]))
        print(f"| {label} | {eps:g} rad/s | {100 * (1 - moving.mean()):.2f} % | {err:.3f} % |")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument(
        "--legacy", action="store_true", help="the clean and Stribeck runs of tests/test_calibration.py"
    )
    ap.add_argument("--family", help="a bench family (name or JSON file): the clean twins of its runs")
    ap.add_argument("--kind", default="step-hold", help="trajectory kind of the family's runs to take")
    ap.add_argument("--only", help="cases whose name contains this")
    ap.add_argument("--stuck", action="store_true", help="with --legacy: the stuck instants taken out")
    args = ap.parse_args()
    root = Path(tempfile.mkdtemp())
    if args.legacy and args.stuck:
        from rosdrill.identify.bench import bench_run, draw_hidden

        print("| run | stuck below | instants stuck | IDIM held-out error |\n|---|---|---|---|")
        for name in ("none", "stribeck_friction"):
            hidden = {} if name == "none" else {name: draw_hidden(name, np.random.default_rng(11))}
            rec, v_end = _recorded(lambda h=hidden: bench_run(h, seed=4))
            _stuck(f"legacy {name}", f"legacy-{name}", rec, v_end, root, hidden.get("stribeck_friction"))
        return
    print(
        "| run | IDIM held-out error | IDIM inertia, Coulomb / plant | with the plant's friction: error | "
        "inertia / plant, friction coefficient | law missed, |v| < 1 | 1-3 | 3-6 | > 6 rad/s |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    if args.legacy:
        from rosdrill.identify.bench import bench_run, draw_hidden

        for name in ("none", "stribeck_friction"):
            hidden = {} if name == "none" else {name: draw_hidden(name, np.random.default_rng(11))}
            rec, v_end = _recorded(lambda h=hidden: bench_run(h, seed=4))
            _measure(f"legacy {name}", f"legacy-{name}", rec, v_end, root, hidden.get("stribeck_friction"))
    if args.family:
        from rosdrill.identify.benchsim import run_case
        from rosdrill.identify.families import load_family

        for case in load_family(args.family):
            kind = case.as_dict()["trajectory"]["kind"]
            if kind != args.kind or case.outside is not None or (args.only and args.only not in case.name):
                continue
            twin = dataclasses.replace(case, hidden={}, windows_s={}, saturation_share=None)
            # the twin has no effects, so `run_case` simulates it once: the velocities recorded
            rec, v_end = _recorded(lambda c=twin: run_case(c))
            _measure(f"{case.name}.twin ({twin.controller})", f"{case.name}.twin", rec, v_end, root, None)


if __name__ == "__main__":
    main()

"""Why the IDIM misses friction near rest on step-and-hold runs: a diagnosis, measured.

For every step-and-hold case of the given bench families, the case's clean twin (the
same plant, loop and noise without its effects) is simulated and the IDIM's nominal fit
(inertia, viscous, Coulomb) is compared with the plant's true values, four ways:

- ``pipeline``: the IDIM as `rosdrill calibrate` runs it (`Calibrator._problem`: the
  bench angle filtered, rest and unsure-sign samples left out, interleaved hold-out);
- ``exact``: the same twin without sensor noise, every regressor exact: interval-mean
  velocity and its difference (the command is held over each sample, so
  J (v[k+1] - v[k]) / dt = kt (u[k] + u[k+1]) / 2 - b v - f holds up to the friction),
  through the IDIM's decimation filter, samples within 5 % of rest left out;
- ``swap``: the IDIM on the noise-free run, with its own columns, then with its friction
  column replaced by the (decimated) sign of the exact velocity;
- ``reversals``: in the exact signals, the share of moving samples whose friction
  (kt u - J a - b v) is not F_c sign(v) within 20 %, and how many of those sit at a
  sign change of the velocity (a loop that chatters reverses the drill within a burst).

Where ``--stribeck`` is given, the step-and-hold runs with a hidden Stribeck curve are
listed too, with the static friction their rest phases show (the largest applied
torque inside each rest phase, 1 ms after it starts and 0.25 ms before it ends; the
median over phases), against the nominal fit's Coulomb level, beside the clean twins'.

Usage:
    python scripts/step_hold_friction.py --family tuning,heldout8 [--stribeck]
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from scipy.ndimage import binary_erosion

F64 = Any


def _case_kind(case: Any) -> str:
    return str(case.as_dict()["trajectory"]["kind"])


def _twin(case: Any) -> Any:
    return dataclasses.replace(case, hidden={}, windows_s={}, saturation_share=None)


def _pipeline_fit(case: Any, root: Path) -> tuple[Any, Any] | None:
    """The nominal IDIM fit as calibrate makes it, and its problem (None: too little motion)."""
    from rosdrill.identify.benchsim import run_case
    from rosdrill.identify.calibration import Calibrator, TooLittleMotion
    from rosdrill.identify.library import NOMINAL, library
    from rosdrill.identify.signals import load_dataset

    stem = root / case.name
    run_case(case).save(stem)
    ds = load_dataset(Path(f"{stem}.csv"))
    try:
        prob = Calibrator()._problem(ds, None)[0]
    except TooLittleMotion:
        return None
    lib = library()
    return prob.fit([lib[n] for n in NOMINAL]), prob


def _exact(case: Any, root: Path) -> dict[str, float]:
    """The nominal regression on exact, noise-free signals, and the IDIM's own on the
    noise-free run with its friction column swapped for the sign of the exact velocity
    (see the module)."""
    from rosdrill.identify.benchsim import run_case
    from rosdrill.identify.calibration import Calibrator
    from rosdrill.identify.library import NOMINAL, library
    from rosdrill.identify.signals import load_dataset, zero_phase_decimation_filter

    quiet = dataclasses.replace(case, noise_rad=0.0, name=f"{case.name}.quiet")
    rec = run_case(quiet)
    rec.save(root / quiet.name)
    th = np.asarray(rec.angle_ref_rad, dtype=float)
    u = np.asarray(rec.command_V, dtype=float)
    dt = rec.sample_period_s
    j, b, fc, kt = (
        case.inertia_kg_m2,
        case.viscous_Nm_s_per_rad,
        case.coulomb_Nm,
        case.torque_per_volt_Nm_per_V,
    )
    v = np.diff(th) / dt
    a = np.diff(v) / dt
    tau = kt * 0.5 * (u[:-2] + u[1:-1])
    vm = 0.5 * (v[:-1] + v[1:])
    scale = float(np.percentile(np.abs(vm), 99)) or 1.0
    moving = binary_erosion(np.abs(vm) > 0.01 * scale, iterations=3)
    q = 10

    def dec(x: F64) -> F64:
        return zero_phase_decimation_filter(x, q)[::q][50:-50]

    x = np.column_stack([dec(a), dec(vm), dec(np.sign(vm) * moving)])
    keep = dec((~moving).astype(float)) < 0.05
    coef = np.linalg.lstsq(x[keep], dec(tau)[keep], rcond=None)[0]
    friction = tau - j * a - b * vm
    off = moving & (np.abs(friction - fc * np.sign(vm)) > 0.2 * fc)
    flip = np.r_[False, np.sign(vm[1:]) != np.sign(vm[:-1])]
    near_flip = flip | np.roll(flip, 1) | np.roll(flip, -1)
    prob = Calibrator()._problem(load_dataset(Path(f"{root / quiet.name}.csv")), None)[0]
    est, sel = prob.est, prob.est_sel
    lib = library()
    cols: dict[str, F64] = {}
    for name in NOMINAL:
        cols.update(est.effect_columns(lib[name], None))
    y = est.torque([])[sel]
    exact_sign = np.zeros(len(th))
    exact_sign[1:-1] = np.sign(vm)
    swapped: dict[str, float] = {}
    for label, sign in (("idim", cols["sign_qd"]), ("swap", est.dec(exact_sign))):
        x_i = np.column_stack([cols["qdd"], cols["qd"], sign])[sel]
        c_i = np.linalg.lstsq(x_i, y, rcond=None)[0]
        swapped[f"{label}_coulomb"] = float(c_i[2] / fc)
        swapped[f"{label}_inertia"] = float(c_i[0] / j)
        swapped[f"{label}_error"] = float(100 * np.linalg.norm(y - x_i @ c_i) / np.linalg.norm(y))
    return {
        **swapped,
        "inertia": float(coef[0] / j),
        "viscous": float(coef[1] / b) if b else float("nan"),
        "coulomb": float(coef[2] / fc),
        "off_share": float(off.sum() / max(moving.sum(), 1)),
        "off_at_flip": float((off & near_flip).sum() / max(off.sum(), 1)),
    }


def _static_over_coulomb(prob: Any, coulomb: float) -> float:
    """Median over rest phases of the largest applied torque inside each, over the fit's Coulomb."""
    est = prob.est
    sig = est.sig
    speed = np.abs(sig.qd if sig.qd_nonlinear is None else sig.qd_nonlinear)
    slow = speed < est.rest_speed()
    edges = np.diff(np.concatenate([[0], slow.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    tau = sig.torque_per_volt * est._aligned(sig.u)
    lead, trim, least = (int(round(s / est.ds.dt)) for s in (1e-3, 0.25e-3, 2e-3))
    peaks = [
        float(np.max(np.abs(tau[a + lead : b - trim])))
        for a, b in zip(starts, ends, strict=True)
        if b - a >= lead + trim + least and b < len(tau) - 1
    ]
    return float(np.median(peaks)) / coulomb if peaks and coulomb > 0 else float("nan")


def main() -> None:
    from rosdrill.identify.families import load_family

    ap = argparse.ArgumentParser()
    ap.add_argument("--family", default="tuning", help="comma-separated bench families")
    ap.add_argument("--stribeck", action="store_true", help="also the step-and-hold Stribeck runs")
    args = ap.parse_args()
    root = Path(tempfile.mkdtemp())
    rows: list[dict[str, Any]] = []
    print(
        "| case (clean twin) | controller | pipeline: inertia, Coulomb / true | held-out error | "
        "exact: inertia, viscous, Coulomb / true | noise-free IDIM: Coulomb / true, error | "
        "the same with the exact sign column | moving samples off F_c sign(v) | of them at a reversal | "
        "static / fitted Coulomb |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    stribeck: list[tuple[str, float]] = []
    for fam in args.family.split(","):
        for case in load_family(fam):
            if _case_kind(case) != "step-hold" or case.outside is not None:
                continue
            twin = dataclasses.replace(_twin(case), name=f"{fam}_{case.name}.twin")
            got = _pipeline_fit(twin, root)
            if got is None:
                print(f"| {twin.name} | {case.controller} | too little motion for the IDIM |")
                continue
            fit, prob = got
            ex = _exact(twin, root)
            static = _static_over_coulomb(prob, fit.coef["sign_qd"])
            row = {
                "case": twin.name,
                "inertia": fit.coef["qdd"] / case.inertia_kg_m2,
                "coulomb": fit.coef["sign_qd"] / case.coulomb_Nm,
                "error": fit.error_held,
                "static": static,
                **{f"exact_{k}": v for k, v in ex.items()},
            }
            rows.append(row)
            print(
                f"| {twin.name} | {case.controller} | {row['inertia']:.3f}, {row['coulomb']:.2f} | "
                f"{fit.error_held:.1f} % | {ex['inertia']:.3f}, {ex['viscous']:.1f}, {ex['coulomb']:.2f} | "
                f"{ex['idim_coulomb']:.2f}, {ex['idim_error']:.1f} % | "
                f"{ex['swap_coulomb']:.2f}, {ex['swap_error']:.1f} % | "
                f"{100 * ex['off_share']:.0f} % | {100 * ex['off_at_flip']:.0f} % | {static:.2f} |"
            )
            if args.stribeck and "stribeck_friction" in case.hidden:
                named = dataclasses.replace(case, name=f"{fam}_{case.name}")
                got_s = _pipeline_fit(named, root)
                if got_s is not None:
                    stribeck.append((named.name, _static_over_coulomb(got_s[1], got_s[0].coef["sign_qd"])))
    if not rows:
        print("no step-and-hold runs in these families")
        return
    co = np.array([r["coulomb"] for r in rows])
    jr = np.array([r["inertia"] for r in rows])
    ex_c = np.array([r["exact_coulomb"] for r in rows])
    sw_c = np.array([r["exact_swap_coulomb"] for r in rows])
    worse = sum(r["exact_swap_error"] > r["exact_idim_error"] for r in rows)
    print(
        f"\n{len(rows)} clean twins: pipeline Coulomb / true median {np.median(co):.2f} "
        f"(10-90 %: {np.percentile(co, 10):.2f}-{np.percentile(co, 90):.2f}), inertia / true median "
        f"{np.median(jr):.3f}; exact-signal Coulomb / true median {np.median(ex_c):.2f} "
        f"(10-90 %: {np.percentile(ex_c, 10):.2f}-{np.percentile(ex_c, 90):.2f}); "
        f"noise-free IDIM with the exact sign column: Coulomb / true median {np.median(sw_c):.2f} "
        f"(10-90 %: {np.percentile(sw_c, 10):.2f}-{np.percentile(sw_c, 90):.2f}), "
        f"its torque error higher than the shipped column's on {worse} of {len(rows)}"
    )
    st = np.array([r["static"] for r in rows])
    st = st[np.isfinite(st)]
    if len(st):
        print(
            f"clean twins, static / fitted Coulomb: median {np.median(st):.2f}, 90th percentile "
            f"{np.percentile(st, 90):.2f}, max {st.max():.2f}"
        )
    for name, value in stribeck:
        print(f"Stribeck run {name}: static / fitted Coulomb {value:.2f}")


if __name__ == "__main__":
    main()

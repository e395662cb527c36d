"""The torque error of the true parameters: what issue 12's torque ratio can reach at all.

    python scripts/torque_ratio_bound.py --family heldout33 --cases asymmetric_friction-0
    python scripts/torque_ratio_bound.py --family heldout36 --cases stribeck_friction-1 asymmetric_friction-0
    python scripts/torque_ratio_bound.py --family heldout33 --cases asymmetric_friction-0 \
        --physics-step-s 5e-6

Issue 12 asks for a held-out torque error after fitting of at most 1.5 times the error of
the same plant without its effects (its "twin"). For each case (and its twin) this
script calibrates the run as `scripts/calibration_cases.py` does (IDIM selection, no
simulation), and evaluates the same held-out samples with the design of the true
structure (the nominal model and the case's effects) at the **true** parameters:
inertia, viscous and Coulomb friction, and the effect's own (a bias, a stiffness about
0, a Stribeck friction with its velocity, an asymmetric friction). Where the true
parameters themselves leave more than 1.5 times the twin's error, no fit of that
structure meets the target on that run: the IDIM's friction column, F sign(q'), is what
the drill's friction is not at the reversals of a loop on a 4000-count encoder.

Output: a row per case, side by side: the fitted error and the true parameters' error,
for the case and its twin, and both ratios; the share of the true parameters' squared
residual within a decimated sample (0.5 ms) of a reversal of the filtered velocity, and
their ratio over the samples away from reversals.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rosdrill.identify.benchsim import BenchCase, check_physics_step, run_case  # noqa: E402
from rosdrill.identify.calibration import Calibrator  # noqa: E402
from rosdrill.identify.families import load_family  # noqa: E402
from rosdrill.identify.library import NOMINAL, library  # noqa: E402
from rosdrill.identify.problem import _design, _relerr  # noqa: E402
from rosdrill.identify.signals import load_dataset  # noqa: E402
from rosdrill.io.errors import InputError  # noqa: E402
from rosdrill.sim.plant import physics_variant  # noqa: E402

#: decimated samples from a reversal counted as "near" it (one: 0.5 ms at 20 kHz)
NEAR = 1
#: and the fewest samples away from reversals a ratio is given over
MIN_AWAY = 50

#: effects whose true parameters are IDIM coefficients (column name: parameter), and
#: the nonlinear parameter where the column has one
TRUE_COLUMNS: dict[str, tuple[dict[str, str], str | None]] = {
    "torque_bias": ({"const": "torque_bias"}, None),
    "torsional_stiffness": ({"q": "stiffness"}, None),
    "stribeck_friction": ({"stribeck": "stribeck"}, "stribeck_velocity"),
    "asymmetric_friction": ({"pos": "coulomb_extra_pos", "qd_pos": "viscous_extra_pos"}, None),
}


def errors(
    case: BenchCase, root: Path, candidates: list[str] | None, step_s: float | None = None
) -> tuple[float, float, float, float]:
    """Held-out errors (%): of the calibration, of the true structure at the true
    parameters, and of the latter away from reversals (decimated samples more than
    `NEAR` from a sign change of the filtered velocity); and the share of its squared
    residual near them."""
    run_case(case, model=None if step_s is None else physics_variant(step_s)).save(root / case.name)
    cal = Calibrator(candidates=candidates).fit(load_dataset(root / f"{case.name}.csv"))
    prob = cal.result_.problem
    assert prob is not None
    lib = library()
    effects = [lib[n] for n in NOMINAL] + [lib[n] for n in case.hidden]
    truth = {"qdd": case.inertia_kg_m2, "qd": case.viscous_Nm_s_per_rad, "sign_qd": case.coulomb_Nm}
    nl: dict[str, float] = {}
    for name, params in case.hidden.items():
        cols, nonlinear = TRUE_COLUMNS[name]
        truth.update({col: params[key] for col, key in cols.items()})
        if nonlinear is not None:
            nl[name] = params[nonlinear]
    truth.setdefault("const", 0.0)  # a stiffness's neutral angle: the bench's is 0
    names, x, y = _design(prob.held, effects, nl)
    x, y = x[prob.held_sel], y[prob.held_sel]
    missing = [n for n in names if n not in truth]
    if missing:
        raise InputError("--cases", f"cases whose effects are all of {', '.join(TRUE_COLUMNS)}", missing)
    coef = np.array([truth[n] for n in names])
    r = y - x @ coef
    qd = prob.held.dec(prob.held.sig.qd)
    flips = np.flatnonzero(np.diff(np.sign(qd)) != 0)
    idx = np.arange(len(qd))[prob.held_sel]
    pos = np.searchsorted(flips, idx)
    gap = np.minimum(
        np.abs(idx - flips[np.clip(pos - 1, 0, len(flips) - 1)]),
        np.abs(flips[np.clip(pos, 0, len(flips) - 1)] - idx),
    )
    near = gap <= NEAR if len(flips) else np.zeros(len(idx), bool)
    share = float(r[near] @ r[near] / (r @ r))
    # a 500 Hz sine reverses every other decimated sample: no sample is away from one
    away = _relerr(y[~near], r[~near]) if np.count_nonzero(~near) >= MIN_AWAY else math.nan
    return cal.result_.error_after, _relerr(y, r), away, share


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--family", required=True)
    ap.add_argument("--cases", nargs="+", required=True)
    ap.add_argument(
        "--physics-step-s", type=float, help="the bench's physics step (default: the asset's, 2.5e-5 s)"
    )
    args = ap.parse_args(argv)
    try:
        step = args.physics_step_s
        if step is not None:
            check_physics_step(step, "--physics-step-s")
        try:
            family = {c.name: c for c in load_family(args.family)}
        except OSError:
            raise InputError("--family", "a name in tests/families or a path to one", args.family) from None
        cases = []
        for name in args.cases:
            c = family.get(name)
            if c is None or c.windows_s or c.outside or not c.hidden or set(c.hidden) - set(TRUE_COLUMNS):
                raise InputError(
                    "--cases",
                    f"cases of the family with effects of {', '.join(TRUE_COLUMNS)} over the whole run",
                    name,
                )
            cases.append(c)
    except InputError as exc:
        print(f"torque_ratio_bound: {exc}", file=sys.stderr)
        return 2
    print(
        "| case | trajectory, controller | fitted: case / twin (ratio) "
        "| true parameters: case / twin (ratio) | true: residual within a sample of a reversal, "
        "case / twin | true: ratio away from reversals |"
    )
    print("|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for case in cases:
            twin = dataclasses.replace(case, name=f"{case.name}.twin", hidden={}, windows_s={})
            fit, true, away, near = errors(case, Path(tmp), None, step)
            fit_t, true_t, away_t, near_t = errors(twin, Path(tmp), ["torque_bias"], step)
            row: list[Any] = [case.name, f"{case.trajectory['kind']}, {case.controller}"]
            row.append(f"{fit:.3f} % / {fit_t:.3f} % ({fit / fit_t:.2f})")
            row.append(f"{true:.3f} % / {true_t:.3f} % ({true / true_t:.2f})")
            row.append(f"{100 * near:.0f} % / {100 * near_t:.0f} %")
            row.append("-" if math.isnan(away) or math.isnan(away_t) else f"{away / away_t:.2f}")
            print("| " + " | ".join(row) + " |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The edge fit's windows side by side against one window at a time, in one run.

`rosdrill.identify.edge_fit` simulates the windows of a residual call side by side: the
drills of one batched MuJoCo model (K models per window), the command stages computed
over each window's whole command first, the chunks stepped by two threads. The
reference is the same shooting one window at a time, each window on its own K-drill
model through the loop's hook (`Batch.start` and `run_fine`, the stages primed and
applied step by step): what the edge fit did before. Both fit each window's initial
state the same way (`_Shooter._starts`, one window per call for the reference).

On one encoder-only bench run (a 2 s multisine at 20 kHz, edges at 1 us), for the
call sizes the fit makes (one model; a Jacobian's 7; the coarse grid's 42 on 8
windows), with and without effect blocks, it prints the wall time of each way,
alternating, the median of ``--repeats``, their ratio, and the largest difference of
the residuals in counts.

    python scripts/bench_edge_windows.py [--repeats 3] [--duration-s 2.0]
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--duration-s", type=float, default=2.0)
    args = ap.parse_args()
    from rosdrill.identify.benchsim import BenchCase, run_case
    from rosdrill.identify.edge_fit import EdgeModel, EdgeProblem, _Shooter
    from rosdrill.identify.refine import _asset_spec
    from rosdrill.identify.signals import load_dataset

    delta = 2 * math.pi / 4000
    traj = {
        "kind": "multisine",
        "components": [[3e-3, 40.0], [1.5e-3, 170.0], [1e-3, 430.0]],
        "phases_rad": [0.3, 1.9, 4.1],
        "fade_s": 0.01,
    }
    case = BenchCase("bench", 5, traj, duration_s=args.duration_s, sensor="none", edge_resolution_s=1e-6)
    with tempfile.TemporaryDirectory() as root:
        run_case(case).save(Path(root) / "run")
        ds = load_dataset(Path(root) / "run.csv")
    assert ds.targets is not None
    prob = EdgeProblem.build(
        _asset_spec("hinge", ds.torque_per_volt), ds.time_s, ds.command_V, ds.targets, delta, ds.position
    )
    plant = {
        "inertia_kg_m2": case.inertia_kg_m2,
        "viscous_Nm_s_per_rad": case.viscous_Nm_s_per_rad,
        "coulomb_Nm": case.coulomb_Nm,
        "torque_per_volt_Nm_per_V": case.torque_per_volt_Nm_per_V,
    }
    blocks = {
        "input_delay": {"delay": 3e-5},
        "motor_inductance": {"electrical_time_constant": 2e-5},
        "command_saturation": {"saturation": 2.0},
        "torque_bias": {"torque_bias": 1e-4},
        "stribeck_friction": {"stribeck": 3e-4, "stribeck_velocity": 0.5},
    }
    a = case.offset_over_resolution * delta

    def models(k: int, effects: dict[str, dict[str, float]]) -> list[EdgeModel]:
        return [
            EdgeModel(dict(plant, inertia_kg_m2=case.inertia_kg_m2 * f), effects, a)
            for f in np.linspace(0.8, 1.25, k)
        ]

    def side_by_side(ms: list[EdgeModel], windows: list[tuple[int, int]]) -> np.ndarray:
        sh = _Shooter(prob, ms)
        try:
            return sh.residuals(windows)
        finally:
            sh.close()

    def one_at_a_time(ms: list[EdgeModel], windows: list[tuple[int, int]]) -> np.ndarray:
        sh = _Shooter(prob, ms)
        out = []
        try:
            for w0, w1 in windows:
                idx = prob.window_targets(w0, w1)
                (q0, v0) = sh._starts([(w0, w1)])[0]
                q, w = sh._simulate(w0, w1, q0, v0)
                out.append((sh._at(w0, q, w, idx)[0] - sh._levels(idx)) / delta)
        finally:
            sh.close()
        return np.concatenate(out)

    print(f"run: {args.duration_s} s multisine, {len(prob.estimation)} estimation windows")
    print(
        f"{'call':34s} {'one at a time':>14s} {'side by side':>13s} {'ratio':>7s} {'max |diff| counts':>18s}"
    )
    for label, k, effects, windows in (
        ("1 model, nominal", 1, {}, prob.estimation),
        ("1 model, 5 effect blocks", 1, blocks, prob.estimation),
        ("7 models, nominal", 7, {}, prob.estimation),
        ("7 models, 5 effect blocks", 7, blocks, prob.estimation),
        ("42 models on 8 windows, nominal", 42, {}, prob.estimation[::2][:8]),
    ):
        ms = models(k, effects)
        times: dict[str, list[float]] = {"old": [], "new": []}
        diff = 0.0
        for _ in range(args.repeats):
            prob.states.clear()
            t0 = time.perf_counter()
            r_old = one_at_a_time(ms, windows)
            times["old"].append(time.perf_counter() - t0)
            prob.states.clear()
            t0 = time.perf_counter()
            r_new = side_by_side(ms, windows)
            times["new"].append(time.perf_counter() - t0)
            diff = max(diff, float(np.max(np.abs(r_new - r_old))))
        old, new = float(np.median(times["old"])), float(np.median(times["new"]))
        print(f"{label:34s} {old:12.2f} s {new:11.2f} s {new / old:7.2f} {diff:18.1e}")


if __name__ == "__main__":
    main()

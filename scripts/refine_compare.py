"""Output-error refinement two ways, side by side: rosdrill's own against mujoco.sysid.

Both fit inertia, viscous damping and Coulomb friction of the nominal model to the
same estimation windows of a simulated bench run with known truth (no hidden
effect: the only structure `mujoco.sysid` can express on this MJCF without plugins),
from the same start (the IDIM fit), each window from the same initial state (the
speed rosdrill fits at the start):

- rosdrill: `rosdrill.identify.refine.refine` (scipy least_squares, trf; the
  Jacobian's perturbed models as the drills of one batched MuJoCo model; the
  initial speeds re-fitted at every evaluation);
- mujoco.sysid: one ModelSequences per window, `build_residual_fn`, `optimize`
  (its Gauss-Newton on `mujoco.rollout`), the initial speeds fixed.

Prints the wall time, the iterations, the parameters against the truth and the
shooting error on the held-out windows for each. Needs ``pip install "mujoco[sysid]"``.

    python scripts/refine_compare.py [--seed 3] [--duration-s 1.0]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--duration-s", type=float, default=1.0)
    args = ap.parse_args()
    from mujoco import sysid

    from rosdrill.identify.benchsim import BenchCase, run_case
    from rosdrill.identify.calibration import calibrate
    from rosdrill.identify.refine import (
        _full_rate_masks,
        _replay_run,
        _shooting_errors,
        _window_samples,
        refine,
        refine_windows,
        simulation_model,
    )
    from rosdrill.identify.shooting import shoot, window_bounds

    case = BenchCase(
        name="compare",
        seed=args.seed,
        trajectory={
            "kind": "multisine",
            "components": [[6e-3, 11.0], [1.5e-3, 53.0], [4e-4, 190.0], [2e-4, 470.0]],
            "main": 3,
            "phases_rad": [0.0, 0.7, 1.9, 2.6],
            "fade_s": 0.02,
        },
        controller="pd-ff",
        duration_s=args.duration_s,
        inertia_kg_m2=8e-7,
        coulomb_Nm=1.2e-3,
        viscous_Nm_s_per_rad=3e-5,
    )
    truth = {
        "inertia_kg_m2": case.inertia_kg_m2,
        "viscous_Nm_s_per_rad": case.viscous_Nm_s_per_rad,
        "coulomb_Nm": case.coulomb_Nm,
    }
    with tempfile.TemporaryDirectory() as tmp:
        run_case(case).save(Path(tmp) / "compare")
        result = calibrate(Path(tmp) / "compare.csv", candidates=["torque_bias"], simulate=False)
        structure = list(dict.fromkeys([*result.nominal, *result.effects_added]))
        start = simulation_model(result, result.parameters, structure, "IDIM")
        run = _replay_run(result, result.run)
        bounds = refine_windows(result, run)
        n = len(run.time_s)
        held = window_bounds(
            n, _window_samples(run, _full_rate_masks(result, n)[0]), _full_rate_masks(result, n)[1]
        )
        assert run.position is not None
        speeds: list[np.ndarray] = []
        shoot(
            start.spec,
            run.position,
            run.command_V,
            run.dt,
            bounds,
            start.overrides,
            start.effects,
            speeds=speeds,
        )

        t0 = time.perf_counter()
        ours, info = refine(result, start)
        ours_s = time.perf_counter() - t0

        # mujoco.sysid on the same windows
        spec = start.spec.copy()
        spec.add_sensor(
            name="q",
            type=mujoco.mjtSensor.mjSENS_JOINTPOS,
            objtype=mujoco.mjtObj.mjOBJ_JOINT,
            objname="drill",
        )
        model0 = spec.compile()
        data0 = mujoco.MjData(model0)
        mujoco.mj_forward(model0, data0)
        full = np.zeros((model0.nv, model0.nv))
        mujoco.mj_fullM(model0, data0, full)
        j_asset = float(full[0, 0])
        base = [(b.name, float(b.mass), np.array(b.inertia, dtype=float)) for b in spec.bodies[1:]]
        arm0 = float(spec.joint("drill").armature)

        def set_inertia(s: mujoco.MjSpec, p: sysid.Parameter) -> None:
            k = p.value[0] / j_asset
            for name, mass, inertia in base:
                s.body(name).mass = mass * k
                s.body(name).inertia = inertia * k
            s.joint("drill").armature = arm0 * k

        params = sysid.ParameterDict()
        o = start.overrides
        params.add(
            sysid.Parameter(
                "inertia_kg_m2",
                nominal=o["inertia_kg_m2"],
                min_value=1e-9,
                max_value=1e-4,
                modifier=set_inertia,
            )
        )
        params.add(
            sysid.Parameter(
                "viscous_Nm_s_per_rad",
                nominal=o["viscous_Nm_s_per_rad"],
                min_value=0.0,
                max_value=1e-2,
                modifier=lambda s, p: setattr(s.joint("drill"), "damping", [p.value[0], 0, 0]),
            )
        )
        params.add(
            sysid.Parameter(
                "coulomb_Nm",
                nominal=o["coulomb_Nm"],
                min_value=0.0,
                max_value=1e-1,
                modifier=lambda s, p: setattr(s.joint("drill"), "frictionloss", p.value[0]),
            )
        )
        for key in ("inertia_kg_m2", "viscous_Nm_s_per_rad", "coulomb_Nm"):
            params[key].value[:] = o[key]
        h = float(model0.opt.timestep)
        n_sub = round(run.dt / h)
        seqs = []
        for (a, b), v in zip(bounds, speeds, strict=True):
            state = sysid.create_initial_state(
                model0, np.array([run.position[a]]), np.array([v[0]]), np.zeros(0)
            )
            t_phys = run.time_s[a] + np.arange((b - a) * n_sub) * h
            u = np.repeat(run.command_V[a:b], n_sub)[:, None]
            seqs.append(
                (
                    state,
                    sysid.TimeSeries(t_phys - run.time_s[a], u),
                    sysid.TimeSeries.from_names(
                        run.time_s[a:b] - run.time_s[a], run.position[a:b, None], model0
                    ),
                )
            )
        ms = sysid.ModelSequences(
            "rosdrill",
            spec,
            [f"w{i}" for i in range(len(seqs))],
            [s[0] for s in seqs],
            [s[1] for s in seqs],
            [s[2] for s in seqs],
        )
        residual_fn = sysid.build_residual_fn(models_sequences=[ms])
        t0 = time.perf_counter()
        opt, res = sysid.optimize(
            initial_params=params, residual_fn=residual_fn, optimizer="mujoco", verbose=False
        )
        sysid_s = time.perf_counter() - t0
        theirs = {k: float(opt[k].value[0]) for k in truth}
        sysid_model = simulation_model(result, result.parameters, structure, "sysid")
        sysid_model.overrides.update(theirs)
        rows = [
            ("IDIM start", start.overrides, None, None),
            ("rosdrill refine", ours.overrides, ours_s, info.iterations),
            ("mujoco.sysid", sysid_model.overrides, sysid_s, getattr(res, "nit", None)),
        ]
        print(f"{len(bounds)} estimation windows of {bounds[0][1] - bounds[0][0]} samples; truth {truth}")
        print(
            "| method | wall | iterations | inertia | viscous | Coulomb | held-out shooting position error |"
        )
        print("|---|---|---|---|---|---|---|")
        for name, ov, wall, its in rows:
            from rosdrill.identify.replay import SimModel

            m = SimModel(start.spec, name, dict(ov), dict(start.effects), start.offset_angle_rad)
            e = _shooting_errors(run, m, held)["position_error_pct"]
            cells = " | ".join(f"{100 * (ov[k] / truth[k] - 1):+.3f} %" for k in truth)
            print(
                f"| {name} | {'-' if wall is None else f'{wall:.1f} s'} | {'-' if its is None else its} | "
                f"{cells} | {e:.4g} % |"
            )


if __name__ == "__main__":
    main()

"""The physics step a calibration simulates its model at (``calibrate(physics_step_s=)``,
``rosdrill calibrate --physics-step-s``): the edge fit shares the run's physics or misses.

A run made at 5e-6 s (the bench step at which MuJoCo's friction follows the exact held-input
Coulomb plant within 1.3-4.7 %, tests/test_benchsim.py) stands in for a drill whose physics
is finer than the asset's 2.5e-5 s step. Fitted at its own step, the edge fit recovers the
plant; fitted at the asset's, the same fit misses the damping and the offset angle.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import mujoco
import pytest

from rosdrill.identify.benchsim import BenchCase, run_case
from rosdrill.identify.calibration import REPLAY_STEP_RANGE_S, check_replay_step, step_caution
from rosdrill.identify.edge_fit import EdgeProblem, fit_edges
from rosdrill.identify.refine import _asset_spec
from rosdrill.identify.signals import load_dataset
from rosdrill.io.errors import InputError
from rosdrill.io.record import load_run
from tests.test_encoder_only import _assert_the_plant, _case, _shares_start

DELTA = 2 * math.pi / 4000
FINE_S = 5e-6


def _saved(case: BenchCase, root: Path, step_s: float | None, blind: bool) -> Path:
    run_case(case, physics_step_s=step_s).save(root / "run")
    if not blind:
        return root / "run.csv"
    rec = load_run(root / "run.csv")
    rec.angle_true_rad = None
    rec.save(root / "blind")
    return root / "blind.csv"


def test_the_step_is_refused_outside_its_range_or_where_it_does_not_divide_the_sample() -> None:
    lo, hi = REPLAY_STEP_RANGE_S
    for good in (lo, FINE_S, "5e-6", 2.5e-5, hi):
        assert check_replay_step(good, 5e-5) == pytest.approx(float(good))
    for bad in (0, -1e-5, 0.5 * lo, 2 * hi, "x", "nan", True, None):
        with pytest.raises(InputError, match=r"\[1e-06, 5e-05\]"):
            check_replay_step(bad, 5e-5)
    with pytest.raises(InputError, match="divides the run's sample period 5e-05 s"):
        check_replay_step(3e-6, 5e-5)


def test_the_edge_fit_at_the_runs_own_step_recovers_the_plant_where_the_assets_step_misses(
    tmp_path: Path,
) -> None:
    """Same run, same start (inertia 40 % high, friction halved, a at Delta / 2). At 5e-6 s:
    the plant within `_assert_the_plant`'s bounds (inertia 1 %, Coulomb 5 %, viscous 20 %),
    a within 0.01 Delta, held-out rms under 0.02 count (measured: J +0.01 %, b -0.8 %,
    a 0.0000 Delta, 0.0007 count). At the asset's 2.5e-5 s the fit makes up for the
    friction that reverses a step early with damping and a shifted offset angle (measured:
    b +49 %, a -0.11 Delta, 0.045 count)."""
    case = _case()
    ds = load_dataset(_saved(case, tmp_path, FINE_S, blind=True))
    start = _shares_start(case, 1.4, 0.5, 0.5)
    fits = {}
    for step in (FINE_S, None):
        spec = _asset_spec("hinge", ds.torque_per_volt, step)
        prob = EdgeProblem.build(spec, ds.time_s, ds.command_V, ds.targets, DELTA, ds.position)
        assert prob.spec.option.timestep == pytest.approx(FINE_S if step else 2.5e-5)
        fits[step] = fit_edges(prob, start)
    _assert_the_plant(fits[FINE_S], case, offset_counts=0.01, rms_counts=0.02)
    coarse = fits[None]
    a_true = case.offset_over_resolution * DELTA
    assert abs(coarse.model.offset_angle_rad - a_true) > 0.02 * DELTA
    assert abs(coarse.model.overrides["viscous_Nm_s_per_rad"] / case.viscous_Nm_s_per_rad - 1) > 0.2
    assert coarse.rms_held_out_counts > 10 * fits[FINE_S].rms_held_out_counts


def test_a_run_simulated_at_another_step_than_the_models_gets_a_caution(tmp_path: Path) -> None:
    """`rosdrill simulate --physics-step-s 5e-6` writes the step in the run file's model;
    calibrated at the asset's step, the report cautions that the steps differ (naming both
    and the option that makes them agree), printed and in report.json; at the run's own
    step, no caution. A bench run's file says no step (a real bench has none): no caution."""
    res = _cli(
        "simulate",
        "--physics-step-s",
        "5e-6",
        "--sensor",
        "bench:0",
        "--rerun",
        "none",
        "--out",
        "sim",
        cwd=tmp_path,
    )
    assert res.returncode == 0, res.stderr
    ds = load_dataset(tmp_path / "sim" / "run.csv")
    assert ds.meta["simulated_step_s"] == FINE_S
    assert step_caution(ds, FINE_S) is None
    assert "the model here at 1e-05 s" in str(step_caution(ds, 1e-5))
    for step, report in ((None, "asset"), ("5e-6", "own")):
        extra = ["--physics-step-s", step] if step else []
        res = _cli("calibrate", "sim/run.csv", "--no-refine", *extra, "--report", report, cwd=tmp_path)
        assert res.returncode == 0, res.stderr
        cautions = json.loads((tmp_path / report / "report.json").read_text())["cautions"]
        mine = [c for c in cautions if "physics step of" in c]
        if step:
            assert mine == [] and "physics step of" not in res.stdout
        else:
            assert len(mine) == 1 and "--physics-step-s 5e-06" in mine[0]
            assert "simulated at a physics step of 5e-06 s and the model here at 2.5e-05 s" in mine[0]
            assert "caution: the run was simulated at a physics step of 5e-06 s" in res.stdout
    bench = load_dataset(_saved(_case(sensor="bench", edge_resolution_s=None), tmp_path, FINE_S, blind=False))
    assert bench.meta["simulated_step_s"] is None and step_caution(bench, None) is None


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rosdrill", *args], cwd=cwd, capture_output=True, text=True, timeout=600
    )


def test_calibrate_at_a_physics_step_writes_it_everywhere_and_refuses_a_bad_one(tmp_path: Path) -> None:
    """A bench run with its reference sensor, calibrated at 5e-6 s (replayed, not refined,
    to keep the test short): the calibrated MJCF
    compiles to a 5e-6 s step with the friction's time constant 2 h (`physics_variant`), and the
    report says so; a step out of range or not dividing the 20 kHz sample gets one line,
    exit 2 and no report."""
    run = _saved(_case(sensor="bench", edge_resolution_s=None), tmp_path, FINE_S, blind=False)
    for bad, words in (("1e-4", "[1e-06, 5e-05]"), ("3e-6", "divides")):
        res = _cli("calibrate", str(run), "--physics-step-s", bad, "--report", "bad", cwd=tmp_path)
        assert res.returncode == 2, res.stderr
        assert "--physics-step-s" in res.stderr and words in res.stderr
        assert len(res.stderr.strip().splitlines()) == 1
        assert not (tmp_path / "bad").exists()
    res = _cli(
        "calibrate", str(run), "--physics-step-s", "5e-6", "--no-refine", "--report", "rep", cwd=tmp_path
    )
    assert res.returncode == 0, res.stderr
    rep = json.loads((tmp_path / "rep" / "report.json").read_text())
    assert rep["physics_step_s"] == FINE_S
    assert "physics step of 5e-06 s" in (tmp_path / "rep" / "report.md").read_text()
    model = mujoco.MjModel.from_xml_path(str(tmp_path / "rep" / "calibrated.xml"))
    assert model.opt.timestep == pytest.approx(FINE_S)
    assert model.dof_solref.ravel().tolist() == pytest.approx([2 * FINE_S, 1.0] * model.nv)

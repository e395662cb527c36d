"""Sweeps: batched rows equal scalar runs, resumption loses nothing, Dask equals local."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from controllers.pid import PID
from rosdrill.analysis.descriptors import describe
from rosdrill.io.errors import InputError
from rosdrill.scale.sweep import load_sweep, run_sweep
from rosdrill.sim.encoder import Encoder
from rosdrill.sim.loop import SinusoidReference, run_closed_loop
from rosdrill.sim.plant import MujocoPlant, Plant, physics_variant

SWEEP = """
[sweep]
design = "grid"
duration_s = 0.03
judge_cycles = 5
batch_size = 2
[fixed]
frequency_hz = 500.0
[vary]
offset_over_resolution = [0.2, 0.6, 0.9]
amplitude_deg = [0.18, 0.22]
coulomb_Nm_factor = [1.0]
"""


def write(tmp: Path, text: str = SWEEP) -> Path:
    p = tmp / "s.toml"
    p.write_text(text)
    return p


def _row_a12(table: pd.DataFrame) -> float:
    """The swept true stroke of the run at a = 0.6 Δ, A_d = 0.22°."""
    row = table[(table.offset_over_resolution == 0.6) & (table.amplitude_deg == 0.22)].iloc[0]
    return float(row.a12_true_rad)


def _scalar_a12(plant: Plant) -> float:
    """That run on its own (one drill, the PID), judged over its last 5 cycles."""
    rec = run_closed_loop(
        plant,
        Encoder(4000, 0.6 * 2 * math.pi / 4000),
        PID(),
        SinusoidReference(math.radians(0.22), 500.0),
        duration_s=0.03,
    )
    return float(np.mean([c.values["a12_true_rad"] for c in describe(rec, 500.0).cycles[-5:]]))


def test_sweep_rows_match_independent_scalar_runs(tmp_path: Path) -> None:
    spec = load_sweep(write(tmp_path))
    summary = run_sweep(spec, tmp_path / "out", workers=1, progress=False)
    table = pd.read_parquet(summary["results"])
    assert len(table) == 6 and list(table["run_id"]) == list(range(6))
    assert (tmp_path / "out" / "design.parquet").exists()
    assert _row_a12(table) == pytest.approx(_scalar_a12(MujocoPlant()), rel=1e-9)


def test_a_sweep_over_the_physics_step_runs_each_on_its_physics_variant(tmp_path: Path) -> None:
    """``physics_step_s`` as a run parameter: each run on `physics_variant` at its step (in
    tasks of one step each), its row equal to a scalar run of that variant and saying the
    step; the asset's own step where none is given."""
    text = SWEEP.replace("coulomb_Nm_factor = [1.0]\n", "physics_step_s = [2.5e-5, 5e-6]\n")
    spec = load_sweep(write(tmp_path, text))
    table = pd.read_parquet(run_sweep(spec, tmp_path / "steps", workers=1, progress=False)["results"])
    assert len(table) == 12 and sorted(set(table["physics_step_s"])) == [5e-6, 2.5e-5]
    fine, coarse = (table[table.physics_step_s == h].reset_index(drop=True) for h in (5e-6, 2.5e-5))
    assert _row_a12(fine) == pytest.approx(_scalar_a12(MujocoPlant(physics_variant(5e-6))), rel=1e-9)
    assert _row_a12(coarse) == pytest.approx(_scalar_a12(MujocoPlant()), rel=1e-9)
    assert _row_a12(fine) != _row_a12(coarse)
    plain = pd.read_parquet(
        run_sweep(load_sweep(write(tmp_path)), tmp_path / "plain", workers=1, progress=False)["results"]
    )
    assert set(plain["physics_step_s"]) == {2.5e-5}


def test_killed_sweep_resumes_with_only_the_missing_runs(tmp_path: Path) -> None:
    spec = load_sweep(write(tmp_path))
    out = tmp_path / "out"

    class Killed(Exception):
        pass

    def kill_after_first(i: int) -> None:
        raise Killed

    with pytest.raises(Killed):
        run_sweep(spec, out, workers=1, progress=False, on_task_done=kill_after_first)
    done_parts = sorted(p.name for p in (out / "parts").glob("part-*.parquet"))
    assert len(done_parts) == 1
    first = pd.read_parquet(out / "parts" / done_parts[0])
    summary = run_sweep(spec, out, workers=1, progress=False)
    assert summary["tasks"] == 4 and summary["tasks_run_now"] == 3  # 2 amplitude groups of 3, batches of 2
    # The part written before the kill is kept as it was, and the whole equals a fresh run.
    pd.testing.assert_frame_equal(pd.read_parquet(out / "parts" / done_parts[0]), first)
    fresh = run_sweep(spec, tmp_path / "fresh", workers=1, progress=False)
    pd.testing.assert_frame_equal(pd.read_parquet(summary["results"]), pd.read_parquet(fresh["results"]))
    # Nothing left to do on a third call.
    assert run_sweep(spec, out, workers=1, progress=False)["tasks_run_now"] == 0


@pytest.mark.slow
def test_sweep_on_a_dask_cluster_on_loopback_equals_the_local_sweep(tmp_path: Path) -> None:
    from distributed import LocalCluster

    spec = load_sweep(write(tmp_path))
    local = run_sweep(spec, tmp_path / "local", workers=2, progress=False)
    with LocalCluster(
        host="127.0.0.1", n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        res = subprocess.run(
            [
                sys.executable,
                "-m",
                "rosdrill",
                "sweep",
                str(tmp_path / "s.toml"),
                "--out",
                str(tmp_path / "dask"),
                "--scheduler",
                cluster.scheduler_address,
                "--no-progress",
            ],
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert res.returncode == 0, res.stderr
    pd.testing.assert_frame_equal(
        pd.read_parquet(tmp_path / "dask" / "results.parquet"), pd.read_parquet(local["results"])
    )


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("[sweep]\ndesign = 'lattice'\n", "sweep.design"),
        ("[sweep]\nspeed = 1\n", "sweep.speed"),
        ("[vary]\nwobble = [1, 2]\n", "vary.wobble"),
        ("[sweep]\ndesign = 'random'\nruns = 0\n", "sweep.runs"),
        ("[sweep]\ndesign = 'random'\nruns = 3\n[vary]\namplitude_deg = [1, 2]\n", "vary.amplitude_deg"),
        ("[extra]\n", "extra"),
    ],
)
def test_bad_sweep_files_are_refused(tmp_path: Path, text: str, field: str) -> None:
    with pytest.raises(InputError, match=field.replace(".", r"\.")):
        load_sweep(write(tmp_path, text))


def test_sweep_cli_refuses_a_directory_of_another_sweep(tmp_path: Path) -> None:
    spec = load_sweep(write(tmp_path))
    run_sweep(spec, tmp_path / "out", workers=1, progress=False)
    other = write(tmp_path, SWEEP.replace("0.9]", "0.8]"))
    res = subprocess.run(
        [sys.executable, "-m", "rosdrill", "sweep", str(other), "--out", str(tmp_path / "out")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 2 and "--out" in res.stderr and "Traceback" not in res.stderr
    assert json.loads((tmp_path / "out" / "sweep.json").read_text())["runs_total"] == 6


def test_bench_cli_reports_consistent_ratios(tmp_path: Path) -> None:
    """Not a timing assertion: the command runs and its ratios are its own figures' ratios."""
    out = tmp_path / "b.json"
    res = subprocess.run(
        [sys.executable, "-m", "rosdrill", "bench", "--quick", "--n", "64", "--json", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    r = json.loads(out.read_text())
    assert r["unit"] == "simulated drill-seconds per wall second"
    loops = {"scalar": "scalar", "batched": "batched", "physics_limit": "physics_limit", "scipy": "scipy"}
    for name in loops:
        acc = r["accuracy"][name]
        # the gate is the stated one, and every loop of this model passes it
        assert acc["passes"] == (abs(acc["amplitude_error"]) <= 5e-3 and abs(acc["phase_error_deg"]) <= 0.5)
        assert acc["passes"], (name, acc)
        value = r[f"{name}_sim_s_per_s"]
        assert math.isfinite(value) and value > 0, name  # every loop ran and was timed
    assert r["failing"] == []
    assert r["n"] == 64 and 1 <= r["threads"] <= 64
    assert r["batched_over_scalar"] == pytest.approx(r["batched_sim_s_per_s"] / r["scalar_sim_s_per_s"])
    assert r["batched_over_limit"] == pytest.approx(r["batched_sim_s_per_s"] / r["physics_limit_sim_s_per_s"])
    assert r["batched_over_scipy"] == pytest.approx(r["batched_sim_s_per_s"] / r["scipy_sim_s_per_s"])


def test_bench_reports_a_loop_that_fails_its_check_as_failing() -> None:
    """The gate discriminates: a loop off by 1 % in amplitude is failing, not timed."""
    from rosdrill.scale.throughput import ACCURACY_LIMITS, _passes

    assert _passes({"amplitude_error": 0.004, "phase_error_deg": -0.3})
    assert not _passes({"amplitude_error": 0.01, "phase_error_deg": 0.0})
    assert not _passes({"amplitude_error": 0.0, "phase_error_deg": 0.9})
    assert ACCURACY_LIMITS == {"amplitude_error": 5e-3, "phase_error_deg": 0.5}


BAD_SWEEPS = {
    "negative inertia": ("[fixed]\ninertia_kg_m2 = -1e-6\n", "fixed.inertia_kg_m2"),
    "zero counts": ("[fixed]\ncounts_per_rev = 0\n", "fixed.counts_per_rev"),
    "string amplitude": ('[fixed]\namplitude_deg = "0.2"\n', "fixed.amplitude_deg"),
    "uniform of a string": (
        '[vary]\noffset_over_resolution = {uniform = ["a", 1]}\n',
        "vary.offset_over_resolution",
    ),
    "uniform of one value": (
        "[vary]\noffset_over_resolution = {uniform = [0.1]}\n",
        "vary.offset_over_resolution",
    ),
    "infinite duration": ("[sweep]\nduration_s = inf\n", "sweep.duration_s"),
    "physics step off the control period": ("[fixed]\nphysics_step_s = 7e-6\n", "fixed.physics_step_s"),
    "physics step coarse": ("[vary]\nphysics_step_s = [2.5e-5, 1e-4]\n", "vary.physics_step_s"),
    "physics step text": ('[fixed]\nphysics_step_s = "fine"\n', "fixed.physics_step_s"),
    "string gain": ('[fixed]\n"param.kp_V_per_rad" = "big"\n', "fixed.param.kp_V_per_rad"),
    "unknown controller": ('[fixed]\ncontroller = "nope"\n', "fixed.controller"),
}


@pytest.mark.parametrize("case", sorted(BAD_SWEEPS))
def test_a_bad_sweep_is_refused_before_anything_is_written(tmp_path: Path, case: str) -> None:
    body, field = BAD_SWEEPS[case]
    design = "random" if "{uniform" in body else "grid"
    head = f'[sweep]\ndesign = "{design}"\nruns = 4\n' if "[sweep]" not in body else ""
    (tmp_path / "s.toml").write_text(head + body.replace("[sweep]\n", f'[sweep]\ndesign = "{design}"\n'))
    res = subprocess.run(
        [sys.executable, "-m", "rosdrill", "sweep", "s.toml", "--out", "out", "--no-progress"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"rosdrill: error: {field}: must be"), res.stderr
    assert not (tmp_path / "out").exists()


def test_a_bogus_scheduler_is_refused(tmp_path: Path) -> None:
    (tmp_path / "s.toml").write_text('[sweep]\ndesign = "grid"\n[vary]\noffset_over_resolution = [0.5]\n')
    res = subprocess.run(
        [sys.executable, "-m", "rosdrill", "sweep", "s.toml", "--out", "out", "--scheduler", "bogus"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 2 and res.stderr.startswith("rosdrill: error: --scheduler: must be"), res.stderr
    assert not (tmp_path / "out").exists()

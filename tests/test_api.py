"""The public scripting API (rosdrill.run, run_many, Run) and the pytest plugin, used
the way a user would: a test file outside the package, run by pytester (issue 16)."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import rosdrill
from rosdrill.testing import assert_bias_within, assert_stroke, assert_symmetric_reading, offsets

pytest_plugins = ["pytester"]
ROOT = Path(__file__).resolve().parents[1]
DELTA = 2 * math.pi / 4000
SHORT = {"loop.duration_s": 0.1}


def test_overrides_are_the_toml_keys_and_bad_ones_name_the_key() -> None:
    r = rosdrill.run(**{"encoder.offset_angle_deg": 0.03, **SHORT})
    assert r.offset_angle_rad == pytest.approx(math.radians(0.03), rel=1e-15)
    assert r.record.time_s[-1] == pytest.approx(0.1 - 5e-5)
    same = rosdrill.run(encoder__offset_angle_deg=0.03, loop__duration_s=0.1)  # "__" for "."
    np.testing.assert_array_equal(same.record.angle_true_rad, r.record.angle_true_rad)
    with pytest.raises(rosdrill.InputError, match=r"^encoder\.bogus: must be a known key"):
        rosdrill.run(**{"encoder.bogus": 1})
    with pytest.raises(rosdrill.InputError, match=r"^controller\.params\.kp_V_per_rad: must be a finite"):
        rosdrill.run(**{"controller.params.kp_V_per_rad": "x", **SHORT})
    with pytest.raises(rosdrill.InputError, match=r"^encoder\.offset_angle_deg: must be in \(0, 0\.09\)"):
        rosdrill.run(**{"encoder.offset_angle_deg": 0.2})
    with pytest.raises(rosdrill.InputError, match="offsets"):
        rosdrill.run_many([0.5 * DELTA, DELTA])


def test_a_run_at_another_physics_step_is_the_physics_variant_in_the_same_loop() -> None:
    """``plant.physics_step_s``: the same blocks around `physics_variant` (the step, and the
    friction's time constant 2 h), bit for bit; the step is in the run file's model and
    configuration, and one that does not divide the control period names the key."""
    from rosdrill.sim.control import make_controller
    from rosdrill.sim.encoder import Encoder
    from rosdrill.sim.loop import run_closed_loop
    from rosdrill.sim.plant import MujocoPlant, physics_variant
    from rosdrill.sim.reference import SinusoidReference

    r = rosdrill.run(**{"plant.physics_step_s": 5e-6, "encoder.offset_angle_deg": 0.03, **SHORT})
    by_hand = run_closed_loop(
        MujocoPlant(physics_variant(5e-6)),
        Encoder(4000, math.radians(0.03)),
        make_controller("pid"),
        SinusoidReference(math.radians(0.2), 500.0),
        duration_s=0.1,
    )
    np.testing.assert_array_equal(r.record.angle_true_rad, by_hand.angle_true_rad)
    np.testing.assert_array_equal(r.record.command_V, by_hand.command_V)
    assert r.record.model["timestep_s"] == 5e-6 and r.record.metadata["physics_substeps"] == 10
    assert r.record.metadata["config"]["plant"]["physics_step_s"] == 5e-6
    coarse = rosdrill.run(**{"encoder.offset_angle_deg": 0.03, **SHORT})
    assert coarse.record.model["timestep_s"] == 2.5e-5
    assert not np.array_equal(coarse.record.angle_true_rad, r.record.angle_true_rad)
    for bad, words in ((3e-5, "divides the control period 5e-05 s"), (0.0, r"in \(0, 5e-05\]"), (True, "")):
        with pytest.raises(rosdrill.InputError, match=rf"^plant\.physics_step_s: must be .*{words}"):
            rosdrill.run(**{"plant.physics_step_s": bad, **SHORT})


def test_run_many_equals_one_run_per_offset_bit_for_bit() -> None:
    a = offsets(3, seed=4)
    many = rosdrill.run_many(a, **SHORT)
    assert [m.offset_angle_rad for m in many] == a
    one = rosdrill.run(**{"encoder.offset_angle_deg": math.degrees(a[1]), **SHORT})
    assert one.offset_angle_rad == a[1]  # degrees and back: exact for this offset
    np.testing.assert_array_equal(many[1].record.angle_true_rad, one.record.angle_true_rad)
    np.testing.assert_array_equal(many[1].record.encoder_counts, one.record.encoder_counts)
    assert many[1].outcome.a12_rad == one.outcome.a12_rad


def test_offsets_are_stratified_and_seeded() -> None:
    a = np.array(offsets(8, seed=2))
    assert np.all((a > 0) & (a < DELTA))
    strata = np.floor(a / DELTA * 8)
    np.testing.assert_array_equal(strata, np.arange(8))  # one in each eighth of (0, Δ)
    assert offsets(8, seed=2) == list(a) and offsets(8, seed=3) != list(a)


def test_assertions_name_the_cycle_the_time_and_the_values() -> None:
    r = rosdrill.run(**{"encoder.offset_angle_deg": 0.03, **SHORT})
    assert_symmetric_reading(r, steps=4)  # the default PID reads a symmetric 4 steps
    assert_stroke(r, r.desired_a12_rad, rel=0.05)
    worst = max(abs(c.values["a12_true_rad"] - r.desired_a12_rad) for c in r.judged_cycles())
    with pytest.raises(AssertionError, match=r"stroke off by .* in cycle \d+ \(t = [\d.]+-[\d.]+ ms\): A12"):
        assert_stroke(r, r.desired_a12_rad, rel=0.5 * worst / r.desired_a12_rad)
    with pytest.raises(AssertionError, match=r"not a symmetric 6-step reading; first: cycle \d+ \(t = "):
        assert_symmetric_reading(r, steps=6)
    eb = max(abs(c.values["bias_error_true_rad"]) for c in r.judged_cycles())
    assert_bias_within(r, eb)
    with pytest.raises(AssertionError, match=r"bias error \|E_b\| .* in cycle \d+"):
        assert_bias_within(r, 0.9 * eb)


def test_save_and_to_rerun_write_a_run_file_and_a_recording(tmp_path: Path) -> None:
    r = rosdrill.run(**SHORT)
    files = r.save(tmp_path, "x")
    assert sorted(p.name for p in files) == ["x.csv", "x.edges.csv", "x.json"]
    loaded = rosdrill.load_run(tmp_path / "x.csv")
    np.testing.assert_array_equal(loaded.encoder_counts, r.record.encoder_counts)
    rrd = r.to_rerun(tmp_path / "x.rrd")
    assert rrd == tmp_path / "x.rrd" and rrd.stat().st_size > 10_000
    from rerun.chunk import RrdReader

    paths = {chunk.entity_path for chunk in RrdReader(str(rrd)).stream()}
    assert {"/plant/angle", "/encoder/angle", "/encoder/edges"} <= {str(p) for p in paths}


USER_TESTS = """
import math
import pytest
from rosdrill.testing import assert_matches_golden, assert_stroke, assert_symmetric_reading, offsets

SHORT = {"loop.duration_s": 0.1}

@pytest.mark.parametrize("a", offsets(8, seed=0))
def test_pid_reads_four_symmetric_steps(rosdrill_run, a):
    run = rosdrill_run(**{"encoder.offset_angle_deg": math.degrees(a), **SHORT})
    assert_symmetric_reading(run, steps=4)

def test_too_tight_a_stroke(rosdrill_run):
    run = rosdrill_run(**{"encoder.offset_angle_deg": 0.03, **SHORT})
    assert_stroke(run, run.desired_a12_rad, rel=1e-4)

def test_golden(rosdrill_run):
    run = rosdrill_run(**{"encoder.offset_angle_deg": 0.03, **SHORT})
    assert_matches_golden(run, "pid_003", position_tol_rad=1e-12)
"""


def test_plugin_passing_failing_and_artifacts(pytester: pytest.Pytester, tmp_path: Path) -> None:
    pytester.makepyfile(test_user=USER_TESTS)
    artifacts = tmp_path / "art"
    result = pytester.runpytest("-k", "not golden", "--rosdrill-artifacts", str(artifacts))
    result.assert_outcomes(passed=8, failed=1)
    result.stdout.fnmatch_lines(["*stroke off by * in cycle * (t = *ms): A12*", "*rosdrill artifacts*"])
    result.stdout.fnmatch_lines(["*open the recording with: *rerun *run0.rrd*"])
    written = sorted(p.name for p in artifacts.rglob("*") if p.is_file())
    assert written == ["run0.csv", "run0.edges.csv", "run0.json", "run0.rrd"], written
    assert all("too_tight" in str(p) for p in artifacts.rglob("run0.csv"))  # only the failing test's


def test_plugin_golden_round_trip(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(test_user=USER_TESTS)
    missing = pytester.runpytest("-k", "golden")
    missing.assert_outcomes(failed=1)
    missing.stdout.fnmatch_lines(["*no golden file*pytest --rosdrill-update-golden*"])
    pytester.runpytest("-k", "golden", "--rosdrill-update-golden").assert_outcomes(passed=1)
    golden = pytester.path / "golden" / "pid_003.npz"
    data = np.load(golden)
    assert str(data["mujoco_version"]) and str(data["rosdrill_version"])
    pytester.runpytest("-k", "golden").assert_outcomes(passed=1)
    # another run against the same golden file: the message names the first sample
    pytester.makepyfile(
        test_user=USER_TESTS.replace(
            '"encoder.offset_angle_deg": 0.03, **SHORT})\n    assert_matches',
            '"encoder.offset_angle_deg": 0.031, **SHORT})\n    assert_matches',
        )
    )
    changed = pytester.runpytest("-k", "golden")
    changed.assert_outcomes(failed=1)
    changed.stdout.fnmatch_lines(["*first at sample *, t = * ms*golden written with MuJoCo*"])


@pytest.mark.parametrize("example", sorted(p.name for p in (ROOT / "scripts" / "examples").glob("*.py")))
def test_examples_run(example: str, tmp_path: Path) -> None:
    res = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "examples" / example), "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    assert "Traceback" not in res.stderr

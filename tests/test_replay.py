"""Replay (issue 13): a run simulated through a model, the effects as blocks, the EMPS anchor."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rosdrill.config import parse_config
from rosdrill.identify.benchsim import BenchCase, run_case
from rosdrill.identify.effects import Signals, describe_units
from rosdrill.identify.library import EFFECTS
from rosdrill.identify.replay import load_replay_run, model_from_config, model_from_run, replay
from rosdrill.identify.simmodel import EFFECT_PARAMETERS, block_parameters, coulomb_base
from rosdrill.io.record import load_run
from rosdrill.sim.control import LoopContext, make_controller

ROOT = Path(__file__).resolve().parent.parent
SHARED = ROOT.parent / "shared" / "data" / "emps"
needs_emps = pytest.mark.skipif(not (SHARED / "DATA_EMPS.mat").exists(), reason="../shared/data/emps absent")


def rosdrill(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rosdrill", *args], cwd=cwd, capture_output=True, text=True, timeout=300
    )


@pytest.fixture(scope="module")
def simulated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A default simulate run (PID at 500 Hz, edges captured), 0.1 s."""
    root = tmp_path_factory.mktemp("sim")
    (root / "c.toml").write_text("[loop]\nduration_s = 0.1\n[run]\nseed = 3\n")
    res = rosdrill("simulate", "--config", "c.toml", "--out", "runs", "--rerun", "none", cwd=root)
    assert res.returncode == 0, res.stderr
    return root / "runs" / "run.csv"


def test_replaying_a_simulated_run_through_its_own_model_reproduces_it(simulated: Path) -> None:
    """The issue's test: position error <= 1e-4 %, identical counts, through the CLI."""
    res = rosdrill(
        "replay", str(simulated), "--json", "rep.json", "--rerun", "save:rep.rrd", cwd=simulated.parent
    )
    assert res.returncode == 0, res.stderr
    rep = json.loads((simulated.parent / "rep.json").read_text())
    from rerun.chunk import RrdReader

    entities = {str(c.entity_path) for c in RrdReader(simulated.parent / "rep.rrd").stream()}
    for side in ("measured", "simulated"):  # side by side
        assert {f"/position/{side}", f"/counts/{side}", f"/command/{side}"} <= entities
    assert rep["mode"] == "closed-loop"
    assert rep["position_error_pct"] <= 1e-4
    assert rep["counts_agreement"] == 1.0
    assert rep["edge_time_error_rms_s"] <= 1e-12
    assert rep["torque_error_pct"] <= 1e-4
    for key in ("velocity_error_pct", "acceleration_error_pct"):
        assert rep[key] <= 1e-4


def test_a_run_simulated_at_another_physics_step_replays_at_that_step(tmp_path: Path) -> None:
    """`rosdrill simulate --physics-step-s 5e-6`: the sidecar's configuration carries the
    step, and the replay through it reproduces the run as at the asset's step; the same
    model at the asset's step does not."""
    (tmp_path / "c.toml").write_text("[loop]\nduration_s = 0.05\n[run]\nseed = 3\n")
    res = rosdrill(
        "simulate",
        "--config",
        "c.toml",
        "--physics-step-s",
        "5e-6",
        "--out",
        "runs",
        "--rerun",
        "none",
        cwd=tmp_path,
    )
    assert res.returncode == 0, res.stderr
    run = load_replay_run(tmp_path / "runs" / "run.csv")
    model = model_from_run(run)
    assert model.spec.option.timestep == 5e-6
    r = replay(run, model, "closed-loop").errors
    assert r["position_error_pct"] is not None and r["position_error_pct"] <= 1e-4
    assert r["counts_agreement"] == 1.0
    assert run.config is not None
    run.config.physics_step_s = None
    coarse = replay(run, model_from_run(run), "closed-loop").errors
    assert coarse["position_error_pct"] is not None and coarse["position_error_pct"] > 1e-2


def test_multiple_shooting_of_a_simulated_run_reproduces_it(simulated: Path) -> None:
    """Each window from the true position, its speed fitted to the first samples: the
    windows' simulation is the run's own, to rounding."""
    run = load_replay_run(simulated)
    r = replay(run, model_from_run(run), "shooting", 0.005)
    assert r.errors["position_error_pct"] is not None and r.errors["position_error_pct"] <= 1e-4
    assert r.errors["counts_agreement"] == 1.0
    assert r.errors["torque_error_pct"] is None  # the command is the measured one


def _bench_case() -> BenchCase:
    return BenchCase(
        name="replay-bench",
        seed=11,
        trajectory={
            "kind": "multisine",
            "components": [[4e-3, 31.0], [1e-3, 170.0], [3e-4, 480.0]],
            "main": 2,
        },
        controller="pd-ff",
        duration_s=0.2,
        hidden={
            "input_delay": {"delay": 4e-5},
            "stribeck_friction": {"stribeck": 2e-3, "stribeck_velocity": 1.5},
            "command_saturation": {"saturation": 2.5},
            "cogging_torque": {"cogging": 1e-3, "cogging_period": 0.012, "cogging_phase": 0.4},
            "encoder_hysteresis": {"hysteresis": 0.2 * 2 * math.pi / 4000},
        },
        windows_s={"stribeck_friction": (0.05, 0.15)},
    )


def test_a_bench_run_replays_exactly_through_its_true_effects_and_not_without(tmp_path: Path) -> None:
    case = _bench_case()
    rec = run_case(case, truth=True)
    rec.save(tmp_path / "b")
    run = load_replay_run(tmp_path / "b.csv")
    effects = {
        n: {**p, **dict(zip(("start_s", "end_s"), case.windows_s.get(n, ()), strict=False))}
        for n, p in case.hidden.items()
    }
    plant = {
        "inertia_kg_m2": case.inertia_kg_m2,
        "viscous_Nm_s_per_rad": case.viscous_Nm_s_per_rad,
        "coulomb_Nm": case.coulomb_Nm,
        "torque_per_volt_Nm_per_V": case.torque_per_volt_Nm_per_V,
    }
    truth = model_from_config(parse_config({"plant": plant, "effects": effects}), "truth")
    for mode in ("closed-loop", "shooting"):
        exact = replay(run, truth, mode).errors
        assert exact["position_error_pct"] is not None and exact["position_error_pct"] <= 1e-4, mode
        assert exact["counts_agreement"] == 1.0, mode
        nominal = replay(run, model_from_run(run), mode).errors
        assert nominal["position_error_pct"] is not None and nominal["position_error_pct"] > 1.0, mode


def test_the_sidecar_declares_the_controller_and_the_reference(tmp_path: Path) -> None:
    run_case(_bench_case()).save(tmp_path / "b")
    meta = load_run(tmp_path / "b.csv").metadata
    assert meta["controller_name"] == "pd-feedforward"
    assert meta["controller_params"]["kp_V_per_rad"] == pytest.approx(300.0)
    assert meta["reference"]["kind"] == "multisine"


def test_cascade_law_against_its_closed_form() -> None:
    law = make_controller("cascade", kp_per_s=160.18, kv_V_s_per_unit=243.45, command_limit_V=10.0)
    law.reset(LoopContext(1e-3, 0.0, math.inf, 0.0, 0.0))
    ys, rs = [0.0, 1e-4, 3e-4, 2e-4], [1e-3, 1e-3, 2e-3, -5.0]
    prev = None
    for k, (y, r) in enumerate(zip(ys, rs, strict=True)):
        v = 0.0 if prev is None else (y - prev) / 1e-3
        expected = min(max(243.45 * (160.18 * (r - y) - v), -10.0), 10.0)
        assert law.step(k * 1e-3, y, r, None) == pytest.approx(expected, rel=1e-12)
        prev = y
    assert law.step(4e-3, 0.0, -5.0, None) == -10.0


def _signals(n: int = 400) -> Signals:
    rng = np.random.default_rng(4)
    t = np.arange(n) * 5e-5
    q = 3e-3 * np.sin(2 * np.pi * 40 * t) + 1e-4 * rng.normal(size=n)
    qd = 0.8 * np.cos(2 * np.pi * 40 * t) + 0.3 * rng.normal(size=n)
    return Signals(t, q, qd, np.zeros(n), np.zeros(n), 5e-5, 0.012, "hinge", float(np.ptp(q)), 0.8)


@pytest.mark.parametrize(
    "name",
    [
        "torque_bias",
        "torsional_stiffness",
        "stribeck_friction",
        "asymmetric_friction",
        "cogging_torque",
        "periodic_disturbance",
    ],
)
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_a_block_from_the_reported_parameters_applies_the_torque_the_regression_explains(
    name: str, sign: float
) -> None:
    """Sign conventions end to end: the motor torque the IDIM columns explain with the
    fitted coefficients equals what the simulated block needs the motor to supply
    (friction levels resist motion: the motor supplies level x sign(q'))."""
    sig = _signals()
    effect = EFFECTS[name]()
    nl = {"stribeck_friction": 1.3, "cogging_torque": 0.004, "periodic_disturbance": 210.0}.get(name)
    cols = effect.columns(sig, nl)
    rng = np.random.default_rng(len(name))
    coef = {k: sign * float(rng.uniform(0.5, 2.0)) * 1e-3 for k in cols}
    if name == "stribeck_friction":
        coef["stribeck"] = abs(coef["stribeck"])  # a physical Stribeck rise is >= 0
    if name == "torsional_stiffness":
        coef["q"] = abs(coef["q"]) * 100
    base = {"sign_qd": 1.5e-3, "qd": 2e-5}  # the nominal terms asymmetric friction refers to
    units = describe_units("hinge")
    reported = effect.parameters({**base, **coef}, nl, units)
    block = block_parameters(name, reported)
    explained = sum(cols[k] * coef[k] for k in cols)
    term = effect.block(block)
    applied = np.array(
        [
            float(np.ravel(term.friction_level(v, slice(0, 1)))[0]) * np.sign(v)
            - float(np.ravel(term.torque(q, v, t, slice(0, 1)))[0])
            for q, v, t in zip(sig.q, sig.qd, sig.t, strict=True)
        ]
    )
    if name == "asymmetric_friction":  # the joint keeps the lower Coulomb level
        low = coulomb_base(reported)
        assert low is not None
        applied += (low - base["sign_qd"]) * np.sign(sig.qd)
    np.testing.assert_allclose(applied, explained, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize(
    "name", [n for n in EFFECT_PARAMETERS if n not in ("asymmetric_friction", "encoder_hysteresis")]
)
def test_a_block_written_under_the_reported_names_reads_back_whole(name: str) -> None:
    """A fitted block written back under `reported_names` (as an encoder-only fit writes an
    effect the IDIM did not add) reads back as the same block: every block parameter has a
    reported name, a line's frequency and a cogging's period included."""
    from rosdrill.identify.refine import reported_names

    names = reported_names("hinge")[name]
    block = {key: 1.0 + 0.25 * i for i, key in enumerate(EFFECT_PARAMETERS[name])}
    assert set(names) == set(block)
    assert block_parameters(name, {names[k]: v for k, v in block.items()}) == block


BAD_EFFECTS = {
    "unknown effect": ("[effects.magic]\nx = 1.0\n", "effects.magic"),
    "unknown parameter": ("[effects.input_delay]\nlag = 1.0\n", "effects.input_delay.lag"),
    "negative delay": ("[effects.input_delay]\ndelay = -1e-5\n", "effects.input_delay.delay"),
    "missing parameter": (
        "[effects.stribeck_friction]\nstribeck = 1e-3\n",
        "effects.stribeck_friction.stribeck_velocity",
    ),
    "start without end": ("[effects.input_delay]\ndelay = 1e-5\nstart_s = 0.1\n", "effects.input_delay"),
    "end before start": (
        "[effects.input_delay]\ndelay = 1e-5\nstart_s = 0.1\nend_s = 0.05\n",
        "effects.input_delay.end_s",
    ),
    "hysteresis beyond a count": (
        "[effects.encoder_hysteresis]\nhysteresis = 0.01\n",
        "effects.encoder_hysteresis.hysteresis",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_EFFECTS))
def test_bad_effects_in_a_config_get_one_line_exit_2(tmp_path: Path, case: str) -> None:
    text, field = BAD_EFFECTS[case]
    (tmp_path / "bad.toml").write_text(text)
    res = rosdrill("simulate", "--config", "bad.toml", "--out", "out", cwd=tmp_path)
    assert res.returncode == 2, res.stdout + res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and field in lines[0] and "Traceback" not in res.stderr
    assert not (tmp_path / "out").exists()


def test_replay_refuses_a_model_that_is_missing_or_does_not_parse_in_one_line(
    simulated: Path, tmp_path: Path
) -> None:
    (tmp_path / "broken.xml").write_text("<mujoco><worldbody><body></wrldbody></mujoco>")
    for model, words in (
        ("nowhere.xml", "an existing MJCF file"),
        ("broken.xml", "an MJCF file that parses"),
    ):
        (tmp_path / "m.toml").write_text(f'[plant]\nmodel = "{model}"\nphysics_step_s = 5e-6\n')
        res = rosdrill("replay", str(simulated), "--config", "m.toml", "--json", "r.json", cwd=tmp_path)
        assert res.returncode == 2, res.stdout + res.stderr
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and "plant.model" in lines[0] and words in lines[0], res.stderr
        assert not (tmp_path / "r.json").exists()


def test_a_config_with_effects_simulates_them(tmp_path: Path) -> None:
    (tmp_path / "a.toml").write_text("[loop]\nduration_s = 0.05\n[encoder]\noffset_angle_deg = 0.03\n")
    (tmp_path / "b.toml").write_text(
        "[loop]\nduration_s = 0.05\n[encoder]\noffset_angle_deg = 0.03\n"
        "[effects.command_saturation]\nsaturation = 0.5\n"
    )
    for name in ("a", "b"):
        res = rosdrill("simulate", "--config", f"{name}.toml", "--out", name, "--rerun", "none", cwd=tmp_path)
        assert res.returncode == 0, res.stderr
    peak_a = np.max(np.abs(load_run(tmp_path / "a" / "run.csv").command_V))
    assert peak_a > 0.5  # the clip acts: the loop (logged command) works harder, the motion is smaller
    ra, rb = load_run(tmp_path / "a" / "run.csv"), load_run(tmp_path / "b" / "run.csv")
    assert ra.angle_true_rad is not None and rb.angle_true_rad is not None
    assert np.ptp(rb.angle_true_rad[-400:]) < 0.9 * np.ptp(ra.angle_true_rad[-400:])


def test_replay_bad_input_gets_one_line_exit_2_and_nothing_written(simulated: Path, tmp_path: Path) -> None:
    cases = [
        (["--config", str(ROOT / "assets" / "emps" / "emps.toml")], "--config"),
        (["--mode", "shooting", "--window-s", "-1"], "--window-s"),
    ]
    # a run that declares no controller, for closed loop; and one with no angle, for shooting
    rec = load_run(simulated)
    rec.metadata = {}
    rec.save(tmp_path / "bare")
    rec.angle_true_rad = None
    rec.save(tmp_path / "blind")
    for args, field in cases:
        res = rosdrill("replay", str(simulated), *args, "--json", "x.json", cwd=tmp_path)
        assert res.returncode == 2 and field in res.stderr and len(res.stderr.strip().splitlines()) == 1, args
    res = rosdrill("replay", "bare.csv", "--mode", "closed-loop", "--json", "x.json", cwd=tmp_path)
    assert res.returncode == 2 and "controller" in res.stderr, res.stderr
    res = rosdrill("replay", "blind.csv", "--mode", "shooting", "--json", "x.json", cwd=tmp_path)
    assert res.returncode == 2 and "angle_ref_rad" in res.stderr, res.stderr
    assert not (tmp_path / "x.json").exists()


@needs_emps
@pytest.mark.parametrize(
    ("name", "published_velocity", "published_force"),
    [("DATA_EMPS.mat", 0.229, 5.85), ("DATA_EMPS_PULSES.mat", 0.48, 8.94)],
)
def test_emps_published_model_replays_at_or_below_the_published_errors(
    tmp_path: Path, name: str, published_velocity: float, published_force: float
) -> None:
    """The issue's check of the simulated loop: the published IDIM-LS model under the
    published cascade, replayed in closed loop (pulses added in the validation run)."""
    res = rosdrill(
        "replay",
        str(SHARED / name),
        "--config",
        str(ROOT / "assets/emps/emps.toml"),
        "--json",
        "r.json",
        cwd=tmp_path,
    )
    assert res.returncode == 0, res.stderr
    rep = json.loads((tmp_path / "r.json").read_text())
    assert rep["mode"] == "closed-loop"
    assert rep["velocity_error_pct"] <= published_velocity
    assert rep["torque_error_pct"] <= published_force
    assert rep["position_error_pct"] < 0.01


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict, BenchCase]:
    """A bench run with a transport delay the model does not declare, calibrated by the
    CLI (IDIM selection, simulation error, output-error refinement)."""
    root = tmp_path_factory.mktemp("cal")
    case = BenchCase(
        name="delay",
        seed=5,
        trajectory={
            "kind": "multisine",
            "components": [[6e-3, 13.0], [1.5e-3, 61.0], [4e-4, 230.0], [2e-4, 510.0]],
            "main": 3,
            "phases_rad": [0.0, 1.1, 2.3, 0.4],
            "fade_s": 0.02,
        },
        controller="pd-ff",
        duration_s=0.6,
        noise_rad=2e-6,
        offset_over_resolution=0.37,
        hidden={"input_delay": {"delay": 5e-5}},
    )
    run_case(case).save(root / "delay")
    res = rosdrill("calibrate", "delay.csv", "--report", "rep", cwd=root)
    assert res.returncode == 0, res.stderr
    assert "simulation error" in res.stdout
    return root, json.loads((root / "rep" / "report.json").read_text()), case


def test_calibrate_reports_the_simulation_error_before_and_after(
    calibrated: tuple[Path, dict, BenchCase],
) -> None:
    _, rep, _ = calibrated
    assert "input_delay" in rep["effects_added"]
    keys = {
        "position_error_pct",
        "velocity_error_pct",
        "acceleration_error_pct",
        "torque_error_pct",
        "counts_agreement",
        "edge_time_error_rms_s",
    }
    for key in (
        "sim_error_before",
        "sim_error_after",
        "sim_error_before_estimation",
        "sim_error_after_estimation",
    ):
        assert set(rep[key]) == keys, key
    # the model without the delay drifts in every window; with it the windows follow the run
    assert rep["sim_error_after"]["position_error_pct"] < 0.5 * rep["sim_error_before"]["position_error_pct"]
    assert rep["sim_error_after"]["counts_agreement"] > rep["sim_error_before"]["counts_agreement"]
    assert "multiple shooting" in rep["sim_mode"]
    ref = rep["refinement"]
    for key in ("method", "iterations", "before", "after", "intervals", "kept", "reason"):
        assert key in ref, key
    assert set(ref["before"]) == set(ref["after"]) >= {"plant.inertia_kg_m2", "input_delay.delay"}


def test_calibrated_toml_replays_to_the_reported_closed_loop_error(
    calibrated: tuple[Path, dict, BenchCase],
) -> None:
    """calibrated.toml (calibrated.xml and the blocks beyond it) is the model the report
    measured: replaying the run through it gives the reported closed-loop figures, to
    the 6 significant digits MuJoCo writes MJCF numbers with (1e-6 relative in each
    parameter; measured 1e-6 relative in the errors)."""
    root, rep, _ = calibrated
    toml = (root / "rep" / "calibrated.toml").read_text()
    assert 'model = "calibrated.xml"' in toml and "[effects.input_delay]" in toml
    res = rosdrill("replay", "delay.csv", "--config", "rep/calibrated.toml", "--json", "r.json", cwd=root)
    assert res.returncode == 0, res.stderr
    again = json.loads((root / "r.json").read_text())
    after = rep["sim_error_closed_loop"]["after"]
    for key in ("position_error_pct", "velocity_error_pct", "torque_error_pct", "counts_agreement"):
        assert again[key] == pytest.approx(after[key], rel=1e-4, abs=1e-9), key
    sim = rosdrill("simulate", "--config", "rep/calibrated.toml", "--out", "s", "--rerun", "none", cwd=root)
    assert sim.returncode == 0, sim.stderr


def test_calibrated_parameters_stay_near_the_truth(calibrated: tuple[Path, dict, BenchCase]) -> None:
    _, rep, case = calibrated
    p = rep["parameters"]
    assert p["inertia_kg_m2"] == pytest.approx(case.inertia_kg_m2, rel=0.05)
    assert p["input_delay_s"] == pytest.approx(5e-5, rel=0.15)


def test_simulate_writes_bench_like_runs(tmp_path: Path) -> None:
    """--sensor bench:NOISE: the truth plus white noise of that level as angle_ref_rad,
    no truth; --sensor none: the encoder only. The same seed gives the same motion."""
    runs = {}
    for name, sensor in (("truth", "truth"), ("bench", "bench:5e-6"), ("none", "none")):
        res = rosdrill("simulate", "--out", name, "--rerun", "none", "--sensor", sensor, cwd=tmp_path)
        assert res.returncode == 0, res.stderr
        runs[name] = load_run(tmp_path / name / "run.csv")
    truth, bench, none = runs["truth"], runs["bench"], runs["none"]
    assert bench.angle_true_rad is None and bench.angle_ref_rad is not None
    assert none.angle_true_rad is None and none.angle_ref_rad is None
    np.testing.assert_array_equal(bench.encoder_counts, truth.encoder_counts)
    assert truth.angle_true_rad is not None
    noise = bench.angle_ref_rad - truth.angle_true_rad
    assert abs(float(np.std(noise)) / 5e-6 - 1) < 0.05  # 4000 samples: the std within 5 %
    assert abs(float(np.mean(noise))) < 5 * 5e-6 / math.sqrt(len(noise))
    bad = rosdrill("simulate", "--out", "x", "--sensor", "bench:-1", cwd=tmp_path)
    assert bad.returncode == 2 and "--sensor" in bad.stderr and not (tmp_path / "x").exists()


def test_simulate_quantises_edges_to_a_capture_timer(tmp_path: Path) -> None:
    """--edge-resolution-s: each edge at the first tick at or after it (never before the
    sample that reads it: the run still loads, its edges agreeing with its counts)."""
    for name, extra in (("exact", []), ("timer", ["--edge-resolution-s", "1e-6"])):
        res = rosdrill("simulate", "--out", name, "--rerun", "none", *extra, cwd=tmp_path)
        assert res.returncode == 0, res.stderr
    exact = load_run(tmp_path / "exact" / "run.csv").edges
    timer = load_run(tmp_path / "timer" / "run.csv").edges
    assert exact is not None and timer is not None and len(exact) == len(timer) > 100
    lag = timer.time_s - exact.time_s
    assert np.all(lag >= -1e-12) and np.all(lag <= 1e-6 + 1e-12)
    ticks = timer.time_s / 1e-6
    assert np.max(np.abs(ticks - np.round(ticks))) < 1e-6
    np.testing.assert_array_equal(timer.counts_after, exact.counts_after)
    bad = rosdrill("simulate", "--out", "x", "--edge-resolution-s", "0", cwd=tmp_path)
    assert bad.returncode == 2 and "--edge-resolution-s" in bad.stderr and not (tmp_path / "x").exists()

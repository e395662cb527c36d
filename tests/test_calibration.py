"""Calibration: the EMPS benchmark's published results, undeclared effects, bad input."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rosdrill.identify.bench import bench_run, draw_hidden
from rosdrill.identify.calibration import calibrate
from rosdrill.identify.library import EFFECTS
from rosdrill.identify.report import public_report, write_report
from rosdrill.sim.encoder import Encoder

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "emps"
EMPS = SHARED / "DATA_EMPS.mat"
PULSES = SHARED / "DATA_EMPS_PULSES.mat"
needs_emps = pytest.mark.skipif(not EMPS.exists(), reason="../shared/data/emps not present")


@needs_emps
def test_emps_finds_coulomb_and_offset_and_lands_on_the_published_parameters() -> None:
    r = public_report(
        calibrate(EMPS, validate=PULSES, nominal=["inertia", "viscous_damping"], simulate=False)
    )
    assert r["effects_added"][:1] == ["coulomb_friction"]
    added = [s for s in r["steps"] if s["action"] == "added"]
    assert [s["effect"] for s in added[:2]] == ["coulomb_friction", "torque_bias"]
    model = added[1]["model"]
    published = {
        "mass_kg": 95.1089,
        "viscous_N_s_per_m": 203.5034,
        "coulomb_N": 20.3935,
        "torque_bias_N": -3.1648,
    }
    for key, value in published.items():
        assert model[key] == pytest.approx(value, rel=0.01), key
    # Relative errors: about 18 % before (inertia and viscous only), 4.08 % after on the
    # estimation run and 5.98 % on the validation run (published).
    assert 17.0 < r["error_before_estimation"] < 19.0
    assert added[1]["estimation_error"] == pytest.approx(4.08, abs=0.15)
    assert added[1]["held_out_error"] == pytest.approx(5.98, abs=0.1)
    # Asymmetric friction on top of Coulomb and offset: published 3.11 % on the estimation run.
    asym_est = r["candidates_estimation_error"]["asymmetric_friction"][2]
    assert asym_est == pytest.approx(3.11, abs=0.15)
    assert (
        r["candidates"]["asymmetric_friction"][2] < added[1]["held_out_error"]
    )  # it helps on validation too
    assert r["unexplained"] is not None  # the authors' flexibility: structure remains


#: (hidden effect, parameter key in the report, hidden parameter key, relative tolerance)
RECOVERY = [
    ("torque_bias", "torque_bias_Nm", "torque_bias", 0.02),
    ("torsional_stiffness", "stiffness_Nm_per_rad", "stiffness", 0.03),
    ("command_saturation", "saturation_V", "saturation", 0.02),
    ("cogging_torque", "cogging_Nm", "cogging", 0.05),
    ("periodic_disturbance", "disturbance_Nm", "disturbance", 0.05),
    ("encoder_hysteresis", "encoder_hysteresis_rad", "hysteresis", 0.10),
]


@pytest.fixture(scope="module")
def bench(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """One bench run per case (seeded), calibrated without being told the effect."""
    root = tmp_path_factory.mktemp("bench")
    cases: dict[str, dict[str, Any]] = {"none": {}}
    for name in [c[0] for c in RECOVERY] + [
        "stribeck_friction",
        "asymmetric_friction",
        "motor_inductance",
        "input_delay",
    ]:
        cases[name] = {name: draw_hidden(name, np.random.default_rng(11))}
    rng = np.random.default_rng(12)
    cases["two"] = {
        "torque_bias": draw_hidden("torque_bias", rng),
        "periodic_disturbance": draw_hidden("periodic_disturbance", rng),
    }
    out: dict[str, Any] = {}
    for name, hidden in [*cases.items(), ("second_mode", None)]:
        rec = bench_run(hidden or {}, seed=4, second_mode=name == "second_mode")
        rec.save(root / name)
        out[name] = (
            hidden,
            public_report(calibrate(root / f"{name}.csv", simulate=False)),
            root / f"{name}.csv",
        )
    return out


@pytest.mark.slow
def test_run_without_extra_effect_adds_nothing(bench: dict[str, Any]) -> None:
    _, r, _ = bench["none"]
    assert r["effects_added"] == []
    assert r["unexplained"] is None
    assert r["error_after"] == r["error_before"] < 0.5
    # a multisine the loop follows: almost no sample in dither (2 % measured), no caution
    assert r["processing"]["dither_share"] < 0.1 and r["cautions"] == []


@pytest.mark.slow
@pytest.mark.parametrize(("effect", "key", "hidden_key", "tol"), RECOVERY)
def test_hidden_effect_is_named_recovered_and_explained(
    bench: dict[str, Any], effect: str, key: str, hidden_key: str, tol: float
) -> None:
    hidden, r, _ = bench[effect]
    assert effect in r["effects_added"], r["effects_added"]
    assert r["parameters"][key] == pytest.approx(hidden[effect][hidden_key], rel=tol)
    base = bench["none"][1]["error_after"]
    if effect != "encoder_hysteresis":
        assert r["error_before"] > 2 * base  # the effect was visible
    assert r["error_after"] < 1.5 * base + 0.05  # and is gone: the level of the run without it
    if effect == "encoder_hysteresis":
        assert r["encoder_mismatch_after"] < 0.5 * r["encoder_mismatch_before"]


@pytest.mark.slow
def test_asymmetric_friction_is_named_and_its_asymmetry_recovered(bench: dict[str, Any]) -> None:
    hidden, r, _ = bench["asymmetric_friction"]
    assert "asymmetric_friction" in r["effects_added"]
    p = r["parameters"]
    h = hidden["asymmetric_friction"]
    assert p["viscous_pos_Nm_s_per_rad"] - p["viscous_neg_Nm_s_per_rad"] == pytest.approx(
        h["viscous_extra_pos"], rel=0.05
    )
    # The Coulomb part of the asymmetry is the smaller signal of the two: 20 %.
    assert p["coulomb_pos_Nm"] - p["coulomb_neg_Nm"] == pytest.approx(h["coulomb_extra_pos"], rel=0.2)
    assert r["error_after"] < 1.5 * bench["none"][1]["error_after"] + 0.05


LAG_OR_DELAY = {
    "motor_inductance": ("electrical_time_constant", "electrical_time_constant_s"),
    "input_delay": ("delay", "input_delay_s"),
}


@pytest.mark.slow
@pytest.mark.parametrize("effect", sorted(LAG_OR_DELAY))
def test_lag_or_delay_is_found_or_reported_as_indistinguishable(bench: dict[str, Any], effect: str) -> None:
    """At these frequencies (omega tau <= 0.16) a lag and a delay look alike: the report
    must name the hidden one, or name the other and say the two cannot be told apart;
    either way its time constant is the hidden one within 25 %."""
    hidden, r, _ = bench[effect]
    tau = hidden[effect][LAG_OR_DELAY[effect][0]]
    other = next(n for n in LAG_OR_DELAY if n != effect)
    found = effect if effect in r["effects_added"] else other
    assert found in r["effects_added"], r["effects_added"]
    if found == other:
        assert any(effect in n and other in n for n in r["look_alike"]), r["look_alike"]
    assert r["parameters"][LAG_OR_DELAY[found][1]] == pytest.approx(tau, rel=0.25)
    assert r["error_after"] < 1.5 * bench["none"][1]["error_after"] + 0.05


@pytest.mark.slow
def test_stribeck_friction_is_named_with_its_level(bench: dict[str, Any]) -> None:
    hidden, r, _ = bench["stribeck_friction"]
    assert "stribeck_friction" in r["effects_added"]
    assert r["parameters"]["stribeck_Nm"] == pytest.approx(hidden["stribeck_friction"]["stribeck"], rel=0.10)
    assert r["parameters"]["stribeck_velocity_rad_s"] == pytest.approx(
        hidden["stribeck_friction"]["stribeck_velocity"], rel=0.25
    )
    assert r["error_after"] < 0.85 * r["error_before"]


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="with a friction level at rest of 3x F_c the residual after the Stribeck fit stays near 3x the "
    "clean level: the IDIM's friction columns miss the plant's friction under 1 rad/s, which the drill "
    "passes through at its reversals (it stops at few: scripts/friction_impulses.py --legacy --stuck; with "
    "the plant's own friction in the column, from the momentum balance, 0.072 %: --legacy); not resolved "
    "(README, 'What falls short')",
)
def test_stribeck_residual_falls_to_the_clean_level(bench: dict[str, Any]) -> None:
    _, r, _ = bench["stribeck_friction"]
    assert r["error_after"] < 1.5 * bench["none"][1]["error_after"] + 0.05


@pytest.mark.slow
def test_two_hidden_effects_are_both_found(bench: dict[str, Any]) -> None:
    hidden, r, _ = bench["two"]
    assert {"torque_bias", "periodic_disturbance"} <= set(r["effects_added"])
    assert r["parameters"]["torque_bias_Nm"] == pytest.approx(hidden["torque_bias"]["torque_bias"], rel=0.03)
    assert r["parameters"]["disturbance_frequency_hz"] == pytest.approx(
        hidden["periodic_disturbance"]["disturbance_frequency"], rel=0.005
    )
    assert r["error_after"] < 1.5 * bench["none"][1]["error_after"] + 0.05


@pytest.mark.slow
def test_effect_outside_the_library_is_reported_unexplained(bench: dict[str, Any]) -> None:
    _, r, _ = bench["second_mode"]
    assert r["unexplained"] is not None and "structure remains" in r["unexplained"]
    assert r["error_after"] > 3 * bench["none"][1]["error_after"]  # no claim of a fit


@pytest.mark.slow
def test_report_files_and_calibrated_model_run_in_simulate(bench: dict[str, Any], tmp_path: Path) -> None:
    _, _, path = bench["torque_bias"]
    out = tmp_path / "rep"
    res = subprocess.run(
        [sys.executable, "-m", "rosdrill", "calibrate", str(path), "--report", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    rep = json.loads((out / "report.json").read_text())
    for key in (
        "metric",
        "error_before",
        "error_after",
        "effects_added",
        "steps",
        "parameters",
        "uncertainty",
        "candidates",
        "encoder_mismatch_before",
        "encoder_mismatch_after",
        "residual_white",
        "unexplained",
    ):
        assert key in rep, key
    for key in ("inertia_kg_m2", "viscous_Nm_s_per_rad", "coulomb_Nm"):
        assert key in rep["parameters"]
    assert "calibrated from" in (out / "calibrated.xml").read_text()
    assert (out / "report.md").read_text().startswith("# Calibration of")
    from rerun.chunk import RrdReader

    entities = {str(c.entity_path) for c in RrdReader(out / "calibration.rrd").stream()}
    added = rep["effects_added"]
    assert {"/torque/measured", "/torque/model/nominal", "/residual/nominal", "/steps"} <= entities
    torque_steps = [s for s in rep["steps"] if s["effect"] != "encoder_hysteresis"]
    residuals = sorted(e for e in entities if e.startswith("/residual/step"))
    assert len(residuals) == len(torque_steps)  # one residual after each torque-space step
    assert all(
        any(e.endswith(f"_{name}") for e in residuals) for name in added if name != "encoder_hysteresis"
    )
    cfg = tmp_path / "c.toml"
    cfg.write_text(f'[plant]\nmodel = "{out / "calibrated.xml"}"\n[loop]\nduration_s = 0.02\n')
    sim = subprocess.run(
        [
            sys.executable,
            "-m",
            "rosdrill",
            "simulate",
            "--config",
            str(cfg),
            "--out",
            str(tmp_path / "s"),
            "--rerun",
            "none",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert sim.returncode == 0, sim.stderr


def _good_run(tmp: Path, name: str = "r") -> Path:
    rec = bench_run({}, seed=1, duration_s=0.3)
    rec.save(tmp / name)
    return tmp / f"{name}.csv"


def _rewrite(csv: Path, fn) -> None:  # type: ignore[no-untyped-def]
    lines = csv.read_text().splitlines()
    csv.write_text("\n".join(fn(lines)) + "\n")


@pytest.mark.parametrize(
    "case", ["missing column", "non-uniform time", "nan", "count jump", "sidecar", "too short"]
)
def test_bad_input_gets_a_message_exit_2_and_no_report(tmp_path: Path, case: str) -> None:
    csv = _good_run(tmp_path)
    if case == "missing column":

        def drop(lines: list[str]) -> list[str]:
            head = lines[0].split(",")
            i = head.index("command_V")  # a required column (without angle_ref_rad a run is encoder-only)
            return [",".join(v for j, v in enumerate(row.split(",")) if j != i) for row in lines]

        _rewrite(csv, drop)
        field = "command_V"
    elif case == "non-uniform time":
        _rewrite(
            csv,
            lambda ls: (
                ls[:10]
                + [ls[10].replace(ls[10].split(",")[0], str(float(ls[10].split(",")[0]) + 1e-5), 1)]
                + ls[11:]
            ),
        )
        field = "time"
    elif case == "nan":
        _rewrite(csv, lambda ls: ls[:20] + [ls[20].replace(ls[20].split(",")[1], "nan", 1)] + ls[21:])
        field = "NaN"
    elif case == "count jump":

        def jump(lines: list[str]) -> list[str]:
            head = lines[0].split(",")
            i = head.index("encoder_counts")
            row = lines[30].split(",")
            row[i] = str(int(row[i]) + 3)
            return lines[:30] + [",".join(row)] + lines[31:]

        _rewrite(csv, jump)
        field = "at most one count"
    elif case == "sidecar":
        side = json.loads(csv.with_suffix(".json").read_text())
        side["counts_per_rev"] = 1000
        csv.with_suffix(".json").write_text(json.dumps(side))
        field = "consistent"
    else:
        rec = bench_run({}, seed=1, duration_s=0.02)
        rec.save(tmp_path / "short")
        csv = tmp_path / "short.csv"
        field = "long enough"
    out = tmp_path / "report"
    res = subprocess.run(
        [sys.executable, "-m", "rosdrill", "calibrate", str(csv), "--report", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 2, (res.stdout, res.stderr)
    assert field in res.stderr and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_effect_library_has_every_candidate_the_issue_names() -> None:
    names = {
        "torque_bias",
        "torsional_stiffness",
        "stribeck_friction",
        "asymmetric_friction",
        "input_delay",
        "motor_inductance",
        "command_saturation",
        "cogging_torque",
        "periodic_disturbance",
        "encoder_hysteresis",
    }
    assert names <= set(EFFECTS)
    assert {"inertia", "viscous_damping", "coulomb_friction"} <= set(EFFECTS)


def test_hysteretic_encoder_closed_form() -> None:
    delta = 2 * math.pi / 4000
    a, h = 0.4 * delta, 0.2 * delta
    theta = np.concatenate([np.linspace(0, 3 * delta, 301), np.linspace(3 * delta, -2 * delta, 501)])
    c = Encoder(4000, a, h).count_sequence(theta)
    up = theta[:301]
    # Going up, count k is reached at k delta - a + h/2; going down it is left at k delta - a - h/2.
    assert np.all(c[:301] == np.floor((up + a - h / 2) / delta))
    down = theta[301:]
    assert np.all(c[301:] == np.floor((down + a + h / 2) / delta))


def test_a_friction_level_fitted_below_zero_is_held_at_zero_in_the_mjcf_and_named(tmp_path: Path) -> None:
    """On step-and-hold runs the IDIM can fit a negative viscous damping (9 of the 12
    step-and-hold runs of the tenth bench family). The MJCF holds it at 0, as the
    simulated model does, its header and the report say so, and a physical fit is
    written as fitted."""
    import dataclasses

    import mujoco

    result = calibrate(_good_run(tmp_path), simulate=False)
    fitted = result.parameters
    assert fitted["viscous_Nm_s_per_rad"] > 0 and fitted["coulomb_Nm"] > 0

    def drill(xml: str) -> tuple[float, float]:
        m = mujoco.MjModel.from_xml_string(xml)
        dof = m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "drill")]
        return float(m.dof_damping[dof]), float(m.dof_frictionloss[dof])

    write_report(result, tmp_path / "as_fitted")
    got = drill((tmp_path / "as_fitted" / "calibrated.xml").read_text())
    assert got == pytest.approx((fitted["viscous_Nm_s_per_rad"], fitted["coulomb_Nm"]), rel=1e-5)
    assert json.loads((tmp_path / "as_fitted" / "report.json").read_text())["held_at_zero"] == {}

    negative = dataclasses.replace(result, parameters={**fitted, "viscous_Nm_s_per_rad": -3e-5})
    write_report(negative, tmp_path / "held")
    xml = (tmp_path / "held" / "calibrated.xml").read_text()
    assert drill(xml) == pytest.approx((0.0, fitted["coulomb_Nm"]), rel=1e-5)
    assert "Held at 0, fitted below zero (not a physical model): viscous_Nm_s_per_rad -3e-05" in xml
    rep = json.loads((tmp_path / "held" / "report.json").read_text())
    assert rep["held_at_zero"] == {"viscous_Nm_s_per_rad": -3e-5}
    assert rep["parameters"]["viscous_Nm_s_per_rad"] == -3e-5  # the fit is reported as it came out
    md = (tmp_path / "held" / "report.md").read_text()
    assert "fitted below zero, not a physical model: viscous_Nm_s_per_rad = -3e-05" in md


def test_write_report_is_complete(tmp_path: Path) -> None:
    csv = _good_run(tmp_path)
    report = calibrate(csv, simulate=False)
    paths = write_report(report, tmp_path / "rep")
    assert {p.name for p in paths} >= {"report.json", "report.md", "calibrated.xml", "residual.png"}
    assert not any(p.name.startswith(".") for p in (tmp_path / "rep").iterdir())

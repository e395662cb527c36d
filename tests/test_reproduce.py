"""Every claim of the paper, reproduced by simulation (--quick), with stated tolerances."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

DELTA_DEG = 0.09


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    out = tmp_path_factory.mktemp("reproduce")
    res = subprocess.run(
        [sys.executable, "-m", "rosdrill", "reproduce", "--out", str(out), "--quick"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    return out, json.loads((out / "reproduce.json").read_text())


def test_every_claim_writes_its_figure(reproduced: tuple[Path, dict[str, Any]]) -> None:
    out, r = reproduced
    for claim in r["claims"].values():
        png = out / claim["figure"]
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        umask = os.umask(0)
        os.umask(umask)
        assert png.stat().st_mode & 0o777 == 0o666 & ~umask  # like every other output file
    assert (out / "fig6.rrd").stat().st_size > 0
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")]


def test_fig3_steps_at_delta_minus_a_and_minus_a(reproduced: tuple[Path, dict[str, Any]]) -> None:
    r = reproduced[1]
    assert r["fig3_first_step_max_error_rad"] <= r["fig3_grid_rad"]  # within the plotting grid
    for frac, steps in r["claims"]["fig3"]["fig3_first_steps"].items():
        a_deg = float(frac) * DELTA_DEG
        assert steps["first_up_deg"] == pytest.approx(DELTA_DEG - a_deg, abs=1e-4)
        assert steps["first_down_deg"] == pytest.approx(-a_deg, abs=1e-4)


def test_stroke_error_spans_zero_to_32_5_percent(reproduced: tuple[Path, dict[str, Any]]) -> None:
    r = reproduced[1]
    # The supremum is 32.5 % at A12 -> 3 Delta, reached with vanishing probability;
    # 2e4 draws come within 1 point of it (expected gap ~0.5 points).
    assert 31.5 < r["stroke_error_max_pct"] <= 32.5
    assert r["stroke_error_min_pct"] < 0.5
    lo, hi = r["stroke_a12_range_deg"]
    assert 3 * DELTA_DEG < lo < 3.05 * DELTA_DEG and 4.95 * DELTA_DEG < hi < 5 * DELTA_DEG


def test_proposition_1_has_no_violation_in_1e5_draws(reproduced: tuple[Path, dict[str, Any]]) -> None:
    r = reproduced[1]
    assert r["prop1_trials"] >= 100_000
    assert r["prop1_violations"] == 0
    assert r["eq6_violations"] == 0
    assert r["prop1_symmetric_draws"] > 10_000  # both sides of the iff are exercised


def test_eq20_matches_the_integrated_mean(reproduced: tuple[Path, dict[str, Any]]) -> None:
    r = reproduced[1]
    assert r["c0_max_abs_error_rad"] < r["c0_integration_bound_rad"]
    assert r["c0_sign_matches_eb"] and r["c0_increases_with_abs_eb"]
    assert r["eq19_as_printed_sign_agreement"] == 0.0  # the README's erratum: (19) has the opposite sign


def test_eq4_error_shrinks_with_timing_resolution(reproduced: tuple[Path, dict[str, Any]]) -> None:
    e = reproduced[1]["eq4_rel_error"]
    assert e["edges_hermite_physics_step"] < 1e-6
    # A 1 us timer: |dA12|/A12 <~ omega * 1 us * tan(omega w) / 2 per dwell, about 1e-3 here.
    assert e["edges_timer_1us"] < 3e-3
    assert e["samples_100kHz"] < e["samples_20kHz"] < e["samples_10kHz"]
    # One sample period of dwell error: omega T_s tan(omega w) ~ 0.08 at 20 kHz (w ~ 150 us).
    assert e["samples_20kHz"] < 0.12
    assert e["samples_100kHz"] < 0.025


def test_fig6_bias_stays_within_eps_half_of_the_ideal_bias(reproduced: tuple[Path, dict[str, Any]]) -> None:
    r = reproduced[1]
    assert r["fig6_a12_deg"] == pytest.approx(0.31, abs=0.01)
    assert r["fig6_eps_half_deg"] == pytest.approx(0.02, abs=0.003)
    assert r["fig6_bias_excursion_max_deg"] < r["fig6_eps_half_deg"]
    assert r["fig6_four_step_symmetric_fraction"] == 1.0
    assert not math.isnan(r["prop2_sign_agreement"])


def test_proposition_2_restoring_sign_in_the_loop(reproduced: tuple[Path, dict[str, Any]]) -> None:
    r = reproduced[1]
    assert r["prop2_sign_agreement_4cycle_mean"] >= 0.95
    assert r["prop2_sign_agreement"] > 0.6
    assert r["prop2_corr_c0_eb"] > 0.3

"""The paper's formulas against densely simulated readings, and the descriptors on runs."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rosdrill.analysis import closed_forms as analysis
from rosdrill.analysis.descriptors import describe, estimate_frequency
from rosdrill.io.errors import InputError
from rosdrill.io.record import EdgeEvents, RunRecord
from rosdrill.sim.encoder import Encoder

DELTA = 2 * math.pi / 4000
F = 500.0
W = 2 * math.pi * F


def dense_dwell(
    a12: float, bias: float, a: float, n_time: int = 2**20
) -> tuple[int, int, float, float, float]:
    """Top/bottom counts, half dwell times and mean reading of one cycle, densely sampled."""
    t = (np.arange(n_time) + 0.5) / n_time / F
    theta = bias + 0.5 * a12 * np.sin(W * t)
    c = np.floor((theta + a) / DELTA)
    top, bot = int(c.max()), int(c.min())
    dt = 1 / F / n_time
    w1 = np.sum(c == top) * dt / 2
    w2 = np.sum(c == bot) * dt / 2
    return top, bot, w1, w2, float(DELTA * c.mean())


@given(
    n=st.integers(min_value=1, max_value=4),
    x=st.floats(min_value=0.05, max_value=0.95),
    a_frac=st.floats(min_value=0.02, max_value=0.98),
    y=st.floats(min_value=-0.9, max_value=0.9),
)
@settings(max_examples=40, deadline=None)
def test_generalised_eq4_and_bias_error_on_dense_readings(n: int, x: float, a_frac: float, y: float) -> None:
    """A12 = 2(2n-1)Delta/(cos w w1 + cos w w2) and E_b = A12 (cos w w2 - cos w w1)/4."""
    a12 = (2 * n - 1 + 2 * x) * DELTA  # inside ((2n-1) Delta, (2n+1) Delta)
    a = a_frac * DELTA
    eps = float(analysis.epsilon(a12, DELTA))
    bias = float(analysis.ideal_bias(DELTA, a)) + y * eps / 2  # inside Prop. 1's interval
    top, bot, w1, w2, _ = dense_dwell(a12, bias, a)
    assert (top, bot) == (n, -n)
    rec = float(analysis.reconstruct_a12(w1, w2, F, top - bot, DELTA))
    # Dwell resolution 1/(F 2^20) s gives |d A12| <~ A12 omega dt: stated bound 1e-5 relative.
    assert rec == pytest.approx(a12, rel=1e-5)
    eb = float(analysis.reconstruct_bias_error(w1, w2, F, rec))
    assert eb == pytest.approx(bias - float(analysis.ideal_bias(DELTA, a)), abs=1e-5 * a12)


def test_reconstruction_holds_for_an_asymmetric_reading() -> None:
    """m = c_max - c_min counts, any split: A12 = 2 (m - 1) Delta / (cos + cos)."""
    a12, a = 4.4 * DELTA, 0.3 * DELTA
    bias = 0.9 * DELTA  # far off the ideal bias: reading +3 / -2
    top, bot, w1, w2, _ = dense_dwell(a12, bias, a)
    assert top != -bot
    rec = float(analysis.reconstruct_a12(w1, w2, F, top - bot, DELTA))
    assert rec == pytest.approx(a12, rel=1e-5)
    # E_b with the (c_max + c_min) delta / 2 term: the bias error of an asymmetric reading.
    eb = float(analysis.reconstruct_bias_error(w1, w2, F, rec, top + bot, DELTA))
    assert eb == pytest.approx(bias - float(analysis.ideal_bias(DELTA, a)), abs=1e-5 * a12)


@pytest.mark.parametrize("n", [1, 2, 3])
def test_eq20_matches_the_dense_mean_of_the_reading(n: int) -> None:
    a12 = (2 * n - 0.6) * DELTA
    eps = float(analysis.epsilon(a12, DELTA))
    for eb in np.linspace(-0.45 * eps, 0.45 * eps, 7):
        _, _, _, _, mean = dense_dwell(a12, eb, DELTA / 2)  # a_eq = Delta/2 + E_b, theta = A sin
        # Midpoint rule with 2^20 samples: error <= (4n edges) Delta / 2^20.
        assert float(analysis.c0_eq20(eb, a12, DELTA, n=n)) == pytest.approx(mean, abs=4 * n * DELTA / 2**20)


def test_epsilon_band_and_ideal_bias_closed_forms() -> None:
    assert float(analysis.epsilon(3.25 * DELTA, DELTA)) == pytest.approx(0.25 * DELTA)
    assert float(analysis.epsilon(4.75 * DELTA, DELTA)) == pytest.approx(0.25 * DELTA)
    assert float(analysis.epsilon(3.4444 * DELTA, DELTA)) == pytest.approx(0.4444 * DELTA)
    assert list(analysis.stroke_band(np.array([1.5, 2.9, 3.1, 4.99, 5.01]) * DELTA, DELTA)) == [1, 1, 2, 2, 3]
    assert float(analysis.ideal_bias(DELTA, DELTA / 2)) == 0.0
    assert float(analysis.ideal_bias(DELTA, 0.25 * DELTA)) == pytest.approx(0.25 * DELTA)


def sinusoid_run(
    a12: float, bias: float, a: float, rate_hz: float, freq_hz: float, cycles: float, with_edges: bool
) -> RunRecord:
    enc = Encoder(4000, a)
    w = 2 * math.pi * freq_hz
    t = np.arange(0, cycles / freq_hz, 1 / rate_hz)
    th = bias + 0.5 * a12 * np.sin(w * t + 0.4)
    edges = None
    if with_edges:
        h = 1e-6
        tg = np.arange(0, cycles / freq_hz + h, h)
        thg = bias + 0.5 * a12 * np.sin(w * tg + 0.4)
        om = 0.5 * a12 * w * np.cos(w * tg + 0.4)
        cg = enc.counts(thg)
        idx = np.nonzero(cg[1:] != cg[:-1])[0]
        edges = EdgeEvents.concatenate(
            [enc.edges_in_step(tg[i], tg[i + 1], thg[i], thg[i + 1], om[i], om[i + 1]) for i in idx]
        )
    return RunRecord(
        t, np.zeros(len(t)), enc.counts(th), 4000, 0.01, angle_true_rad=th, edges=edges, offset_angle_rad=a
    )


def test_descriptors_on_a_foreign_rate_estimate_the_frequency_and_the_motion() -> None:
    """A bench-like run: 433 Hz, sampled at 7 kHz, no edges, frequency not given."""
    a12, a = 3.6 * DELTA, 0.35 * DELTA
    bias = float(analysis.ideal_bias(DELTA, a)) + 0.1 * DELTA
    rec = sinusoid_run(a12, bias, a, 7000.0, 433.0, 60, with_edges=False)
    d = describe(rec)
    assert d.frequency_source == "encoder" and d.dwell_source == "samples"
    assert d.frequency_hz == pytest.approx(433.0, rel=1e-4)
    m = d.mean()
    assert m["a_enc_counts"] == 4 and m["symmetric"] == 1.0
    assert m["a12_true_rad"] == pytest.approx(a12, rel=2e-3)  # parabolic peak refinement at 16 samples/cycle
    assert m["bias_true_rad"] == pytest.approx(bias, abs=2e-3 * a12)
    # Sampled dwell times: eq. (4) within the sample-period bound (two dwells off by
    # up to one sample each: |dA12|/A12 <= omega T_s tan(omega w)); checked loosely here.
    assert m["a12_reconstructed_rad"] == pytest.approx(a12, rel=0.1)


def test_descriptors_with_edges_reconstruct_exactly() -> None:
    a12, a = 4.3 * DELTA, 0.7 * DELTA
    bias = float(analysis.ideal_bias(DELTA, a)) - 0.2 * float(analysis.epsilon(a12, DELTA))
    rec = sinusoid_run(a12, bias, a, 20_000.0, F, 10, with_edges=True)
    d = describe(rec, F)
    assert d.dwell_source == "edges"
    for c in d.cycles:
        v = c.values
        assert v["a12_reconstructed_rad"] == pytest.approx(a12, rel=1e-8)
        assert v["bias_error_rad"] == pytest.approx(
            bias - float(analysis.ideal_bias(DELTA, a)), abs=1e-9 * a12
        )
        assert v["in_prop1_interval"] is True
        # DC of the reading from edge times vs eq. (20) at the exact stroke and bias.
        eb_exact = bias - float(analysis.ideal_bias(DELTA, a))
        assert v["c0_measured_rad"] == pytest.approx(
            float(analysis.c0_eq20(eb_exact, a12, DELTA)), abs=1e-8 * DELTA
        )
        # The true stroke from 40 samples a cycle with parabolic peak refinement: the
        # parabola's error on a cosine peak is below (omega T_s)^4 / 24 relative.
        assert v["a12_true_rad"] == pytest.approx(a12, rel=(W / 20_000.0) ** 4 / 24)


def test_frequency_estimate_is_unbiased_for_a_pure_sinusoid() -> None:
    t = np.arange(2000) / 20_000.0
    assert estimate_frequency(t, np.sin(2 * math.pi * 500.0 * t + 0.3)) == pytest.approx(500.0, rel=1e-8)


def test_descriptors_refuse_a_frequency_above_nyquist() -> None:
    rec = sinusoid_run(3.6 * DELTA, 0.0, 0.5 * DELTA, 800.0, 100.0, 20, with_edges=False)
    with pytest.raises(InputError, match="Nyquist"):
        describe(rec, 500.0)


def test_descriptors_cli_writes_the_documented_json(tmp_path: Path) -> None:
    rec = sinusoid_run(3.8 * DELTA, 0.0, 0.5 * DELTA, 20_000.0, F, 20, with_edges=True)
    rec.save(tmp_path / "s")
    out = tmp_path / "d.json"
    res = subprocess.run(
        [sys.executable, "-m", "rosdrill", "descriptors", str(tmp_path / "s.csv"), "--json", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    data = json.loads(out.read_text())
    for key in (
        "a_enc_counts",
        "n_steps",
        "symmetric",
        "w1_s",
        "w2_s",
        "a12_reconstructed_rad",
        "bias_error_rad",
        "a12_true_rad",
        "bias_true_rad",
    ):
        assert key in data["mean"], key
        assert key in data["cycles"][0], key
    assert data["frequency_source"] == "reference" or data["frequency_source"] == "encoder"
    # Frequency estimated from the counts (~1e-5 relative), which enters omega w.
    assert data["mean"]["a12_reconstructed_rad"] == pytest.approx(3.8 * DELTA, rel=1e-4)
    bad = subprocess.run(
        [sys.executable, "-m", "rosdrill", "descriptors", str(tmp_path / "s.csv"), "--frequency-hz", "-3"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode == 2 and "--frequency-hz" in bad.stderr and "Traceback" not in bad.stderr

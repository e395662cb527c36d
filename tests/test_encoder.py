"""The offset-angle encoder against its closed form, and its edge times."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rosdrill.io.errors import InputError
from rosdrill.sim.encoder import Encoder

CPR = 4000
DELTA = 2 * math.pi / CPR


def test_reading_is_the_closed_form() -> None:
    rng = np.random.default_rng(1)
    for a in (1e-9, 0.25 * DELTA, 0.5 * DELTA, 0.9 * DELTA, DELTA * (1 - 1e-9)):
        enc = Encoder(CPR, a)
        theta = rng.uniform(-10 * DELTA, 10 * DELTA, 10_000)
        np.testing.assert_array_equal(enc.reading(theta), DELTA * np.floor((theta + a) / DELTA))
        assert [enc.count(x) for x in theta[:200]] == list(enc.counts(theta[:200]))


def test_edges_lie_at_k_delta_minus_a() -> None:
    a = 0.3 * DELTA
    enc = Encoder(CPR, a)
    for k in range(-3, 4):
        edge = k * DELTA - a
        assert enc.count(edge + 1e-12) == k
        assert enc.count(edge - 1e-12) == k - 1
        assert enc.edge_angle(k) == pytest.approx(edge, abs=1e-18)
    # The paper's trigger angles: Delta - a, 2 Delta - a clockwise; -a, -Delta - a counter-clockwise.
    assert enc.count(0.0) == 0
    assert enc.count(DELTA - a + 1e-12) == 1 and enc.count(-a - 1e-12) == -1


def test_quantizer_is_the_half_resolution_offset() -> None:
    q = Encoder.quantizer(CPR)
    assert q.offset_angle_rad == pytest.approx(DELTA / 2)
    theta = np.random.default_rng(2).uniform(-5 * DELTA, 5 * DELTA, 10_000)
    np.testing.assert_array_equal(q.reading(theta), DELTA * np.round(theta / DELTA))
    # Odd symmetry of Fig. 3(a) away from the step points.
    np.testing.assert_array_equal(q.reading(theta), -q.reading(-theta))


@given(
    a_frac=st.floats(min_value=1e-6, max_value=1 - 1e-6),
    theta=st.floats(min_value=-1.0, max_value=1.0),
    dtheta=st.floats(min_value=0.0, max_value=0.1),
)
@settings(max_examples=400, deadline=None)
def test_reading_is_monotone_and_within_a_minus_delta_and_a(
    a_frac: float, theta: float, dtheta: float
) -> None:
    enc = Encoder(CPR, a_frac * DELTA)
    a = enc.offset_angle_rad
    r0 = float(enc.reading(theta))
    r1 = float(enc.reading(theta + dtheta))
    assert r1 >= r0
    err = r0 - theta
    tol = 1e-12  # floating-point rounding of theta + a near an edge
    assert a - DELTA - tol < err <= a + tol


def test_random_offset_is_uniform_in_open_interval_and_seeded() -> None:
    draws = np.array(
        [Encoder.with_random_offset(CPR, np.random.default_rng(s)).offset_angle_rad for s in range(2000)]
    )
    assert np.all((draws > 0) & (draws < DELTA))
    # Uniform: mean Delta/2 within 4 standard errors (Delta/sqrt(12 n)).
    assert abs(draws.mean() - DELTA / 2) < 4 * DELTA / math.sqrt(12 * len(draws))
    a1 = Encoder.with_random_offset(CPR, np.random.default_rng(7)).offset_angle_rad
    a2 = Encoder.with_random_offset(CPR, np.random.default_rng(7)).offset_angle_rad
    assert a1 == a2


@pytest.mark.parametrize("a", [0.0, DELTA, -0.1 * DELTA, 1.5 * DELTA, math.nan])
def test_offset_outside_open_interval_is_refused(a: float) -> None:
    with pytest.raises(InputError, match="offset_angle"):
        Encoder(CPR, a)


@pytest.mark.parametrize("cpr", [0, -4000])
def test_non_positive_resolution_is_refused(cpr: int) -> None:
    with pytest.raises(InputError, match="counts_per_rev"):
        Encoder(cpr, 1e-4)


def analytic_crossings(amp: float, omega: float, a: float, t_end: float) -> list[tuple[float, int, float]]:
    """(time, counts_after, |speed|/peak speed) of every edge of amp sin(omega t) on (0, t_end)."""
    out = []
    period = 2 * math.pi / omega
    k_min = math.ceil((-amp + a) / DELTA)
    k_max = math.floor((amp + a) / DELTA)
    for k in range(k_min, k_max + 1):
        level = k * DELTA - a
        if abs(level) >= amp:
            continue
        s = math.asin(level / amp)
        up = s / omega  # rising crossing
        down = (math.pi - s) / omega  # falling crossing
        speed = math.sqrt(1 - (level / amp) ** 2)
        for c in range(int(t_end / period) + 2):
            for t, after in ((up + c * period, k), (down + c * period, k - 1)):
                if 0 < t < t_end:
                    out.append((t, after, speed))
    return sorted(out)


@pytest.mark.parametrize("a_frac", [0.13, 0.5, 0.77])
def test_edge_times_of_a_sinusoid_within_1_us(a_frac: float) -> None:
    """0.2 deg, 500 Hz sinusoid, physics steps of the model (2.5e-5 s): capture times vs asin."""
    amp, omega, h = math.radians(0.2), 2 * math.pi * 500.0, 2.5e-5
    enc = Encoder(CPR, a_frac * DELTA)
    t_end = 0.01
    times, after = [], []
    for i in range(round(t_end / h)):
        t0, t1 = i * h, (i + 1) * h
        ev = enc.edges_in_step(
            t0,
            t1,
            amp * math.sin(omega * t0),
            amp * math.sin(omega * t1),
            amp * omega * math.cos(omega * t0),
            amp * omega * math.cos(omega * t1),
        )
        times += list(ev.time_s)
        after += list(ev.counts_after)
    ref = analytic_crossings(amp, omega, enc.offset_angle_rad, t_end)
    assert len(times) == len(ref)
    assert after == [r[1] for r in ref]
    err = np.array([abs(t - r[0]) for t, r in zip(times, ref, strict=True)])
    fast = np.array([r[2] >= 0.1 for r in ref])
    assert err[fast].max() < 1e-6
    assert err[fast].max() < 2e-10  # the cubic Hermite interpolant is far inside the bound (8e-11 s)


def test_edge_recrossed_inside_one_step_is_reported_twice() -> None:
    """A peak that pokes above an edge for less than a step still gives two edges."""
    enc = Encoder(CPR, 0.5 * DELTA)
    edge = enc.edge_angle(1)
    # theta(t) = edge + 1e-9 - c (t - 0.5)^2 on [0, 1]: above the edge for |t - 0.5| < sqrt(1e-9/c).
    c = 8e-9  # ends at edge - 1e-9, below it
    ev = enc.edges_in_step(0.0, 1.0, edge + 1e-9 - c / 4, edge + 1e-9 - c / 4, c, -c)
    assert list(ev.direction) == [1, -1]
    half_width = math.sqrt(1e-9 / c)
    np.testing.assert_allclose(ev.time_s, [0.5 - half_width, 0.5 + half_width], atol=1e-9)

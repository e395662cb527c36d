"""Every claim of Zhang & Gao reproduced by simulation, each with a figure and numbers.

Each ``claim_*`` function simulates the encoder (and, for Fig. 6, the closed loop),
writes one PNG into ``out_dir`` and returns its numbers. `reproduce_all` runs them
all and writes ``reproduce.json``. Randomness comes from generators seeded per claim.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rosdrill import case
from rosdrill.analysis import closed_forms as analysis
from rosdrill.analysis.descriptors import describe
from rosdrill.io import termination
from rosdrill.io.record import EdgeEvents, RunRecord, temporary_sibling, write_files_atomically
from rosdrill.sim.encoder import Encoder

__all__ = ["CLAIMS", "reproduce_all"]

CPR = 4000
DELTA = 2 * math.pi / CPR  # 0.09 deg
FREQ_HZ = 500.0
OMEGA = 2 * math.pi * FREQ_HZ
DEG = 180.0 / math.pi


def _figure() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: Path) -> str:
    """Save a figure atomically (temporary sibling, then rename)."""
    fd, tmp = temporary_sibling(path)  # mode 0666 less the umask, like every output
    try:
        with os.fdopen(fd, "wb") as fh:
            fig.savefig(fh, format="png", dpi=110, bbox_inches="tight")
        termination.check()  # stopped while drawing: nothing is committed
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    finally:
        _figure().close(fig)
    return path.name


def sampled_reading_extremes(
    a12: NDArray[np.float64], bias: NDArray[np.float64], a: NDArray[np.float64], n_phase: int = 256
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Simulate the encoder on bias + (A12/2) sin(phase) over one cycle, per draw.

    The phase grid includes the two turning points, so the sampled extremes of the
    reading are its true extremes.
    """
    phases = np.concatenate([np.linspace(0, 2 * np.pi, n_phase, endpoint=False), [np.pi / 2, 3 * np.pi / 2]])
    top = np.empty(len(a12), dtype=np.int64)
    bottom = np.empty(len(a12), dtype=np.int64)
    chunk = 20_000
    s = np.sin(phases)[None, :]
    for i in range(0, len(a12), chunk):
        sl = slice(i, i + chunk)
        theta = bias[sl, None] + 0.5 * a12[sl, None] * s
        counts = Encoder(CPR, a[sl]).counts(theta.T)  # (phase, draw): one encoder per draw
        top[sl] = counts.max(axis=0)
        bottom[sl] = counts.min(axis=0)
    return top, bottom


# -- 1. Fig. 3 -----------------------------------------------------------------------
def claim_fig3(out_dir: Path, quick: bool) -> dict[str, Any]:
    """Encoder characteristic against the quantizer's, for several offsets."""
    theta = np.linspace(-3.2 * DELTA, 3.2 * DELTA, 20_001)
    plt = _figure()
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    q = Encoder.quantizer(CPR)
    ax.step(theta * DEG, q.reading(theta) * DEG, where="post", color="k", lw=2, label="quantizer (a = Δ/2)")
    worst = 0.0
    firsts = {}
    for frac in (0.1, 0.3, 0.7, 0.9):
        enc = Encoder(CPR, frac * DELTA)
        r = enc.reading(theta)
        ax.step(theta * DEG, r * DEG, where="post", lw=1, label=f"encoder a = {frac:.1f}Δ")
        # First step up and down, read off the simulated characteristic.
        up = theta[np.argmax(r > 0)]
        down = theta[np.nonzero(r < 0)[0][-1]]
        firsts[f"{frac:.1f}"] = {"first_up_deg": up * DEG, "first_down_deg": down * DEG}
        # Both steps lie within one grid spacing of the closed form, on either side.
        worst = max(worst, abs(up - (DELTA - enc.offset_angle_rad)), abs(down - (-enc.offset_angle_rad)))
    ax.set_xlabel("θ (deg)")
    ax.set_ylabel("θ_enc (deg)")
    ax.set_title("Fig. 3: encoder vs quantizer (Δ = 0.09°)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    name = _save(fig, out_dir / "fig3_characteristic.png")
    return {
        "fig3_first_steps": firsts,
        "fig3_first_step_max_error_rad": float(worst),
        "fig3_grid_rad": float(theta[1] - theta[0]),
        "figure": name,
    }


# -- 2. Section III-A: stroke error of a 4-step reading ----------------------------
def claim_stroke_error(out_dir: Path, quick: bool) -> dict[str, Any]:
    """A_enc = 4 Delta with 0.4 deg desired: actual stroke anywhere in (3, 5) Delta."""
    rng = np.random.default_rng(20260302)
    n = 20_000 if quick else 200_000
    a = rng.uniform(0, DELTA, n)
    a12 = rng.uniform(2 * DELTA, 6 * DELTA, n)
    bias = rng.uniform(-DELTA, DELTA, n)
    top, bottom = sampled_reading_extremes(a12, bias, a)
    four = (top == 2) & (bottom == -2)
    desired = math.radians(0.4)
    err = np.abs(a12[four] - desired) / desired
    plt = _figure()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    axes[0].hist(a12[four] * DEG, bins=60, color="C0")
    for k in (3, 5):
        axes[0].axvline(k * DELTA * DEG, color="k", ls="--")
    axes[0].axvline(0.4, color="C3", label="desired 0.4°")
    axes[0].set_xlabel("A12 (deg) given a symmetric 4-step reading")
    axes[0].legend()
    axes[1].scatter(a[four] / DELTA, err * 100, s=1, alpha=0.3)
    axes[1].axhline(32.5, color="k", ls="--", label="paper: 32.5 %")
    axes[1].set_xlabel("offset angle a / Δ")
    axes[1].set_ylabel("stroke error (%)")
    axes[1].legend()
    fig.suptitle(f"Sec. III-A: {int(four.sum())} of {n} draws read 4 steps symmetric")
    name = _save(fig, out_dir / "stroke_error.png")
    return {
        "stroke_error_trials": n,
        "stroke_error_four_step_draws": int(four.sum()),
        "stroke_error_max_pct": float(err.max() * 100),
        "stroke_error_min_pct": float(err.min() * 100),
        "stroke_error_bound_pct": (desired - 3 * DELTA) / desired * 100,
        "stroke_a12_range_deg": [float(a12[four].min() * DEG), float(a12[four].max() * DEG)],
        "figure": name,
    }


# -- 3. Eq. (6) and Proposition 1 --------------------------------------------------
def claim_prop1(out_dir: Path, quick: bool) -> dict[str, Any]:
    """Random (A12, bias, a), each classified by simulating the encoder, vs Prop. 1."""
    rng = np.random.default_rng(20260303)
    n = 100_000  # the claim asks for at least 1e5 draws, quick or not
    a12 = rng.uniform(1.0 * DELTA, 7.0 * DELTA, n)
    bias = rng.uniform(-DELTA, DELTA, n)
    a = rng.uniform(0, DELTA, n)
    top, bottom = sampled_reading_extremes(a12, bias, a)
    n_band = analysis.stroke_band(a12, DELTA)
    simulated = (top == n_band) & (bottom == -n_band)
    predicted = analysis.prop1_holds(a12, bias, a, DELTA)
    violations = simulated != predicted
    # Eq. (6): every symmetric 2n-step reading has (2n-1) Delta < A12 < (2n+1) Delta.
    sym = top == -bottom
    n_read = top[sym]
    eq6_viol = ~((2 * n_read - 1) * DELTA < a12[sym]) | ~(a12[sym] < (2 * n_read + 1) * DELTA)
    plt = _figure()
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    sel = (n_band == 2) & (np.abs(a / DELTA - 0.3) < 0.02)
    ax.scatter(
        a12[sel] * DEG,
        (bias[sel] - analysis.ideal_bias(DELTA, a[sel])) * DEG,
        c=simulated[sel],
        s=3,
        cmap="coolwarm",
    )
    x = np.linspace(3 * DELTA, 5 * DELTA, 200)
    eps = analysis.epsilon(x, DELTA)
    ax.plot(x * DEG, eps / 2 * DEG, "k")
    ax.plot(x * DEG, -eps / 2 * DEG, "k", label="Prop. 1: ±ε/2")
    ax.set_xlabel("A12 (deg)")
    ax.set_ylabel("A12-b − ideal bias (deg)")
    ax.set_title("Prop. 1 (a ≈ 0.3Δ): red = symmetric 4-step reading (simulated)")
    ax.legend()
    name = _save(fig, out_dir / "prop1.png")
    return {
        "prop1_trials": n,
        "prop1_violations": int(violations.sum()),
        "prop1_symmetric_draws": int(simulated.sum()),
        "eq6_symmetric_draws": int(sym.sum()),
        "eq6_violations": int(eq6_viol.sum()),
        "figure": name,
    }


# -- 4. Eq. (20) ---------------------------------------------------------------------
def claim_c0(out_dir: Path, quick: bool) -> dict[str, Any]:
    """Eq. (20) against the numerically integrated mean of theta_enc."""
    n_grid = 11 if quick else 41
    n_time = 2**16
    phases = (np.arange(n_time) + 0.5) / n_time * 2 * np.pi  # midpoint rule over one period
    s = np.sin(phases)
    a12_grid = np.linspace(3.02 * DELTA, 4.98 * DELTA, n_grid)
    max_err = 0.0
    sign_ok = True
    monotone_ok = True
    eq19_sign_agrees = 0
    nonzero = 0
    curves = []
    for a12 in a12_grid:
        eps = float(analysis.epsilon(a12, DELTA))
        eb = np.linspace(-0.49 * eps, 0.49 * eps, n_grid)
        a_eq = DELTA / 2 + eb  # eq. (14): E_b = (2 a_eq - Delta) / 2
        theta = 0.5 * a12 * s[None, :]
        reading = Encoder(CPR, a_eq).reading(theta.T).T  # one encoder per E_b
        c0_num = reading.mean(axis=1)
        c0_cf = analysis.c0_eq20(eb, a12, DELTA)
        max_err = max(max_err, float(np.max(np.abs(c0_num - c0_cf))))
        nz = np.abs(eb) > 1e-15
        sign_ok &= bool(np.all(np.sign(c0_num[nz]) == np.sign(eb[nz])))
        half = c0_num[eb > 0]
        monotone_ok &= bool(np.all(np.diff(half) > 0))
        # Eq. (19) as printed: (1/pi) sum asin(2 eta_i / A12), eta = Delta-a, 2Delta-a, -a, -Delta-a.
        etas = [DELTA - a_eq, 2 * DELTA - a_eq, -a_eq, -DELTA - a_eq]
        c0_19 = DELTA / math.pi * np.sum([np.arcsin(2 * e / a12) for e in etas], axis=0)
        eq19_sign_agrees += int(np.sum(np.sign(c0_19[nz]) == np.sign(c0_num[nz])))
        nonzero += int(nz.sum())
        curves.append((a12, eb, c0_num, c0_cf))
    plt = _figure()
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for a12, eb, num, cf in curves[:: max(1, len(curves) // 5)]:
        ax.plot(eb * DEG, cf * DEG, "-", label=f"eq. (20), A12 = {a12 * DEG:.3f}°")
        ax.plot(eb * DEG, num * DEG, "k.", ms=3)
    ax.set_xlabel("E_b (deg)")
    ax.set_ylabel("c0 (deg)")
    ax.set_title("Eq. (20) (lines) vs mean of simulated θ_enc (dots)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    name = _save(fig, out_dir / "c0_eq20.png")
    return {
        "c0_grid": [n_grid, n_grid],
        "c0_time_samples": n_time,
        "c0_max_abs_error_rad": max_err,
        "c0_integration_bound_rad": 8 * DELTA / n_time,
        "c0_sign_matches_eb": sign_ok,
        "c0_increases_with_abs_eb": monotone_ok,
        "eq19_as_printed_sign_agreement": eq19_sign_agrees / max(nonzero, 1),
        "figure": name,
    }


# -- 5. Eq. (4) against timing resolution -------------------------------------------
def _model_timestep_s() -> float:
    """The physics timestep of the Ros-Drill model (the asset's, read once)."""
    from rosdrill.sim.plant import MujocoPlant

    plant = MujocoPlant()
    h = plant.parameters.timestep_s
    plant.close()
    return h


def _four_step_draws(rng: np.random.Generator, n: int) -> tuple[NDArray[np.float64], ...]:
    """Motions that read 4 steps symmetric (eq. (4)'s premise), Prop. 1 interval inside."""
    a12 = rng.uniform(3.05 * DELTA, 4.95 * DELTA, n)
    a = rng.uniform(0.02 * DELTA, 0.98 * DELTA, n)
    eps = analysis.epsilon(a12, DELTA)
    bias = analysis.ideal_bias(DELTA, a) + rng.uniform(-0.45, 0.45, n) * eps
    return a12, bias, a


def claim_eq4(out_dir: Path, quick: bool) -> dict[str, Any]:
    """Eq. (4) reconstruction error: edge timestamps, and sampled counts at 10-100 kHz."""
    rng = np.random.default_rng(20260305)
    n = 40 if quick else 300
    cycles = 4
    a12s, biases, offsets = _four_step_draws(rng, n)
    rates = {"samples_10kHz": 10_000.0, "samples_20kHz": 20_000.0, "samples_100kHz": 100_000.0}
    errors: dict[str, list[float]] = {
        "edges_hermite_physics_step": [],
        "edges_timer_1us": [],
        **{k: [] for k in rates},
    }
    h = _model_timestep_s()  # the capture timer's edges come from the model's physics steps
    per_sample = round(1.0 / (case.CONTROL_RATE_HZ * h))
    for a12, bias, a in zip(a12s, biases, offsets, strict=True):
        enc = Encoder(CPR, float(a))
        phase0 = float(rng.uniform(0, 2 * np.pi))
        duration = cycles / FREQ_HZ

        def theta(
            t: NDArray[np.float64], a12: float = a12, bias: float = bias, phase0: float = phase0
        ) -> NDArray[np.float64]:
            return bias + 0.5 * a12 * np.sin(OMEGA * t + phase0)

        # Capture timer: physics-step grid, edges timed inside each step (as the loop does).
        tg = np.arange(0, duration + h / 2, h)
        th = theta(tg)
        om = 0.5 * a12 * OMEGA * np.cos(OMEGA * tg + phase0)
        cg = enc.counts(th)
        parts = [
            enc.edges_in_step(tg[i], tg[i + 1], th[i], th[i + 1], om[i], om[i + 1])
            for i in np.nonzero((cg[1:] != cg[:-1]) | (om[1:] * om[:-1] <= 0))[0]
        ]
        edges = EdgeEvents.concatenate(parts)
        ts_ctrl = tg[::per_sample]
        base = RunRecord(
            ts_ctrl,
            np.zeros(len(ts_ctrl)),
            cg[::per_sample],
            CPR,
            1.0,
            edges=edges,
            offset_angle_rad=float(a),
        )
        for key, ev in (
            ("edges_hermite_physics_step", edges),
            (
                "edges_timer_1us",
                EdgeEvents(np.round(edges.time_s * 1e6) / 1e6, edges.counts_after, edges.direction),
            ),
        ):
            base.edges = ev
            d = describe(base, FREQ_HZ)
            rec_a12 = np.array(
                [c.values["a12_reconstructed_rad"] for c in d.cycles if c.values["a_enc_counts"] == 4]
            )
            errors[key].append(float(np.max(np.abs(rec_a12 - a12) / a12)))
        for key, fs in rates.items():
            t = np.arange(0, duration, 1 / fs)
            rec = RunRecord(t, np.zeros(len(t)), enc.counts(theta(t)), CPR, 1.0)
            d = describe(rec, FREQ_HZ, use_edges=False)
            rec_a12 = np.array(
                [c.values["a12_reconstructed_rad"] for c in d.cycles if c.values["a_enc_counts"] == 4]
            )
            errors[key].append(float(np.max(np.abs(rec_a12 - a12) / a12)) if len(rec_a12) else math.nan)
    result = {k: float(np.nanmax(v)) for k, v in errors.items()}
    plt = _figure()
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    labels = list(result)
    ax.bar(range(len(labels)), [result[k] * 100 for k in labels], color="C0")
    ax.set_yscale("log")
    ax.set_xticks(range(len(labels)), labels, rotation=20, fontsize=8)
    ax.set_ylabel("max relative error of A12 (%)")
    ax.set_title(f"Eq. (4) at 500 Hz, {n} strokes in (3Δ, 5Δ)")
    name = _save(fig, out_dir / "eq4_resolution.png")
    return {"eq4_rel_error": result, "eq4_trials": n, "figure": name}


# -- 6. Fig. 6 and Proposition 2 in the closed loop -----------------------------------
FIG6_GAIN_SCALE = 0.72  # of the default PID gains: A12 about 0.31 deg, as in the paper


def claim_fig6(out_dir: Path, quick: bool) -> dict[str, Any]:
    """Closed loop, PID tuned to A_enc = 4 Delta: A12-b oscillates around the ideal bias."""
    from rosdrill.io.rerun_log import RerunSink
    from rosdrill.sim.control import controller_defaults, make_controller
    from rosdrill.sim.loop import SinusoidReference, run_closed_loop
    from rosdrill.sim.plant import MujocoPlant

    a = 0.25 * DELTA
    g = FIG6_GAIN_SCALE
    gains = controller_defaults("pid")
    pid = make_controller(
        "pid",
        **{k: gains[k] * g for k in ("kp_V_per_rad", "ki_V_per_rad_s", "kd_V_s_per_rad")},
        derivative_filter_s=gains["derivative_filter_s"],
    )
    sink = RerunSink(
        f"save:{out_dir / 'fig6.rrd'}", resolution_rad=DELTA, offset_angle_rad=a, notify=lambda m: None
    )
    rec = run_closed_loop(
        MujocoPlant(),
        Encoder(CPR, a),
        pid,
        SinusoidReference(math.radians(0.2), FREQ_HZ),
        duration_s=0.15 if quick else 0.4,
        sink=sink,
    )
    d = describe(rec, FREQ_HZ)
    cyc = d.cycles[d.settled_from_cycle :]
    t_mid = np.array([(c.t_start_s + c.t_end_s) / 2 for c in d.cycles])
    bias = np.array([c.values["bias_true_rad"] for c in d.cycles])
    ideal = float(analysis.ideal_bias(DELTA, a))
    a12 = float(np.mean([c.values["a12_true_rad"] for c in cyc]))
    eps_half = float(analysis.epsilon(a12, DELTA)) / 2
    settled_bias = np.array([c.values["bias_true_rad"] for c in cyc])
    excursion = float(np.max(np.abs(settled_bias - ideal)))
    eb = np.array([c.values["bias_error_true_rad"] for c in cyc])
    c0 = np.array([c.values["c0_measured_rad"] for c in cyc])
    c0_pred = np.array([c.values.get("c0_eq20_rad") or 0.0 for c in cyc])
    clear = np.abs(eb) > 0.05 * eps_half  # leave out cycles with E_b indistinguishable from 0
    agree = float(np.mean(np.sign(c0[clear]) == np.sign(eb[clear]))) if clear.any() else math.nan
    # The bias drifts slowly (the restoring dynamics) under a cycle-to-cycle zigzag of the
    # per-cycle extremes; means over 4 cycles show the slow part.
    win = np.ones(4) / 4
    eb4, c04 = np.convolve(eb, win, "valid"), np.convolve(c0, win, "valid")
    clear4 = np.abs(eb4) > 0.05 * eps_half
    agree4 = float(np.mean(np.sign(c04[clear4]) == np.sign(eb4[clear4]))) if clear4.any() else math.nan
    sym = float(np.mean([c.values["symmetric"] and c.values["a_enc_counts"] == 4 for c in cyc]))
    # Per-cycle analysis into the same recording: the viewer's Fig. 6 views.
    sink.log_cycles(d.cycles, desired_a12_rad=math.radians(0.4))
    sink.close()
    plt = _figure()
    fig, axes = plt.subplots(2, 1, figsize=(7.5, 6), sharex=True)
    axes[0].plot(t_mid * 1e3, bias * DEG, ".-", label="A12-b per cycle (true)")
    axes[0].axhline(ideal * DEG, color="k", label="ideal bias (Δ−2a)/2")
    axes[0].axhline((ideal + eps_half) * DEG, color="k", ls="--", label="±ε/2 (Prop. 1)")
    axes[0].axhline((ideal - eps_half) * DEG, color="k", ls="--")
    axes[0].set_ylabel("deg")
    axes[0].legend(fontsize=8)
    axes[0].set_title(f"Fig. 6: A12 = {a12 * DEG:.3f}°, ε/2 = {eps_half * DEG:.4f}°, a = 0.25Δ")
    t_c = np.array([(c.t_start_s + c.t_end_s) / 2 for c in cyc]) * 1e3
    axes[1].plot(t_c, eb * DEG, ".-", label="E_b per cycle")
    axes[1].plot(t_c, c0 * DEG, ".-", label="c0: mean θ_enc per cycle")
    axes[1].plot(t_c, c0_pred * DEG, "k:", label="c0 by eq. (20)")
    axes[1].axhline(0, color="grey", lw=0.5)
    axes[1].set_xlabel("time (ms)")
    axes[1].set_ylabel("deg")
    axes[1].legend(fontsize=8)
    axes[1].set_title("Prop. 2: the DC of θ_enc has the sign of E_b (restoring)")
    name = _save(fig, out_dir / "fig6_bias.png")
    return {
        "fig6_a12_deg": a12 * DEG,
        "fig6_eps_half_deg": eps_half * DEG,
        "fig6_bias_excursion_max_deg": excursion * DEG,
        "fig6_within_bounds": excursion < eps_half,
        "fig6_ideal_bias_deg": ideal * DEG,
        "fig6_settled_cycles": len(cyc),
        "fig6_settled_from_cycle": d.settled_from_cycle,
        "fig6_four_step_symmetric_fraction": sym,
        "prop2_sign_agreement": agree,
        "prop2_cycles_compared": int(clear.sum()),
        "prop2_sign_agreement_4cycle_mean": agree4,
        "prop2_corr_c0_eb": float(np.corrcoef(c0, eb)[0, 1]) if len(cyc) > 2 else math.nan,
        "figure": name,
        "recording": "fig6.rrd",
    }


CLAIMS: dict[str, Callable[[Path, bool], dict[str, Any]]] = {
    "fig3": claim_fig3,
    "stroke_error": claim_stroke_error,
    "prop1": claim_prop1,
    "c0": claim_c0,
    "eq4": claim_eq4,
    "fig6": claim_fig6,
}


#: (label, paper value, key in the results) for the README table and the CLI.
PAPER_TABLE = [
    ("Sec. III-A: max stroke error, 4-step reading, 0.4° desired", "32.5 %", "stroke_error_max_pct"),
    (
        "Sec. III-A: A12 range given a symmetric 4-step reading",
        "(3Δ, 5Δ) = (0.27°, 0.45°)",
        "stroke_a12_range_deg",
    ),
    ("Prop. 1 (iff): violations in random draws", "0", "prop1_violations"),
    ("Eq. (6): symmetric readings outside ((2n-1)Δ, (2n+1)Δ)", "0", "eq6_violations"),
    ("Eq. (20) vs integrated mean of θ_enc, max |error|", "0 (exact)", "c0_max_abs_error_rad"),
    (
        "Eq. (19) as printed: sign agreement with the integrated mean",
        "(errata: opposite sign)",
        "eq19_as_printed_sign_agreement",
    ),
    ("Eq. (21): sign(c0) = sign(E_b), |c0| increasing in |E_b|", "yes", "c0_sign_matches_eb"),
    (
        "Eq. (4) from edge timestamps (the model's 2.5e-5 s physics steps), max rel. error",
        "exact",
        "eq4_rel_error.edges_hermite_physics_step",
    ),
    ("Eq. (4) from a 1 µs capture timer, max rel. error", "-", "eq4_rel_error.edges_timer_1us"),
    ("Eq. (4) from counts sampled at 10 / 20 / 100 kHz, max rel. error", "-", "eq4_rel_error.samples"),
    ("Fig. 6: A12", "0.31°", "fig6_a12_deg"),
    ("Fig. 6: ε/2", "0.02°", "fig6_eps_half_deg"),
    ("Fig. 6: max |A12-b − ideal bias| (must stay < ε/2)", "< 0.02°", "fig6_bias_excursion_max_deg"),
    ("Prop. 2 in the loop: sign(c0) = sign(E_b), per cycle / 4-cycle means", "yes", "prop2"),
]


def _lookup(results: dict[str, Any], key: str) -> str:
    if key == "eq4_rel_error.samples":
        e = results["eq4_rel_error"]
        return " / ".join(f"{100 * e[k]:.2f} %" for k in ("samples_10kHz", "samples_20kHz", "samples_100kHz"))
    if key == "prop2":
        per_cycle, four = results["prop2_sign_agreement"], results["prop2_sign_agreement_4cycle_mean"]
        return f"{100 * per_cycle:.0f} % / {100 * four:.0f} %"
    if "." in key:
        head, tail = key.split(".", 1)
        return f"{results[head][tail]:.2e}"
    v = results[key]
    if key == "c0_sign_matches_eb":
        return "yes" if v and results["c0_increases_with_abs_eb"] else "no"
    if isinstance(v, list):
        return "(" + ", ".join(f"{x:.4f}°" for x in v) + ")"
    if isinstance(v, int):
        return str(v)
    if key.endswith("_pct"):
        return f"{v:.2f} %"
    if key.endswith("_deg"):
        return f"{v:.4f}°"
    return f"{v:.3g}"


def paper_table(results: dict[str, Any]) -> list[tuple[str, str, str]]:
    """The claim table; a claim whose key is missing from the results is an error, not a gap."""
    return [(label, paper, _lookup(results, key)) for label, paper, key in PAPER_TABLE]


def run_claim_script(name: str) -> None:
    """Entry of scripts/claim_*.py: run one claim, print its numbers."""
    import argparse

    ap = argparse.ArgumentParser(description=CLAIMS[name].__doc__)
    ap.add_argument("--out", default="reproduce", help="output directory (default: reproduce)")
    ap.add_argument("--quick", action="store_true", help="fewer draws and a shorter run")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    result = CLAIMS[name](out, args.quick)
    print(json.dumps(result, indent=2, default=float))


def reproduce_all(out_dir: Path, quick: bool = False, only: list[str] | None = None) -> dict[str, Any]:
    """Run the claims, write their figures and ``reproduce.json`` into out_dir."""
    out_dir.mkdir(parents=True, exist_ok=True)
    results: dict[str, Any] = {"quick": quick, "claims": {}}
    flat: dict[str, Any] = {}
    for key, fn in CLAIMS.items():
        if only and key not in only:
            continue
        r = fn(out_dir, quick)
        results["claims"][key] = r
        flat.update({k: v for k, v in r.items() if k not in ("figure", "recording")})
    results.update(flat)
    write_files_atomically({out_dir / "reproduce.json": json.dumps(results, indent=2, default=float) + "\n"})
    return results

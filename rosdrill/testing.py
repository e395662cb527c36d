"""Assertions on trajectories, for pytest (or any test runner).

    import pytest
    import rosdrill
    from rosdrill.testing import assert_stroke, assert_symmetric_reading, offsets

    @pytest.mark.parametrize("a", offsets(8, seed=0))
    def test_my_law_reads_four_steps(rosdrill_run, a):
        run = rosdrill_run(**{"encoder.offset_angle_deg": math.degrees(a)})
        assert_symmetric_reading(run, steps=4)
        assert_stroke(run, run.desired_a12_rad, rel=0.25)

Each failure message names the cycle, its time span and the values, not just
"False". The judged cycles are the outcome judge's (the last
`rosdrill.case.JUDGE_CYCLES`); every assertion takes ``cycles="judged"`` (default) or
``"all"``.

Golden files (`assert_matches_golden`) live in ``golden/`` beside the test file that
calls it; ``pytest --rosdrill-update-golden`` writes them (with the MuJoCo, numpy and
rosdrill versions that made them) instead of comparing. Outside pytest, pass
``directory=``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from rosdrill import case

if TYPE_CHECKING:
    from rosdrill.analysis.descriptors import CycleDescriptors
    from rosdrill.api import Run

__all__ = [
    "assert_bias_within",
    "assert_matches_golden",
    "assert_stroke",
    "assert_symmetric_reading",
    "offsets",
]

#: set by the pytest plugin for the running test: (its directory, update golden files?)
_CONTEXT: dict[str, Any] = {"directory": None, "update_golden": False}


def offsets(n: int, seed: int = 0, counts_per_rev: int = case.COUNTS_PER_REV) -> list[float]:
    """n offset angles (rad) stratified over (0, Δ): one drawn uniformly in each of n
    equal strata, from ``numpy.random.default_rng(seed)``; for ``parametrize``."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        from rosdrill.io.errors import InputError

        raise InputError("n", "a positive integer", n)
    delta = 2 * math.pi / counts_per_rev
    u = np.random.default_rng(seed).uniform(0.0, 1.0, n)
    frac = np.clip((np.arange(n) + u) / n, 1e-6, 1 - 1e-6)
    return [float(x) for x in frac * delta]


def _cycles(run: Run, which: str) -> list[CycleDescriptors]:
    if which == "judged":
        return run.judged_cycles()
    if which == "all":
        return run.cycles
    raise ValueError(f"cycles must be 'judged' or 'all' (got {which!r})")


def _span(c: CycleDescriptors) -> str:
    return f"cycle {c.index} (t = {c.t_start_s * 1e3:.3f}-{c.t_end_s * 1e3:.3f} ms)"


def _deg(x: float) -> str:
    return f"{math.degrees(x):.5f} deg"


def assert_symmetric_reading(run: Run, steps: int = 4, cycles: str = "judged") -> None:
    """Every cycle's reading spans ``steps`` counts, symmetric (``steps / 2`` up and down)."""
    bad = []
    for c in _cycles(run, cycles):
        v = c.values
        if not (v["symmetric"] and v["a_enc_counts"] == steps):
            bad.append(c)
    if bad:
        c = bad[0]
        v = c.values
        raise AssertionError(
            f"{len(bad)} of {len(_cycles(run, cycles))} {cycles} cycles are not a symmetric {steps}-step "
            f"reading; first: {_span(c)}: reading {v['a_enc_counts']} steps (counts {v['counts_min']:+d} "
            f"to {v['counts_max']:+d}), {'symmetric' if v['symmetric'] else 'not symmetric'}; true stroke "
            f"A12 {_deg(v['a12_true_rad'])}, offset angle {_deg(run.offset_angle_rad)}"
        )


def assert_stroke(run: Run, desired_rad: float, rel: float, cycles: str = "judged") -> None:
    """Every cycle's true stroke A12 within ``rel`` (a fraction) of ``desired_rad``."""
    rows = [(c, c.values["a12_true_rad"]) for c in _cycles(run, cycles)]
    errors = [(abs(a - desired_rad) / desired_rad, c, a) for c, a in rows if a is not None]
    if not errors:
        raise AssertionError("no cycle carries the true stroke (a run without angle_true_rad)")
    worst, c, a = max(errors, key=lambda e: e[0])
    if worst > rel:
        n_bad = sum(e[0] > rel for e in errors)
        raise AssertionError(
            f"stroke off by {100 * worst:.2f} % (allowed {100 * rel:.2f} %) in {_span(c)}: A12 {_deg(a)} "
            f"against {_deg(desired_rad)} desired; {n_bad} of {len(errors)} {cycles} cycles outside"
        )


def assert_bias_within(run: Run, tol_rad: float, cycles: str = "judged") -> None:
    """Every cycle's bias error |E_b| = |A12-b - (Δ - 2a)/2| (true motion) within ``tol_rad``."""
    rows = [(abs(c.values["bias_error_true_rad"]), c) for c in _cycles(run, cycles)]
    worst, c = max(rows, key=lambda r: r[0])
    if worst > tol_rad:
        n_bad = sum(r[0] > tol_rad for r in rows)
        v = c.values
        ideal = (run.resolution_rad - 2 * run.offset_angle_rad) / 2
        raise AssertionError(
            f"bias error |E_b| {_deg(worst)} (allowed {_deg(tol_rad)}) in {_span(c)}: bias A12-b "
            f"{_deg(v['bias_true_rad'])}, ideal (Δ-2a)/2 {_deg(ideal)}; "
            f"{n_bad} of {len(rows)} {cycles} cycles outside"
        )


def _golden_dir(directory: str | Path | None) -> Path:
    d = directory if directory is not None else _CONTEXT["directory"]
    if d is None:
        raise RuntimeError("assert_matches_golden: pass directory= (no pytest test is running)")
    return Path(d) / "golden"


def assert_matches_golden(
    run: Run,
    name: str,
    position_tol_rad: float = 1e-9,
    counts_exact: bool = True,
    *,
    directory: str | Path | None = None,
    update: bool | None = None,
) -> Path:
    """The run against ``golden/NAME.npz`` beside the test; returns the file's path.

    Compares the true angle within ``position_tol_rad`` and the counts exactly (or
    within one count, ``counts_exact=False``); the message names the first sample
    that differs, its time and both values, and the versions that wrote the file.
    ``update`` (default: ``pytest --rosdrill-update-golden``) writes the file instead.
    """
    import mujoco

    from rosdrill.sim.loop import versions

    path = _golden_dir(directory) / f"{name}.npz"
    rec = run.record
    assert rec.angle_true_rad is not None
    if update if update is not None else _CONTEXT["update_golden"]:
        path.parent.mkdir(parents=True, exist_ok=True)
        v = versions()
        tmp = path.with_name(f".{path.name}.partial.npz")
        np.savez_compressed(
            tmp,
            time_s=rec.time_s,
            angle_true_rad=rec.angle_true_rad,
            encoder_counts=rec.encoder_counts,
            command_V=rec.command_V,
            mujoco_version=mujoco.__version__,
            rosdrill_version=v["rosdrill"],
            numpy_version=v["numpy"],
        )
        tmp.replace(path)
        return path
    if not path.is_file():
        raise AssertionError(f"no golden file {path}: write it with pytest --rosdrill-update-golden")
    gold = np.load(path)
    made_by = f"(golden written with MuJoCo {gold['mujoco_version']}, rosdrill {gold['rosdrill_version']})"
    if gold["time_s"].shape != rec.time_s.shape or not np.array_equal(gold["time_s"], rec.time_s):
        raise AssertionError(
            f"{name}: {len(rec.time_s)} samples to {rec.time_s[-1]:.6f} s, the golden run has "
            f"{len(gold['time_s'])} to {gold['time_s'][-1]:.6f} s {made_by}"
        )
    dtheta = np.abs(rec.angle_true_rad - gold["angle_true_rad"])
    if np.any(dtheta > position_tol_rad):
        k = int(np.argmax(dtheta > position_tol_rad))
        raise AssertionError(
            f"{name}: angle differs from the golden run by {dtheta[k]:.3e} rad "
            f"(allowed {position_tol_rad:.3e}) first at sample {k}, t = {rec.time_s[k] * 1e3:.4f} ms: "
            f"{rec.angle_true_rad[k]:.12e} against "
            f"{gold['angle_true_rad'][k]:.12e} rad; max {dtheta.max():.3e} {made_by}"
        )
    dc = np.abs(rec.encoder_counts - gold["encoder_counts"])
    allowed = 0 if counts_exact else 1
    if np.any(dc > allowed):
        k = int(np.argmax(dc > allowed))
        raise AssertionError(
            f"{name}: counts differ from the golden run first at sample {k}, "
            f"t = {rec.time_s[k] * 1e3:.4f} ms: "
            f"{int(rec.encoder_counts[k])} against {int(gold['encoder_counts'][k])} "
            f"({int(np.sum(dc > allowed))} samples) {made_by}"
        )
    return path

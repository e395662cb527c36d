"""Runs in dither (a loop hunting between encoder counts) get a caution in the report:
the friction column is wrong there (README, 'What falls short'). The rule that marks
dither is checked against sines of known reversal rate."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from rosdrill.identify.benchsim import run_case
from rosdrill.identify.calibration import DITHER_CAUTION_SHARE, calibrate
from rosdrill.identify.families import load_family
from rosdrill.identify.report import _markdown, public_report
from rosdrill.identify.signals import REVERSAL_RATE_MAX, dither_marks


def _sine(reversals_per_sample: float, n: int) -> np.ndarray:
    # sin(pi r k) changes sign r times per sample; the phase keeps samples off zero
    return np.sin(np.pi * reversals_per_sample * np.arange(n) + 0.3)


# A window of 20 samples counts whole reversals: a rate r puts floor(20 r) or ceil(20 r)
# in each, so the rates below keep clear of the bound (2.4 per window) by a whole one.
# The first and last windows see the run's ends reflected (scipy's default) and are
# left out.
@pytest.mark.parametrize("rate", [0.25 * REVERSAL_RATE_MAX, 0.5 * REVERSAL_RATE_MAX])
def test_a_velocity_reversing_slower_than_the_bound_is_not_dither(rate: float) -> None:
    assert dither_marks(_sine(rate, 4000), 20)[20:-20].sum() == 0


@pytest.mark.parametrize("rate", [1.3 * REVERSAL_RATE_MAX, 3.0 * REVERSAL_RATE_MAX])
def test_a_velocity_reversing_faster_than_the_bound_is_dither(rate: float) -> None:
    assert dither_marks(_sine(rate, 4000), 20)[20:-20].min() == 1.0


def test_the_marks_follow_where_the_rate_changes() -> None:
    v = np.concatenate([_sine(0.3, 3000), _sine(0.02, 3000)])
    marks = dither_marks(v, 20)
    assert marks[:2990].min() == 1.0 and marks[3010:].max() == 0.0


@pytest.mark.slow
def test_a_step_and_hold_run_in_dither_gets_a_caution(tmp_path: Path) -> None:
    # a clean step-and-hold twin under PD + feed-forward, of the tuning set the friction
    # column was measured on (scripts/friction_impulses.py): 13.7 to 27.6 % held out there
    case = next(c for c in load_family("tuning_step_hold") if c.name == "clean-1")
    assert case.controller == "pd-ff" and case.trajectory["kind"] == "step-hold"
    run_case(case).save(tmp_path / case.name)
    r = public_report(calibrate(tmp_path / f"{case.name}.csv", simulate=False))
    share = r["processing"]["dither_share"]
    assert share > 0.9
    assert len(r["cautions"]) == 1 and f"{100 * share:.0f} % of the samples" in r["cautions"][0]
    kept = r["processing"]["est_samples"] + r["processing"]["held_samples"]
    assert r["processing"]["samples_out_of_dither"] < (1 - DITHER_CAUTION_SHARE) * kept
    md = _markdown(r)
    assert "## Cautions" in md
    assert not re.search(r"-\d[\d.]*\s*%", md)  # every printed percentage a measurement

"""Encoder-only calibration (issue 14): a kept torque bias or asymmetric friction fitted
again as its twin in level (`_level_twin`). A file of its own so that pytest-xdist's
`--dist loadfile` can put it on a worker beside the other long encoder-only files."""

from __future__ import annotations

from pathlib import Path

import pytest

from rosdrill.identify.families import load_family
from tests.test_encoder_only import _blind_run

#: every test here calibrates a seen encoder-family run whole (the `long` tier)
pytestmark = pytest.mark.long


def test_a_kept_bias_whose_asymmetric_twin_explains_the_edges_better_is_swapped_for_it(
    tmp_path: Path,
) -> None:
    """A step-and-hold run under PD + feed-forward with an asymmetric friction (the
    forty-fourth encoder family's `asymmetric_friction-1`, seen). The IDIM proposed
    nothing; the bias was added afresh in a window (0.50 -> 0.31 counts held out) and no
    asymmetric friction was ever fitted, so the code before kept the bias alone, with no
    look-alike named. Fitted in the bias's place from the same torque while the drill
    moves (`_level_twin`), the asymmetric friction passes the add rule against it and
    replaces it, with the excess on the right side at the true level. The inertia, 3.6
    times the truth with the bias, comes out 13 % high: the window is the bias's (0.64 to
    1.54 s, the truth's 0.72 to 1.67 s), and the swap does not move it."""
    from rosdrill.identify.calibration import calibrate

    case = next(c for c in load_family("encoder_heldout44") if c.name == "asymmetric_friction-1")
    r = calibrate(_blind_run(case, tmp_path, "a"))
    e = r.encoder_only or {}
    assert r.effects_added == ["asymmetric_friction"], e["steps"]
    swap = e["steps"][-1]
    assert swap["action"] == "swapped in" and swap["in_place_of"] == "torque_bias"
    assert swap["held_out_rms_counts_before"] > 0.25 > 0.1 > swap["held_out_rms_counts"]
    p = r.parameters
    extra = case.hidden["asymmetric_friction"]
    assert p["coulomb_pos_Nm"] - p["coulomb_neg_Nm"] == pytest.approx(extra["coulomb_extra_pos"], rel=0.1)
    assert p["viscous_pos_Nm_s_per_rad"] - p["viscous_neg_Nm_s_per_rad"] == pytest.approx(
        extra["viscous_extra_pos"], rel=0.2
    )
    assert p["inertia_kg_m2"] == pytest.approx(case.inertia_kg_m2, rel=0.2)


def test_what_a_swapped_out_level_needed_beside_it_is_taken_out_again(tmp_path: Path) -> None:
    """A multisine run under the PID with a torque bias (the forty-fifth encoder family's
    `torque_bias-0`, seen). The selection added an asymmetric friction (5.79 -> 3.36
    counts held out) and a cogging beside it (-> 1.66); the code of 21ca30a swapped the
    bias in for the friction (-> 0.0032) and kept the cogging, the code before kept both
    and named no bias. The backward pass run again after the swap takes the cogging out:
    the bias alone, at the true level, the plant within issue 14's clean tolerances."""
    from rosdrill.identify.calibration import calibrate

    case = next(c for c in load_family("encoder_heldout45") if c.name == "torque_bias-0")
    r = calibrate(_blind_run(case, tmp_path, "p"))
    e = r.encoder_only or {}
    assert r.effects_added == ["torque_bias"], e["steps"]
    actions = [(st["effect"], st["action"]) for st in e["steps"][1:]]
    assert ("torque_bias", "swapped in") in actions and ("cogging_torque", "removed") in actions
    assert e["steps"][-1]["held_out_rms_counts"] < 0.01
    p = r.parameters
    assert p["torque_bias_Nm"] == pytest.approx(case.hidden["torque_bias"]["torque_bias"], rel=0.02)
    assert p["inertia_kg_m2"] == pytest.approx(case.inertia_kg_m2, rel=0.05)
    assert p["viscous_Nm_s_per_rad"] == pytest.approx(case.viscous_Nm_s_per_rad, rel=0.2)
    assert p["coulomb_Nm"] == pytest.approx(case.coulomb_Nm, rel=0.1)

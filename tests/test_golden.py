"""Golden trajectories: the seeded default runs, frozen before any refactor.

Regenerate only with ``python scripts/regen_golden.py`` (it records the MuJoCo
version). Tolerances: the angle to 1e-12 rad (1.6e-8 of the 0.09 deg resolution;
MuJoCo's arithmetic is deterministic, so a refactor that keeps the operations keeps
the bits, and one that reorders a sum moves them by ~1e-18 rad), the counts exactly,
the command to 1e-9 V, edge times to 1e-12 s (the solver stops at 1e-15 of a 1e-5 s
step).
"""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

from tests.golden_cases import ALL_CASES, golden_path, run_case


@pytest.mark.parametrize("name", ALL_CASES)
def test_run_matches_its_golden_trajectory(name: str) -> None:
    path = golden_path(name)
    gold = np.load(path)
    made_with = json.loads(path.with_suffix(".json").read_text())["versions"].get("mujoco")
    rec = run_case(name)
    where = f"{name} (golden written with MuJoCo {made_with}, running {mujoco.__version__})"
    assert rec.angle_true_rad is not None and rec.reference_rad is not None
    np.testing.assert_array_equal(rec.time_s, gold["time_s"], err_msg=where)
    np.testing.assert_array_equal(rec.encoder_counts, gold["encoder_counts"], err_msg=where)
    np.testing.assert_allclose(rec.angle_true_rad, gold["angle_true_rad"], rtol=0, atol=1e-12, err_msg=where)
    np.testing.assert_allclose(rec.command_V, gold["command_V"], rtol=0, atol=1e-9, err_msg=where)
    np.testing.assert_allclose(rec.reference_rad, gold["reference_rad"], rtol=0, atol=1e-15, err_msg=where)
    if "edge_time_s" not in gold:
        assert rec.edges is None or len(rec.edges) == 0, where
        return
    assert rec.edges is not None and len(rec.edges) == len(gold["edge_time_s"]), where
    np.testing.assert_array_equal(rec.edges.counts_after, gold["edge_counts_after"], err_msg=where)
    np.testing.assert_array_equal(rec.edges.direction, gold["edge_direction"], err_msg=where)
    np.testing.assert_allclose(rec.edges.time_s, gold["edge_time_s"], rtol=0, atol=1e-12, err_msg=where)

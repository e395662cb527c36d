"""N drills in one loop equal N one-drill runs; the batch builder and the encoder's arrays."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.pid import PID
from rosdrill.sim.encoder import Encoder
from rosdrill.sim.loop import run_closed_loop
from rosdrill.sim.plant import DEFAULT_MODEL_PATH, MujocoPlant, Plant, build_batched_model
from rosdrill.sim.reference import SinusoidReference

DELTA = 2 * math.pi / 4000
REF = SinusoidReference(math.radians(0.2), 500.0)


def test_batched_model_has_n_independent_copies() -> None:
    m = build_batched_model(DEFAULT_MODEL_PATH, 7)
    assert (m.nv, m.nu, m.njnt) == (7, 7, 7)
    single = MujocoPlant().model
    np.testing.assert_array_equal(m.dof_damping, np.full(7, single.dof_damping[0]))
    np.testing.assert_array_equal(m.dof_frictionloss, np.full(7, single.dof_frictionloss[0]))
    assert m.opt.timestep == single.opt.timestep and m.opt.integrator == single.opt.integrator


@pytest.mark.parametrize("threads", [1, 2])
def test_batched_loop_equals_n_scalar_runs(threads: int) -> None:
    n = 6
    rng = np.random.default_rng(42)
    offsets = rng.uniform(0.05, 0.95, n) * DELTA
    nominal = MujocoPlant().parameters
    factors = rng.uniform(0.8, 1.2, (4, n))
    over = {
        "inertia_kg_m2": nominal.inertia_kg_m2 * factors[0],
        "viscous_Nm_s_per_rad": nominal.viscous_Nm_s_per_rad * factors[1],
        "coulomb_Nm": nominal.coulomb_Nm * factors[2],
        "torque_per_volt_Nm_per_V": nominal.torque_per_volt_Nm_per_V * factors[3],
    }
    plant = Plant(n, overrides=over, threads=threads)
    res = run_closed_loop(plant, Encoder(4000, offsets), PID(), REF, duration_s=0.03)
    plant.close()
    assert res.n_drills == n and res.edges is not None and res.edges.drill is not None
    for i in range(n):
        single = MujocoPlant(overrides={k: float(v[i]) for k, v in over.items()})
        rec = run_closed_loop(single, Encoder(4000, float(offsets[i])), PID(), REF, duration_s=0.03)
        assert np.max(np.abs(res.angle_true_rad[:, i] - rec.angle_true_rad)) < 1e-12
        np.testing.assert_array_equal(res.encoder_counts[:, i], rec.encoder_counts)
        np.testing.assert_allclose(res.command_V[:, i], rec.command_V, rtol=0, atol=1e-9)
        ev = res.edges.of(i)
        assert rec.edges is not None and len(ev) == len(rec.edges)
        np.testing.assert_allclose(ev.time_s, rec.edges.time_s, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(ev.counts_after, rec.edges.counts_after)
    assert res.metadata["mujoco_warnings"] == {}


def test_scalar_bank_runs_any_controller_in_the_batch() -> None:
    from controllers.dwell import DwellAmplitude

    offsets = np.array([0.3, 0.7]) * DELTA
    plant = Plant(2, threads=1)
    res = run_closed_loop(
        plant, Encoder(4000, offsets), [DwellAmplitude(), DwellAmplitude()], REF, duration_s=0.02
    )
    for i in range(2):
        rec = run_closed_loop(
            MujocoPlant(), Encoder(4000, float(offsets[i])), DwellAmplitude(), REF, duration_s=0.02
        )
        assert np.max(np.abs(res.angle_true_rad[:, i] - rec.angle_true_rad)) < 1e-12


def test_encoder_with_offset_arrays_matches_one_encoder_per_drill() -> None:
    offsets = np.array([0.1, 0.5, 0.9]) * DELTA
    enc = Encoder(4000, offsets)
    theta = np.random.default_rng(3).uniform(-5 * DELTA, 5 * DELTA, (50, 3))
    for i, a in enumerate(offsets):
        np.testing.assert_array_equal(enc.counts(theta)[:, i], Encoder(4000, float(a)).counts(theta[:, i]))
    with pytest.raises(Exception, match="offset_angle"):
        Encoder(4000, np.array([0.0, 0.5 * DELTA]))

"""Effect blocks on the loop: command stages against exact references, joint terms reset."""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import quad

from rosdrill.identify.bench import effect_hook
from rosdrill.sim.blocks import ClipStage, DelayStage, LagStage, WindowedStage, WindowedTerm
from rosdrill.sim.control import make_controller
from rosdrill.sim.encoder import Encoder
from rosdrill.sim.loop import run_closed_loop
from rosdrill.sim.plant import Plant
from rosdrill.sim.reference import SinusoidReference

DELTA = 2 * math.pi / 4000


def test_delay_stage_is_a_whole_step_shift_per_drill() -> None:
    stage = DelayStage(np.array([0.0, 3e-5, 5e-5]))
    stage.reset(3, 1e-5)
    u = np.random.default_rng(0).normal(size=(40, 3))
    out = np.array([stage.apply(row, slice(0, 3)) for row in u])
    for i, steps in enumerate((0, 3, 5)):
        expected = np.concatenate([np.zeros(steps), u[: len(u) - steps, i]])
        np.testing.assert_array_equal(out[:, i], expected)


def test_a_fractional_delay_gives_each_step_the_exact_mean_of_the_delayed_command() -> None:
    """tau = 1.6 steps: each step's output is the mean over the step of u(t - tau), u held
    per step (the exact integral of the piecewise-constant shifted signal)."""
    h, tau = 2.5e-5, 4e-5
    stage = DelayStage(tau)
    stage.reset(1, h)
    u = np.random.default_rng(1).normal(size=30)
    out = np.array([float(stage.apply(np.array([x]), slice(0, 1))[0]) for x in u])

    def held(t: float) -> float:  # u(t) with u_j held over [j h, (j + 1) h), zero before
        j = math.floor(t / h + 1e-12)
        return 0.0 if j < 0 else float(u[j])

    for n in range(len(u)):
        lo, hi = n * h - tau, (n + 1) * h - tau
        edges = sorted({lo, hi, *[j * h for j in range(math.ceil(lo / h), math.floor(hi / h) + 1)]})
        mean = sum(held(0.5 * (a + b)) * (b - a) for a, b in zip(edges, edges[1:], strict=False)) / h
        assert abs(out[n] - mean) < 1e-12, n


def test_clip_stage_clips_symmetrically() -> None:
    stage = ClipStage(3.2)
    stage.reset(2, 1e-5)
    np.testing.assert_array_equal(stage.apply(np.array([5.0, -4.0]), slice(0, 2)), [3.2, -3.2])
    np.testing.assert_array_equal(stage.apply(np.array([1.0, -0.5]), slice(0, 2)), [1.0, -0.5])


class _Constant:
    """A joint term of 1 N m on every drill (what a window lets through is what is seen)."""

    def torque(self, q: object, qd: object, t: object, sl: slice) -> np.ndarray:
        return np.ones(sl.stop - sl.start)

    def friction_level(self, qd: object, sl: slice) -> np.ndarray:
        return np.ones(sl.stop - sl.start)


def test_a_windowed_term_takes_one_window_for_all_drills_or_each_drills_own() -> None:
    """One window for all (scalars), or each drill its own (arrays over the batch's
    drills, as models side by side have), in each chunk of drills a thread steps."""
    one = WindowedTerm(_Constant(), 0.1, 0.2)
    assert one.torque(None, None, 0.15, slice(0, 3)).tolist() == [1.0, 1.0, 1.0]
    assert one.torque(None, None, 0.25, slice(0, 3)) == 0.0
    each = WindowedTerm(_Constant(), np.array([0.1, 0.3, 0.0]), np.array([0.2, 0.5, 1.0]))
    assert each.torque(None, None, 0.15, slice(0, 3)).tolist() == [1.0, 0.0, 1.0]
    assert each.friction_level(None, slice(0, 3)).tolist() == [1.0, 0.0, 1.0]
    assert each.torque(None, None, 0.35, slice(1, 3)).tolist() == [1.0, 1.0]  # drills 1 and 2
    assert each.torque(None, None, 0.6, slice(0, 2)) == 0.0
    # one time per drill
    got = each.torque(None, None, np.array([0.15, 0.15, 1.5]), slice(0, 3))
    assert got.tolist() == [1.0, 0.0, 0.0]
    # one window for all, one time per drill (after the chunk's scalar calls above)
    assert one.torque(None, None, np.array([0.15, 0.25, 0.1]), slice(0, 3)).tolist() == [1.0, 0.0, 1.0]
    assert one.friction_level(None, slice(0, 3)).tolist() == [1.0, 0.0, 1.0]
    assert one.torque(None, None, 0.15, slice(0, 3)).tolist() == [1.0, 1.0, 1.0]
    assert one.friction_level(None, slice(0, 3)).tolist() == [1.0, 1.0, 1.0]


def test_a_windowed_stage_takes_each_drills_own_window() -> None:
    """A clip at 1 V on in 0-2 steps for drill 0 and 2-4 steps for drill 1 (h = 1 s)."""
    stage = WindowedStage(ClipStage(1.0), np.array([0.0, 2.0]), np.array([2.0, 4.0]))
    stage.reset(2, 1.0)
    got = [stage.apply(np.array([3.0, 3.0]), slice(0, 2)).tolist() for _ in range(5)]
    assert got == [[1.0, 3.0], [1.0, 3.0], [3.0, 1.0], [3.0, 1.0], [3.0, 3.0]]
    single = WindowedStage(ClipStage(1.0), 1.0, 2.0)
    single.reset(1, 1.0)
    assert [float(np.squeeze(single.apply(np.array([3.0]), slice(0, 1)))) for _ in range(3)] == [
        3.0,
        1.0,
        3.0,
    ]


def test_lag_stage_gives_the_exact_mean_of_the_lag_over_each_step() -> None:
    """tau x' + x = u held over each step: the stage returns the mean of x over the step
    (checked by quadrature of the exact response) and carries its end value."""
    tau, h = 5e-5, 1e-5
    stage = LagStage(tau)
    stage.reset(1, h)
    x = 0.0
    for u in (1.0, 1.0, -2.0, 0.5):
        mean = float(stage.apply(np.array([u]), slice(0, 1))[0])

        def response(t: float, x0: float = x, u: float = u) -> float:
            return u + (x0 - u) * math.exp(-t / tau)

        exact, _ = quad(response, 0.0, h, epsabs=1e-15)
        assert abs(mean - exact / h) < 1e-12
        x = response(h)
    assert abs(float(stage.state[0]) - x) < 1e-12


def test_a_hook_reused_on_the_same_plant_gives_the_same_run() -> None:
    """The joint terms move the joint's friction level each step; a new run on the same
    plant starts from the joint's own level again."""
    hook = effect_hook(
        {
            "stribeck_friction": {"stribeck": 3e-3, "stribeck_velocity": 3.0},
            "input_delay": {"delay": 3e-5},
        }
    )
    plant = Plant()
    ref = SinusoidReference(math.radians(0.2), 500.0)
    enc = Encoder(4000, 0.3 * DELTA)
    pid = make_controller("pid")
    runs = [run_closed_loop(plant, enc, pid, ref, duration_s=0.02, hook=hook) for _ in range(2)]
    assert runs[0].angle_true_rad is not None and runs[1].angle_true_rad is not None
    np.testing.assert_array_equal(runs[0].angle_true_rad, runs[1].angle_true_rad)
    assert float(plant.model.dof_frictionloss[0]) > 0


def test_a_command_sequence_is_the_stages_applied_step_by_step() -> None:
    """`command_sequence` (the stages over a whole window at once, as the edge fit's
    side-by-side windows use them) against the stages applied one physics step at a time,
    as the loop does: the same numbers, bit for bit, with a window and per-drill starts."""
    from rosdrill.sim.blocks import WindowedStage, command_sequence

    h, n, steps = 2.5e-5, 5, 300
    rng = np.random.default_rng(3)
    u = rng.normal(0.0, 2.0, (steps, n))
    first = np.array([0, 40, 2000, 7, 13000])  # physics step of each drill's first row

    class StepOnly:
        """A stage with no whole-sequence form: `command_sequence` then steps it."""

        def __init__(self) -> None:
            self.inner = ClipStage(3.0)

        def reset(self, n: int, timestep_s: float) -> None:
            self.inner.reset(n, timestep_s)

        def apply(self, command_V: np.ndarray, sl: slice) -> np.ndarray:
            return np.asarray(self.inner.apply(command_V, sl))

    def chain(step_only: bool) -> list[object]:
        out: list[object] = [
            DelayStage(np.array([3e-5, 0.0, 1.1e-4, 2.5e-5, 7.7e-5])),
            WindowedStage(LagStage(np.array([1e-5, 4e-5, 2e-4, 3e-6, 9e-5])), 0.04, 0.3),
            WindowedStage(ClipStage(1.5), 0.001, 0.05),
        ]
        return [*out, StepOnly()] if step_only else out

    for step_only in (False, True):  # each stage over the whole sequence; step by step
        got = command_sequence(chain(step_only), h, u, first)
        stages = chain(step_only)
        for st in stages:
            st.reset(n, h)  # type: ignore[attr-defined]
        want = np.empty_like(u)
        for i in range(n):  # one drill at a time, each its own step counter
            col = slice(i, i + 1)
            for st in stages:
                if isinstance(st, WindowedStage):
                    st.start_at(int(first[i]))
            for s in range(steps):
                x = u[s, col]
                for st in stages:
                    x = st.apply(x, col)  # type: ignore[attr-defined]
                want[s, i] = x[0]
        assert np.array_equal(got, want)

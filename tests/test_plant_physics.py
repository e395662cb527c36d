"""The MJCF drill against exact references: dry friction, and accuracy at 500 Hz."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from rosdrill.analysis.exact import held_response_error
from rosdrill.sim.plant import DEFAULT_MODEL_PATH, MujocoPlant
from tests.reference_models import coulomb_stick_peak


def _variant(tmp_path: Path, replacements: dict[str, str]) -> Path:
    text = DEFAULT_MODEL_PATH.read_text()
    for old, new in replacements.items():
        assert old in text, old
        text = text.replace(old, new)
    path = tmp_path / "variant.xml"
    path.write_text(text)
    return path


MUJOCO_DEFAULT_FRICTION = {
    'solreffriction="5e-5 1" solimpfriction="0.9999 0.9999 0.001 0.5 2"': "",
}
EULER_1E4 = {'timestep="2.5e-5" integrator="RK4"': 'timestep="1e-4" integrator="Euler"'}
STEP_5E5 = {'timestep="2.5e-5"': 'timestep="5e-5"', 'solreffriction="5e-5 1"': 'solreffriction="1e-4 1"'}
DELTA = 2 * math.pi / 4000


def creep_speed(plant: MujocoPlant, duration_s: float = 0.2) -> float:
    """Mean speed over the second half of a run under half the friction torque."""
    p = plant.parameters
    plant.reset()
    plant.set_command(0.5 * p.coulomb_Nm / p.torque_per_volt_Nm_per_V)
    n = round(duration_s / p.timestep_s)
    for _ in range(n // 2):
        plant.step()
    theta_mid, t_mid = plant.angle_rad[0], plant.time_s
    for _ in range(n - n // 2):
        plant.step()
    return abs(plant.angle_rad[0] - theta_mid) / (plant.time_s - t_mid)


def test_dry_friction_holds_under_half_the_friction_torque() -> None:
    """Creep over a 0.24 s run (longer than the default run) moves less than 1e-3 Δ."""
    plant = MujocoPlant()
    speed = creep_speed(plant, duration_s=0.24)
    assert speed * 0.24 < 1e-3 * DELTA, speed
    assert abs(plant.angle_rad[0]) < 1e-3 * DELTA


def test_mujoco_default_friction_creeps(tmp_path: Path) -> None:
    """The check discriminates: MuJoCo's default solref/solimp fail it by far."""
    plant = MujocoPlant(_variant(tmp_path, MUJOCO_DEFAULT_FRICTION))
    assert creep_speed(plant) > 1e-4


def stick_slip_peak(plant: MujocoPlant, frequency_hz: float, t_end_s: float) -> tuple[float, float]:
    p = plant.parameters
    amp = 2.0 * p.coulomb_Nm
    omega = 2 * math.pi * frequency_hz
    h = p.timestep_s
    plant.reset()
    peak = 0.0
    for _ in range(round(t_end_s / h)):
        # Torque held over each physics step at its mid-point value.
        plant.set_command(amp * math.sin(omega * (plant.time_s + h / 2)) / p.torque_per_volt_Nm_per_V)
        plant.step()
        peak = max(peak, abs(plant.angle_rad[0]))
    ref, _, _ = coulomb_stick_peak(
        lambda t: amp * math.sin(omega * t), p.inertia_kg_m2, p.viscous_Nm_s_per_rad, p.coulomb_Nm, t_end_s
    )
    return peak, ref


def test_stick_slip_peak_matches_exact_coulomb_with_stick() -> None:
    peak, ref = stick_slip_peak(MujocoPlant(), 50.0, 0.1)
    assert abs(peak - ref) / ref < 0.02, (peak, ref)


def test_mujoco_default_friction_stick_slip_is_wrong(tmp_path: Path) -> None:
    """Regression guard for the model choice: the defaults are far off (>20 %)."""
    peak, ref = stick_slip_peak(MujocoPlant(_variant(tmp_path, MUJOCO_DEFAULT_FRICTION)), 50.0, 0.1)
    assert abs(peak - ref) / ref > 0.2, (peak, ref)


def forced_response_error(
    plant: MujocoPlant, control_rate_hz: float = 20_000.0, coulomb: bool = False
) -> tuple[float, float]:
    """Amplitude (relative) and phase (deg) error of the 500 Hz steady state.

    The command is a 500 Hz sinusoid held over each control period, as the loop holds
    it; the reference is the exact solution of J th'' + b th' = kt u for that input
    (friction off), or of J th'' + b th' + Fc sgn(th') = kt u with true stick
    (``coulomb``).
    """
    if not coulomb:
        plant.set_parameters(coulomb_Nm=0.0)
    p = plant.parameters
    n_sub = round(1.0 / (control_rate_hz * p.timestep_s))
    period = n_sub * p.timestep_s
    omega = 2 * math.pi * 500.0
    n = round(0.12 / period)
    t = np.arange(n) * period
    u = 4.0 * np.sin(omega * t)
    plant.reset()
    theta = np.empty(n + 1)
    theta[0] = plant.angle_rad[0]
    for k in range(n):
        plant.set_command(u[k])
        for _ in range(n_sub):
            plant.step()
        theta[k + 1] = plant.angle_rad[0]
    return held_response_error(theta, u, period, p, 500.0, coulomb=coulomb)


def test_forced_response_at_500_hz_matches_exact_solution() -> None:
    rel_amp, dphi_deg = forced_response_error(MujocoPlant())
    assert abs(rel_amp) < 0.005, rel_amp
    assert abs(dphi_deg) < 0.5, dphi_deg
    # In fact RK4 is exact to rounding on this held-input linear system:
    assert abs(rel_amp) < 1e-9 and abs(dphi_deg) < 1e-6


def test_forced_response_with_coulomb_friction_matches_exact_stick_slip() -> None:
    """At the drill's operating point, friction on: the stroke within 0.5 %, phase 0.5 deg.

    The reference has exact stick and slip (closed form per hold interval). MuJoCo's
    friction constraint takes the sign of the end-of-step speed, so the friction torque
    reverses about one step early at each turnaround: the error grows with the step
    (scripts/timestep_study.py), and it is what sets the 2.5e-5 s timestep.
    """
    rel_amp, dphi_deg = forced_response_error(MujocoPlant(), coulomb=True)
    assert abs(rel_amp) < 0.005, rel_amp
    assert abs(dphi_deg) < 0.5, dphi_deg


def test_a_5e5_step_fails_the_coulomb_forced_response(tmp_path: Path) -> None:
    """Why not one step per control period: at 5e-5 s the stroke is 0.66 % short."""
    rel_amp, _ = forced_response_error(MujocoPlant(_variant(tmp_path, STEP_5E5)), coulomb=True)
    assert rel_amp < -0.005, rel_amp


@pytest.mark.parametrize(
    ("replacements", "rate_hz", "min_phase_error_deg"),
    [
        (EULER_1E4, 10_000.0, 5.0),  # semi-implicit Euler lags by omega h / 2 = 9 deg
        ({'integrator="RK4"': 'integrator="Euler"'}, 20_000.0, 0.5),  # 2.2 deg at 2.5e-5 s
    ],
)
def test_euler_fails_the_accuracy_check(
    tmp_path: Path, replacements: dict[str, str], rate_hz: float, min_phase_error_deg: float
) -> None:
    """The check discriminates: Euler's phase lag omega h / 2 breaks the 0.5 deg bound."""
    _, dphi_deg = forced_response_error(
        MujocoPlant(_variant(tmp_path, replacements)), control_rate_hz=rate_hz
    )
    assert abs(dphi_deg) > min_phase_error_deg, dphi_deg


def test_default_command_and_friction_share_are_plausible() -> None:
    """0.2 deg at 500 Hz needs a command well inside +-10 V; friction is a minor share."""
    p = MujocoPlant().parameters
    omega = 2 * math.pi * 500.0
    amp = math.radians(0.2)
    torque_needed = amp * math.hypot(p.inertia_kg_m2 * omega**2, p.viscous_Nm_s_per_rad * omega)
    command = torque_needed / p.torque_per_volt_Nm_per_V
    assert command < 0.5 * p.command_limit_V, command
    share = p.coulomb_Nm / torque_needed
    assert 0.01 < share < 0.1, share


@pytest.mark.parametrize("seed", [0, 1])
def test_no_mujoco_warnings_under_pseudo_random_control(seed: int) -> None:
    """Menagerie-style: step under random commands over the whole range, no warnings."""
    plant = MujocoPlant()
    rng = np.random.default_rng(seed)
    limit = plant.parameters.command_limit_V
    plant.reset()
    for _ in range(400):
        plant.set_command(float(rng.uniform(-1.2 * limit, 1.2 * limit)))  # also out of range
        for _ in range(5):
            plant.step()
    assert plant.warnings() == {}
    assert math.isfinite(plant.angle_rad[0])


def test_a_physics_variant_at_the_assets_own_step_is_the_asset() -> None:
    """`physics_variant` (MjSpec): at the asset's step it compiles to the asset's options
    and friction solref; at another step h, the timestep and a friction time constant of
    2 h, the integrator kept; a step that is not a positive number is refused by name."""
    import mujoco

    from rosdrill.io.errors import InputError
    from rosdrill.sim.plant import physics_variant

    asset = mujoco.MjModel.from_xml_path(str(DEFAULT_MODEL_PATH))
    same = physics_variant(float(asset.opt.timestep)).compile()
    assert same.opt.timestep == asset.opt.timestep and same.opt.integrator == asset.opt.integrator
    np.testing.assert_array_equal(same.dof_solref, asset.dof_solref)
    np.testing.assert_array_equal(same.dof_solimp, asset.dof_solimp)
    fine = physics_variant(5e-6).compile()
    assert fine.opt.timestep == 5e-6 and fine.opt.integrator == asset.opt.integrator
    np.testing.assert_allclose(fine.dof_solref[:, 0], 1e-5, rtol=1e-12)
    for bad in (0.0, -1e-5, math.nan, "5e-6"):
        with pytest.raises(InputError, match="timestep_s"):
            physics_variant(bad)  # type: ignore[arg-type]


def test_mujoco_warnings_logged_sends_each_threads_warning_to_the_log_and_restores_the_handler(
    capfd: pytest.CaptureFixture[str], caplog: pytest.LogCaptureFixture
) -> None:
    """A model MuJoCo cannot integrate (negative damping, a nanogram): inside
    `mujoco_warnings_logged` its warning is a log record from any thread, nested blocks
    keep it so, and the handler before the outer block (here a user's own) is back."""
    import logging
    from concurrent.futures import ThreadPoolExecutor

    import mujoco

    from rosdrill.sim.plant import mujoco_warnings_logged

    m = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><body><joint type="hinge" damping="-1e9"/>'
        '<geom size=".1" mass="1e-9"/></body></worldbody></mujoco>'
    )

    def unstable(_: int) -> int:
        d = mujoco.MjData(m)
        d.qvel[0] = 1.0
        for _ in range(50):
            mujoco.mj_step(m, d)
        return int(d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number)

    users: list[str] = []
    mujoco.set_mju_user_warning(users.append)
    try:
        log = logging.getLogger("rosdrill.test")
        with caplog.at_level(logging.DEBUG, logger="rosdrill.test"):
            with mujoco_warnings_logged(log):
                with mujoco_warnings_logged(log), ThreadPoolExecutor(3) as pool:
                    assert list(pool.map(unstable, range(6))) == [1] * 6
                assert unstable(0) == 1  # the inner block closed: still logged
        assert sum("huge value in QACC" in r.getMessage() for r in caplog.records) == 7
        assert users == [] and "WARNING" not in "".join(capfd.readouterr())
        assert unstable(0) == 1 and len(users) == 1  # the user's handler is back
    finally:
        mujoco.set_mju_user_warning(None)
    unstable(0)
    assert "WARNING: Nan, Inf or huge value in QACC" in capfd.readouterr().err  # and MuJoCo's own

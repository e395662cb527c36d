"""The golden cases: seeded runs whose trajectories are frozen in tests/golden/.

Only `scripts/regen_golden.py` writes the files; `tests/test_golden.py` compares.
"""

from __future__ import annotations

from pathlib import Path

from rosdrill.config import parse_config
from rosdrill.experiment import Experiment
from rosdrill.io.record import RunRecord

GOLDEN_DIR = Path(__file__).resolve().parent / "golden"

#: name -> experiment config (TOML tables); seeds are explicit.
CASES: dict[str, dict[str, dict[str, object]]] = {
    # The default experiment: A_d = 0.2 deg, 500 Hz, PID, offset drawn with seed 0, 0.2 s.
    "default_pid": {"run": {"seed": 0}},
    # A controller that acts on edge timestamps: the edge solver feeds back into the motion.
    "dwell_amplitude": {
        "run": {"seed": 3},
        "loop": {"duration_s": 0.06},
        "controller": {"name": "dwell-amplitude"},
    },
}


def golden_path(name: str) -> Path:
    return GOLDEN_DIR / f"{name}.npz"


#: name -> hidden effects of a simulated bench run (rosdrill's bench generator), 0.05 s.
BENCH_CASES: dict[str, dict[str, dict[str, float]]] = {
    "bench_lag_cogging_hysteresis": {
        "motor_inductance": {"electrical_time_constant": 5e-5},
        "cogging_torque": {"cogging": 2.5e-3, "cogging_period": 0.015},
        "encoder_hysteresis": {"hysteresis": 3e-4},
    },
    "bench_delay_stribeck_clip_bias": {
        "input_delay": {"delay": 4e-5},
        "stribeck_friction": {"stribeck": 3.5e-3, "stribeck_velocity": 3.0},
        "command_saturation": {"saturation": 3.2},
        "torque_bias": {"torque_bias": -2e-3},
        "asymmetric_friction": {"coulomb_extra_pos": 1e-3, "viscous_extra_pos": 1.5e-4},
        "periodic_disturbance": {"disturbance": 3e-3, "disturbance_frequency": 230.0},
        "torsional_stiffness": {"stiffness": 0.3},
    },
}
ALL_CASES = sorted(CASES) + sorted(BENCH_CASES)


def run_case(name: str) -> RunRecord:
    if name in BENCH_CASES:
        from rosdrill.identify.bench import bench_run

        return bench_run(BENCH_CASES[name], seed=11, duration_s=0.05)
    cfg = parse_config(CASES[name])
    return Experiment(cfg).run()

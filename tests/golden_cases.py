"""The golden cases: seeded runs whose trajectories are frozen in tests/golden/.

Only `scripts/regen_golden.py` writes the files; `tests/test_golden.py` compares.
"""

from __future__ import annotations

from pathlib import Path

from rosdrill.config import parse_config
from rosdrill.experiment import Experiment
from rosdrill.record import RunRecord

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


def run_case(name: str) -> RunRecord:
    cfg = parse_config(CASES[name])
    return Experiment(cfg).run()

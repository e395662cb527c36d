"""The Ros-Drill case: the one place for its constants (Zhang & Gao, Sec. IV; SI units).

A_d = 0.2 deg at f_d = 500 Hz, read by a 4000 counts/rev encoder (0.09 deg), a 20 kHz
controller, a +-10 V amplifier. Every default of the CLI, the configuration, the
Monte Carlo, the sweeps, the benchmarks and the paper's claims comes from here.
"""

from __future__ import annotations

import math

AMPLITUDE_DEG = 0.2
AMPLITUDE_RAD = math.radians(AMPLITUDE_DEG)
FREQUENCY_HZ = 500.0
COUNTS_PER_REV = 4000
RESOLUTION_RAD = 2.0 * math.pi / COUNTS_PER_REV
CONTROL_RATE_HZ = 20_000.0
COMMAND_LIMIT_V = 10.0
DURATION_S = 0.2
#: cycles judged at the end of a run (`rosdrill.analysis.outcome.judge`)
JUDGE_CYCLES = 20

"""Suite-wide settings.

The suite runs on two pytest-xdist workers (pyproject.toml, ``-n 2``). Each worker and
each CLI subprocess it starts uses one BLAS thread: on the 2-core machine a calibration
took 7.7 s wall (8.3 s CPU) with OpenBLAS's two threads and 6.1 s with one, and two
workers with two threads each oversubscribe the cores. The workers are started after
this file is read, so they inherit the setting; a user's own setting is kept.
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

"""rosdrill: a physics-simulated testbed for the Ros-Drill and its extreme low-resolution encoder.

Blocks: `rosdrill.plant` (MuJoCo), `rosdrill.encoder` (offset-angle encoder),
`controllers` (pluggable control laws), `rosdrill.loop` (sample and hold),
`rosdrill.record` (the run and its file), `rosdrill.rerun_log` (live recording).
"""

from rosdrill.encoder import EdgeEvents, Encoder
from rosdrill.errors import InputError
from rosdrill.loop import SinusoidReference, run_closed_loop
from rosdrill.plant import MujocoPlant
from rosdrill.record import RunRecord, load_run

__all__ = [
    "EdgeEvents",
    "Encoder",
    "InputError",
    "MujocoPlant",
    "RunRecord",
    "SinusoidReference",
    "load_run",
    "run_closed_loop",
]

"""rosdrill: a physics-simulated testbed for the Ros-Drill and its extreme low-resolution encoder.

Blocks: `rosdrill.plant` (MuJoCo), `rosdrill.encoder` (offset-angle encoder),
`controllers` (pluggable control laws), `rosdrill.loop` (sample and hold),
`rosdrill.record` (the run and its file), `rosdrill.rerun_log` (live recording).
The names below are imported lazily, so the `controllers` package can depend on
`rosdrill.encoder` without a cycle.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "EdgeEvents": "rosdrill.encoder",
    "Encoder": "rosdrill.encoder",
    "InputError": "rosdrill.errors",
    "MujocoPlant": "rosdrill.plant",
    "RunRecord": "rosdrill.record",
    "load_run": "rosdrill.record",
    "SinusoidReference": "rosdrill.loop",
    "run_closed_loop": "rosdrill.loop",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'rosdrill' has no attribute {name!r}")

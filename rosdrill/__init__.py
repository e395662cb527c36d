"""rosdrill: a physics-simulated testbed for the Ros-Drill and its extreme low-resolution encoder.

Layers, each importing only those below it:

- `rosdrill.io`: the run record and its file, errors, units, the rerun sink;
- `rosdrill.sim`: plant (MuJoCo), encoder and edge solver, references, effect blocks,
  the controller protocol, the loop (one drill or N);
- `rosdrill.analysis`: the paper's closed forms, per-cycle descriptors, the outcome
  judge, the paper's claims reproduced;
- `rosdrill.identify`: the effect library, the calibration, the simulated bench, the
  replay of a run through a model and the refinement by simulation error;
- `rosdrill.scale`: sweeps, Monte Carlo, throughput;
- `rosdrill.config`, `rosdrill.experiment`, `rosdrill.cli`: composition.

`rosdrill.case` holds the Ros-Drill constants. The control laws are a separate
package (``controllers``), found only through the ``rosdrill.controllers`` entry
points. The names below are imported on first use, so ``import rosdrill`` stays cheap.

Scripted experiments: `rosdrill.run`, `rosdrill.run_many` (`rosdrill.api`); a measured
run against a model: `rosdrill.calibrate`, `rosdrill.replay`; and the
assertions of `rosdrill.testing` with the pytest plugin (`rosdrill.pytest_plugin`).
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "EdgeEvents": "rosdrill.io.record",
    "Encoder": "rosdrill.sim.encoder",
    "InputError": "rosdrill.io.errors",
    "MujocoPlant": "rosdrill.sim.plant",
    "Plant": "rosdrill.sim.plant",
    "RunRecord": "rosdrill.io.record",
    "load_run": "rosdrill.io.record",
    "SinusoidReference": "rosdrill.sim.reference",
    "MultisineReference": "rosdrill.sim.reference",
    "run_closed_loop": "rosdrill.sim.loop",
    "judge": "rosdrill.analysis.outcome",
    "Outcome": "rosdrill.analysis.outcome",
    "Experiment": "rosdrill.experiment",
    "ExperimentConfig": "rosdrill.config",
    "Run": "rosdrill.api",
    "run": "rosdrill.api",
    "run_many": "rosdrill.api",
    "calibrate": "rosdrill.identify.calibration",
    "replay": "rosdrill.identify.replay",
    "load_replay_run": "rosdrill.identify.replay",
    "model_from_config": "rosdrill.identify.replay",
    "model_from_run": "rosdrill.identify.replay",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name == "testing":  # rosdrill.testing: the assertion helpers
        return importlib.import_module("rosdrill.testing")
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'rosdrill' has no attribute {name!r}")

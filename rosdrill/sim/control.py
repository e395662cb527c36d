"""The controller side of the loop: what a controller sees, and how one is found.

A controller is sampled: at each control instant t_k the loop calls
``step(t_k, measured_angle_rad, reference_rad, edges)`` and holds the returned
command (volts) until t_{k+1}. ``edges`` holds the encoder edge events
(capture-timer times) that occurred in (t_{k-1}, t_k]. ``reset(context)`` is called
once before the first step with what the loop knows of itself.

Controllers are found by name in the ``rosdrill.controllers`` entry-point group and
nowhere else: the laws shipped with rosdrill (the ``controllers`` package) declare
theirs in rosdrill's pyproject.toml, and a package outside this project plugs in the
same way, in its own pyproject.toml::

    [project.entry-points."rosdrill.controllers"]
    my-law = "my_package.module:MyController"

The class is called with the keyword parameters of the run's ``[controller.params]``.
A class that sets ``vectorised = True`` takes arrays of measured angles (one per
drill) and per-drill parameter arrays, and returns one command per drill; every other
controller runs one instance per drill behind a `ScalarBank`.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from rosdrill.io.errors import InputError
from rosdrill.io.record import EdgeEvents

__all__ = [
    "ENTRY_POINT_GROUP",
    "BatchController",
    "Controller",
    "LoopContext",
    "ScalarBank",
    "available",
    "controller_class",
    "controller_defaults",
    "make_batch_controller",
    "make_controller",
]

ENTRY_POINT_GROUP = "rosdrill.controllers"
F64 = NDArray[np.float64]


@dataclass(frozen=True)
class LoopContext:
    """What a controller may know about the loop it runs in.

    Attributes
    ----------
    control_period_s : sampling period of the controller.
    resolution_rad : encoder resolution delta.
    command_limit_V : amplifier range (symmetric), volts.
    reference_amplitude_rad, reference_frequency_hz : the sinusoidal set-point
        theta_d = A_d sin(2 pi f_d t) (for another reference: its main amplitude and
        frequency).
    """

    control_period_s: float
    resolution_rad: float
    command_limit_V: float
    reference_amplitude_rad: float
    reference_frequency_hz: float


@runtime_checkable
class Controller(Protocol):
    """Anything with ``reset`` and ``step`` of these signatures is a controller."""

    def reset(self, context: LoopContext) -> None: ...

    def step(
        self,
        time_s: float,
        measured_angle_rad: Any,
        reference_rad: float,
        edges: EdgeEvents,
    ) -> Any: ...


class BatchController(Protocol):
    """A controller for N drills: (n,) measured angles in, (n,) commands out.

    ``edges`` holds every drill's edge events of the last period, with a drill index
    (`rosdrill.io.record.EdgeEvents.drill`).
    """

    def reset(self, context: LoopContext, n: int) -> None: ...

    def step(
        self, time_s: float, measured_angle_rad: F64, reference_rad: float, edges: EdgeEvents
    ) -> F64: ...


class ScalarBank:
    """Scalar controllers (one per drill) behind the batch interface.

    Correct for every controller, vectorised for none: its cost is N Python calls per
    control period. A vectorised controller (``vectorised = True``) is used directly.
    """

    def __init__(self, controllers: list[Controller]) -> None:
        self.controllers = controllers

    def reset(self, context: LoopContext, n: int) -> None:
        if len(self.controllers) != n:
            raise InputError("controller", f"{n} scalar controllers, one per drill", len(self.controllers))
        for c in self.controllers:
            c.reset(context)

    def step(self, time_s: float, measured_angle_rad: F64, reference_rad: float, edges: EdgeEvents) -> F64:
        out = np.empty(len(self.controllers))
        for i, c in enumerate(self.controllers):
            ev = edges.of(i) if len(edges) else EdgeEvents()
            out[i] = c.step(time_s, float(measured_angle_rad[i]), reference_rad, ev)
        return out


class VectorisedOne:
    """A vectorised controller driving N drills with one instance (arrays in, arrays out).

    One drill gets floats: a vectorised law runs the same operations on floats and on
    arrays, and floats are the cheaper of the two.
    """

    def __init__(self, controller: Any) -> None:
        self.controller = controller
        self._one = False
        self._out = np.zeros(1)

    def reset(self, context: LoopContext, n: int) -> None:
        self._one = n == 1
        self.controller.reset(context)

    def step(self, time_s: float, measured_angle_rad: F64, reference_rad: float, edges: EdgeEvents) -> F64:
        """The commands; for one drill a (1,) array that the next call overwrites."""
        if self._one:
            self._out[0] = self.controller.step(time_s, float(measured_angle_rad[0]), reference_rad, edges)
            return self._out
        return np.asarray(
            self.controller.step(time_s, measured_angle_rad, reference_rad, edges), dtype=np.float64
        )


def available() -> dict[str, Any]:
    """Controller entry points by name (every installed law, rosdrill's own included)."""
    return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}


def controller_class(name: str) -> type:
    """The class registered under ``name``."""
    registry = available()
    if name not in registry:
        known = ", ".join(sorted(registry)) or "(none installed: pip install the package)"
        raise InputError("controller.name", f"one of {known}", name)
    cls = registry[name].load()
    if not inspect.isclass(cls):
        raise InputError("controller.name", "an entry point naming a class", name)
    return cls


def controller_defaults(name: str) -> dict[str, Any]:
    """The default keyword parameters of the controller registered under ``name``."""
    sig = inspect.signature(controller_class(name))
    return {k: p.default for k, p in sig.parameters.items() if p.default is not inspect.Parameter.empty}


def check_parameters(name: str, params: dict[str, Any]) -> None:
    """Refuse keyword parameters the controller's constructor does not take."""
    accepted = inspect.signature(controller_class(name)).parameters
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in accepted.values()):
        return
    for key in params:
        if key not in accepted:
            raise InputError(
                f"controller.params.{key}",
                f"one of {', '.join(accepted) or '(none)'} for controller {name!r}",
            )


def make_controller(name: str, **params: Any) -> Controller:
    """Build the controller registered under ``name`` with keyword parameters."""
    check_parameters(name, params)
    try:
        controller = controller_class(name)(**params)
    except TypeError as exc:  # a value of the wrong type reaching the law's arithmetic
        raise InputError(
            f"controller.params ({name})", f"values of the types the law takes ({exc})"
        ) from None
    if not isinstance(controller, Controller):
        raise InputError("controller.name", "a class with reset(context) and step(...) methods", name)
    return controller


def make_batch_controller(name: str, n: int, per_drill: list[dict[str, Any]]) -> BatchController:
    """N drills' controller: one vectorised instance with (n,) parameter arrays, or a bank.

    ``per_drill[i]`` holds drill i's parameters; a vectorised law gets, for each key,
    the array of the drills' values (a key some drills lack takes the law's default).
    """
    if len(per_drill) != n:
        raise InputError("controller.params", f"one parameter set per drill ({n})", len(per_drill))
    cls = controller_class(name)
    if getattr(cls, "vectorised", False):
        defaults = controller_defaults(name)
        arrays: dict[str, Any] = {}
        for k in sorted({k for p in per_drill for k in p}):
            check_parameters(name, {k: None})
            values = [p.get(k, defaults.get(k)) for p in per_drill]
            arrays[k] = values[0] if all(repr(v) == repr(values[0]) for v in values) else values
        return VectorisedOne(make_controller(name, **arrays))
    return ScalarBank([make_controller(name, **p) for p in per_drill])

"""Pluggable controllers for the rosdrill closed loop.

Controllers are found by name in the ``rosdrill.controllers`` entry-point group, so a
package outside this project plugs in by declaring, in its own pyproject.toml::

    [project.entry-points."rosdrill.controllers"]
    my-law = "my_package.module:MyController"

The class is called with the keyword parameters of the run's ``[controller.params]``.
"""

from __future__ import annotations

import inspect
from importlib.metadata import entry_points
from typing import Any

from controllers.base import Controller, LoopContext
from rosdrill.errors import InputError

__all__ = ["Controller", "LoopContext", "available", "make_controller"]

ENTRY_POINT_GROUP = "rosdrill.controllers"


def _builtin() -> dict[str, Any]:
    from controllers.adaptive import AdaptiveSteps
    from controllers.dwell import DwellAmplitude
    from controllers.pid import PID

    return {"pid": PID, "adaptive-steps": AdaptiveSteps, "dwell-amplitude": DwellAmplitude}


def available() -> dict[str, Any]:
    """Controller classes by name: the built-in ones and every installed plug-in."""
    found = dict(_builtin())
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name not in found:
            found[ep.name] = ep
    return found


def make_controller(name: str, **params: Any) -> Controller:
    """Build the controller registered under ``name`` with keyword parameters."""
    registry = available()
    if name not in registry:
        raise InputError("controller.name", f"one of {', '.join(sorted(registry))}", name)
    cls = registry[name]
    if not inspect.isclass(cls):  # an entry point not yet loaded
        cls = cls.load()
    accepted = inspect.signature(cls).parameters
    takes_kwargs = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in accepted.values())
    if not takes_kwargs:
        for key in params:
            if key not in accepted:
                raise InputError(
                    f"controller.params.{key}",
                    f"one of {', '.join(accepted) or '(none)'} for controller {name!r}",
                )
    controller = cls(**params)
    if not isinstance(controller, Controller):
        raise InputError("controller.name", "a class with reset(context) and step(...) methods", name)
    return controller

"""The control laws shipped with rosdrill, plugged into its loop by entry points.

Each law implements the protocol of `rosdrill.sim.control` (``reset(context)``,
``step(time_s, measured_angle_rad, reference_rad, edges) -> command_V``) and is
registered in the ``rosdrill.controllers`` entry-point group by rosdrill's
pyproject.toml, exactly as a law from another package would be. The dependency is
one-way: these modules import rosdrill's protocol and data types; rosdrill never
imports this package.

- ``pid``: `controllers.pid.PID`
- ``adaptive-steps``: `controllers.adaptive.AdaptiveSteps`
- ``dwell-amplitude``: `controllers.dwell.DwellAmplitude`
- ``pd-feedforward``: `controllers.pdff.PDFeedForward` (PD plus the set-point's inverse model)
"""

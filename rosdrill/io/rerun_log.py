"""Live rerun recording of a run: entity paths mirror the block diagram.

Entities (values in degrees, the unit a person reads; the run file keeps radians)::

    plant/angle          true angle theta
    encoder/angle        reading theta_enc (drawn as the staircase it is, on top)
    reference/angle      set-point theta_d
    encoder/edges        one point per capture-timer edge, at its interpolated time and
                         at the angle where it happens, k delta - a (+- half the
                         hysteresis): the offset angle is visible as the gap between
                         the edge points and the reading's levels
    controller/command   amplifier command, volts
    cycles/stroke/*      per cycle: true A12, the dwell-time reconstruction (eq. 4), 2 A_d
    cycles/bias/*        per cycle: true A12-b, the reconstruction (ideal + E_b from the
                         dwells), the ideal bias (delta - 2a)/2 and ideal +- eps/2 (Fig. 6)
    run                  a text document: offset angle, resolution, controller and its
                         parameters, seed, versions (also sent as recording properties)

Timelines: ``time`` (simulated time, duration), ``step`` (control sample index; edges
on the sample they fall in) and ``cycle`` (the per-cycle entities, which also carry
``time`` at each cycle's middle). The blueprint opens on the last 4 cycles: the angle
and command views show a 4-cycle window that follows the time cursor (drag the cursor
in the time panel to move it through the run; widen it in the view's "visible time
range"), their x axes linked; lines are aggregated min/max so zoomed-out peaks stay
true; the per-cycle views (the whole run) and the run's context sit beside them.
Bulk data goes through ``send_columns`` in blocks, never ``rr.log`` per step.
Modes: ``save:PATH`` (headless .rrd), ``spawn`` (a local viewer; without a display it
says so and saves instead), ``serve`` / ``serve:PORT`` (gRPC server for a remote
viewer).
"""

from __future__ import annotations

import math
import os
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rosdrill.io.errors import InputError
from rosdrill.io.record import EdgeEvents

__all__ = [
    "ReplayRecording",
    "RerunSink",
    "ViewWindow",
    "has_display",
    "log_record",
    "parse_mode",
    "run_info",
    "viewer_command",
]

_DEG = 180.0 / math.pi


#: colours: a person tells the series apart at a glance
COLORS = {
    "plant/angle": [31, 119, 180],
    "encoder/angle": [214, 39, 40],
    "reference/angle": [44, 160, 44],
    "controller/command": [148, 103, 189],
    "encoder/edges": [255, 127, 14],
}


@dataclass(frozen=True)
class ViewWindow:
    """What the blueprint opens on: the last ``cycles`` cycles of a run (a window of that
    length that follows the time cursor, which starts at the end)."""

    duration_s: float
    frequency_hz: float
    cycles: int = 4


def run_info(config: Any, encoder: Any, seed: int | None) -> dict[str, Any]:
    """The context a recording carries: the encoder, the controller, the seed, versions."""
    from rosdrill.sim.loop import versions

    delta = encoder.resolution_rad
    a = float(encoder.offset_angle_rad)
    v = versions()
    return {
        "offset angle": f"{math.degrees(a):.6f} deg = {a / delta:.4f} Δ",
        "resolution Δ": f"{math.degrees(delta):.6g} deg ({encoder.counts_per_rev} counts/rev)",
        "ideal bias (Δ − 2a)/2": f"{math.degrees((delta - 2 * a) / 2):+.6f} deg",
        "reference": f"{config.amplitude_deg:g} deg at {config.frequency_hz:g} Hz",
        "controller": f"{config.controller} {dict(config.controller_params) or '(defaults)'}",
        "control rate": f"{config.control_rate_hz:g} Hz",
        "duration": f"{config.duration_s:g} s",
        "seed": seed,
        "model": str(config.model) if config.model else "assets/rosdrill/rosdrill.xml",
        "versions": f"rosdrill {v['rosdrill']}, mujoco {v['mujoco']}, numpy {v['numpy']}, "
        f"python {v['python']}",
    }


def viewer_command(path: str | Path) -> str:
    """The command that opens a recording: the rerun beside this Python, else on PATH."""
    viewer = Path(sys.executable).with_name("rerun")
    exe = str(viewer) if viewer.exists() else (shutil.which("rerun") or "rerun")
    return f"{exe} {path}"


def has_display() -> bool:
    """True where a local viewer window can open."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def parse_mode(text: str) -> tuple[str, str | None]:
    """'save:PATH' | 'spawn' | 'serve' | 'serve:PORT' -> (mode, argument)."""
    if text.startswith("save:") and len(text) > 5:
        return "save", text[5:]
    if text == "spawn":
        return "spawn", None
    if text == "serve":
        return "serve", None
    if text.startswith("serve:") and text[6:].isdigit() and 0 < int(text[6:]) < 65536:
        return "serve", text[6:]
    raise InputError("--rerun", "save:PATH, spawn, serve or serve:PORT (port 1-65535)", text)


class RerunSink:
    """Streams a run to rerun in blocks (a `rosdrill.sim.loop.BlockSink`).

    Parameters
    ----------
    mode : 'save:PATH', 'spawn', 'serve' or 'serve:PORT'.
    fallback_path : where 'spawn' saves when there is no display.
    resolution_rad, offset_angle_rad, hysteresis_rad : the encoder, to place each edge
        point at the angle it happens, k delta - a (+- half the hysteresis); without
        the offset angle the points sit on the reading's new level.
    window : the part of the run the blueprint opens on (the last 4 cycles).
    recording_name : application id shown in the viewer.
    """

    def __init__(
        self,
        mode: str,
        *,
        fallback_path: str | Path = "rosdrill.rrd",
        resolution_rad: float = 2 * math.pi / 4000,
        offset_angle_rad: float | None = None,
        hysteresis_rad: float = 0.0,
        window: ViewWindow | None = None,
        recording_name: str = "rosdrill",
        notify: Any = print,
    ) -> None:
        import rerun as rr

        self._rr = rr
        self.resolution_rad = resolution_rad
        self.resolution_deg = resolution_rad * _DEG
        self.offset_angle_rad = offset_angle_rad
        self.hysteresis_rad = hysteresis_rad
        self.window = window
        self._period_s: float | None = None
        kind, arg = parse_mode(mode)
        self.rec = rr.RecordingStream(recording_name)
        self.url: str | None = None
        self.path: Path | None = None
        self._tmp: Path | None = None
        if kind == "spawn" and not has_display():
            notify(
                f"rerun: no display found (DISPLAY/WAYLAND_DISPLAY unset); saving to {fallback_path} instead"
            )
            kind, arg = "save", str(fallback_path)
        if kind == "spawn" and shutil.which("rerun") is None:
            notify(f"rerun: no 'rerun' viewer executable on PATH; saving to {fallback_path} instead")
            kind, arg = "save", str(fallback_path)
        self.kind = kind
        if kind == "save":
            assert arg is not None
            self.path = Path(arg)
            parent = self.path.parent
            if self.path.is_dir():
                raise InputError("--rerun", "save:PATH with PATH a file, not a directory", str(self.path))
            if not parent.is_dir():
                raise InputError("--rerun", "save:PATH in an existing directory", str(self.path))
            if not os.access(parent, os.W_OK):
                raise InputError("--rerun", "save:PATH with a writable directory", str(self.path))
            # Written beside the target and renamed on close: no partial .rrd is left.
            self._tmp = parent / f".{self.path.name}.{os.getpid()}.partial"
        try:  # interrupted while starting (even inside save): leave no partial recording
            if kind == "save":
                assert self._tmp is not None
                self.rec.save(str(self._tmp))
            elif kind == "spawn":
                self.rec.spawn()
            else:
                port = int(arg) if arg else None
                self.url = self.rec.serve_grpc(grpc_port=port) if port else self.rec.serve_grpc()
                notify(f"rerun: serving at {self.url} (connect with: rerun --connect {self.url})")
            self._log_static()
        except BaseException:
            self.abort()
            raise

    def _log_static(self) -> None:
        rr = self._rr
        rec = self.rec
        names = {
            "plant/angle": "θ true (deg)",
            "encoder/angle": "θ_enc reading (deg)",
            "reference/angle": "θ_d reference (deg)",
            "controller/command": "command (V)",
        }
        for path, name in names.items():
            step = path == "encoder/angle"  # the reading holds until the next sample
            rec.log(
                path,
                rr.SeriesLines(
                    names=name,
                    colors=[COLORS[path]],
                    widths=[2.0 if step else 1.5],
                    aggregation_policy="MinMax",
                    interpolation_mode="StepAfter" if step else "Linear",
                ),
                static=True,
            )
        rec.log(
            "encoder/edges",
            rr.SeriesPoints(
                names="edge at kΔ − a (deg)",
                colors=[COLORS["encoder/edges"]],
                markers="circle",
                marker_sizes=3.0,
            ),
            static=True,
        )
        cycle_styles = {
            "cycles/stroke/true": ("A12 true (deg)", [31, 119, 180], "circle"),
            "cycles/stroke/reconstructed": ("A12 from dwell times, eq. (4) (deg)", [214, 39, 40], "cross"),
            "cycles/stroke/desired": ("2 A_d desired (deg)", [90, 90, 90], None),
            "cycles/bias/true": ("A12-b true (deg)", [31, 119, 180], "circle"),
            "cycles/bias/reconstructed": ("ideal + E_b from dwell times (deg)", [214, 39, 40], "cross"),
            "cycles/bias/ideal": ("ideal bias (Δ − 2a)/2 (deg)", [90, 90, 90], None),
            "cycles/bias/ideal_plus_half_epsilon": ("ideal + ε/2 (deg)", [170, 170, 170], None),
            "cycles/bias/ideal_minus_half_epsilon": ("ideal − ε/2 (deg)", [170, 170, 170], None),
        }
        for path, (name, color, marker) in cycle_styles.items():
            if marker is None:
                rec.log(path, rr.SeriesLines(names=name, colors=[color], widths=[1.0]), static=True)
            else:
                rec.log(
                    path,
                    rr.SeriesPoints(
                        names=name,
                        colors=[color],
                        markers=marker,
                        marker_sizes=3.0 if marker == "circle" else 5.0,
                    ),
                    static=True,
                )
        try:
            rec.send_blueprint(self._blueprint())
        except Exception:  # a blueprint is a convenience; the data stands without it
            pass

    def _blueprint(self) -> Any:
        import rerun.blueprint as rrb

        rr = self._rr
        # Linked x axes open on the run's whole span in rerun 0.41 (a linked axis ignores
        # its view_range: seen in the web viewer); a visible time range that follows the
        # time cursor opens both views on the last few cycles instead, still linked.
        axis = rrb.archetypes.TimeAxis(link=rrb.components.LinkAxis.LinkToGlobal)
        window = None
        if self.window is not None:
            span = self.window.cycles / self.window.frequency_hz
            window = rrb.VisibleTimeRange(
                "time",
                start=rr.TimeRangeBoundary.cursor_relative(seconds=-span),
                end=rr.TimeRangeBoundary.cursor_relative(),
            )
        angle = rrb.TimeSeriesView(
            origin="/",
            # the reading last: drawn on top of the others
            contents=["reference/angle", "plant/angle", "encoder/edges", "encoder/angle"],
            name="angle (deg): true θ, encoder θ_enc, reference θ_d, edges",
            axis_x=axis,
            time_ranges=window,
        )
        command = rrb.TimeSeriesView(
            origin="/controller", name="command (V)", axis_x=axis, time_ranges=window
        )
        stroke = rrb.TimeSeriesView(
            origin="/cycles/stroke",
            contents=["cycles/stroke/desired", "cycles/stroke/true", "cycles/stroke/reconstructed"],
            name="per cycle: stroke A12 (deg)",
        )
        bias = rrb.TimeSeriesView(
            origin="/cycles/bias",
            contents=[
                "cycles/bias/ideal",
                "cycles/bias/ideal_plus_half_epsilon",
                "cycles/bias/ideal_minus_half_epsilon",
                "cycles/bias/true",
                "cycles/bias/reconstructed",  # on top: it lies on the true bias to about 1e-4 deg
            ],
            name="per cycle: bias A12-b against (Δ − 2a)/2 ± ε/2 (deg)",
        )
        info = rrb.TextDocumentView(origin="/run", name="run")
        return rrb.Blueprint(
            rrb.Horizontal(
                rrb.Vertical(angle, command, row_shares=[3, 1]),
                rrb.Vertical(stroke, bias, info, row_shares=[2, 2, 1]),
                column_shares=[3, 2],
            ),
            rrb.TimePanel(timeline="time"),
            collapse_panels=True,
        )

    def edge_angles_deg(self, edges: EdgeEvents) -> np.ndarray:
        """Where each edge happens: k delta - a (+- half the hysteresis), in degrees.

        An upward edge to count c is the crossing of c delta - a (+ h/2); a downward
        one to c is the crossing of (c + 1) delta - a (- h/2). Without the offset angle,
        the new reading level.
        """
        level = edges.counts_after.astype(np.float64)
        if self.offset_angle_rad is None:
            return level * self.resolution_deg
        down = edges.direction < 0
        angle = (level + down) * self.resolution_rad - self.offset_angle_rad
        angle = angle + np.where(down, -0.5, 0.5) * self.hysteresis_rad
        return angle * _DEG

    def log_block(self, start: int, channels: dict[str, np.ndarray], edges: EdgeEvents) -> None:
        rr = self._rr
        t = channels["time_s"]
        if self._period_s is None and len(t) > 1:
            self._period_s = float(t[1] - t[0])
        steps = np.arange(start, start + len(t))
        idx = [rr.TimeColumn("step", sequence=steps), rr.TimeColumn("time", duration=t)]
        series = {
            "plant/angle": channels["angle_true_rad"] * _DEG,
            "encoder/angle": channels["reading_rad"] * _DEG,
            "reference/angle": channels["reference_rad"] * _DEG,
            "controller/command": channels["command_V"],
        }
        for path, values in series.items():
            rr.send_columns(path, indexes=idx, columns=rr.Scalars.columns(scalars=values), recording=self.rec)
        if len(edges):
            period = self._period_s or 1.0
            edge_steps = np.floor(edges.time_s / period + 1e-9).astype(np.int64)
            edge_idx = [
                rr.TimeColumn("time", duration=edges.time_s),
                rr.TimeColumn("step", sequence=edge_steps),
            ]
            rr.send_columns(
                "encoder/edges",
                indexes=edge_idx,
                columns=rr.Scalars.columns(scalars=self.edge_angles_deg(edges)),
                recording=self.rec,
            )

    def log_cycles(self, cycles: Any, desired_a12_rad: float | None = None) -> None:
        """Per-cycle values (`rosdrill.analysis.descriptors` cycles) on the ``cycle`` timeline.

        Each is also placed at its cycle's middle on ``time``, so the per-cycle views
        show beside the angle on the default timeline.
        """
        rr = self._rr
        if not cycles:
            return
        index = np.array([c.index for c in cycles])
        mid = np.array([(c.t_start_s + c.t_end_s) / 2 for c in cycles])

        def col(key: str) -> np.ndarray:
            return np.array([np.nan if c.values.get(key) is None else c.values[key] for c in cycles], float)

        series: dict[str, np.ndarray] = {
            "cycles/stroke/true": col("a12_true_rad"),
            "cycles/stroke/reconstructed": col("a12_reconstructed_rad"),
            "cycles/bias/true": col("bias_true_rad"),
        }
        if desired_a12_rad is not None:
            series["cycles/stroke/desired"] = np.full(len(cycles), desired_a12_rad)
        ideal = col("ideal_bias_rad")
        if np.isfinite(ideal).any():
            half_eps = col("epsilon_rad") / 2
            series["cycles/bias/ideal"] = ideal
            series["cycles/bias/ideal_plus_half_epsilon"] = ideal + half_eps
            series["cycles/bias/ideal_minus_half_epsilon"] = ideal - half_eps
            series["cycles/bias/reconstructed"] = ideal + col("bias_error_rad")
        for path, values in series.items():
            keep = np.isfinite(values)
            if not keep.any():
                continue
            rr.send_columns(
                path,
                indexes=[
                    rr.TimeColumn("cycle", sequence=index[keep]),
                    rr.TimeColumn("time", duration=mid[keep]),
                ],
                columns=rr.Scalars.columns(scalars=values[keep] * _DEG),
                recording=self.rec,
            )

    def log_run_info(self, info: dict[str, Any]) -> None:
        """The run's context, as a text document (``run``) and as recording properties."""
        rr = self._rr
        lines = ["# rosdrill run", ""]
        for key, value in info.items():
            lines.append(f"- **{key}**: {value}")
        self.rec.log("run", rr.TextDocument("\n".join(lines), media_type=rr.MediaType.MARKDOWN), static=True)
        try:
            flat = {k.replace(" ", "_"): str(v) for k, v in info.items()}
            rr.send_property("rosdrill", rr.AnyValues(**flat), recording=self.rec)
        except Exception:  # properties are a convenience; the text document holds the same
            pass

    def close(self) -> None:
        self.rec.flush()
        if self.kind == "save":
            self.rec.disconnect()
            assert self._tmp is not None and self.path is not None
            os.replace(self._tmp, self.path)

    def abort(self) -> None:
        """Drop a partial recording (the run failed)."""
        try:
            self.rec.disconnect()
        finally:
            if self._tmp is not None:
                self._tmp.unlink(missing_ok=True)


def log_record(sink: RerunSink, record: Any, block_samples: int = 2000) -> None:
    """Send a finished one-drill run to a sink in blocks, as the loop does while it runs."""
    delta = 2 * math.pi / record.counts_per_rev
    n = len(record.time_s)
    zeros = np.zeros(n)
    angle = record.angle_true_rad if record.angle_true_rad is not None else record.angle_ref_rad
    reference = record.reference_rad if record.reference_rad is not None else zeros
    edges = record.edges
    for start in range(0, n, block_samples):
        sl = slice(start, min(n, start + block_samples))
        t = record.time_s[sl]
        block_edges = EdgeEvents()
        if edges is not None and len(edges):
            hi = t[-1] + record.sample_period_s if sl.stop == n else record.time_s[sl.stop]
            keep = (edges.time_s >= t[0]) & (edges.time_s < hi) if start else edges.time_s < hi
            block_edges = EdgeEvents(edges.time_s[keep], edges.counts_after[keep], edges.direction[keep])
        sink.log_block(
            start,
            {
                "time_s": t,
                "angle_true_rad": (angle if angle is not None else zeros)[sl],
                "encoder_counts": record.encoder_counts[sl],
                "reading_rad": delta * record.encoder_counts[sl],
                "reference_rad": reference[sl],
                "command_V": record.command_V[sl],
            },
            block_edges,
        )


class ReplayRecording(RerunSink):
    """A replay's recording: measured and simulated side by side (position, counts,
    command), on one time axis. Positions in degrees for a hinge, mm for a slide."""

    SERIES = {
        "position/measured": ("measured position", [31, 119, 180]),
        "position/simulated": ("simulated position", [214, 39, 40]),
        "counts/measured": ("measured counts", [31, 119, 180]),
        "counts/simulated": ("simulated counts", [214, 39, 40]),
        "command/measured": ("measured command (V)", [31, 119, 180]),
        "command/simulated": ("simulated command (V)", [214, 39, 40]),
        "position/error": ("simulated - measured", [120, 120, 120]),
    }

    def _log_static(self) -> None:
        rr = self._rr
        for path, (name, color) in self.SERIES.items():
            self.rec.log(path, rr.SeriesLines(names=name, colors=[color], widths=[1.5]), static=True)

    def log_replay(self, result: Any, joint: str, block_samples: int = 20000) -> None:
        rr = self._rr
        scale, unit = (_DEG, "deg") if joint == "hinge" else (1e3, "mm")
        self.rec.log(
            "run",
            rr.TextDocument(f"replay ({result.mode}), model {result.model_source}; position in {unit}"),
            static=True,
        )
        series: dict[str, Any] = {
            "position/simulated": result.simulated_position * scale,
            "command/measured": result.command_V,
            "command/simulated": result.simulated_command_V,
        }
        if result.position is not None:
            series["position/measured"] = result.position * scale
            series["position/error"] = (result.simulated_position - result.position) * scale
        if result.counts is not None:
            series["counts/measured"] = result.counts.astype(np.float64)
        if result.simulated_counts is not None:
            series["counts/simulated"] = result.simulated_counts.astype(np.float64)
        n = len(result.time_s)
        for start in range(0, n, block_samples):
            sl = slice(start, min(n, start + block_samples))
            idx = [rr.TimeColumn("time", duration=result.time_s[sl])]
            for path, values in series.items():
                rr.send_columns(
                    path, indexes=idx, columns=rr.Scalars.columns(scalars=values[sl]), recording=self.rec
                )

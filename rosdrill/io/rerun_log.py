"""Live rerun recording of a run: entity paths mirror the block diagram.

Entities (values in degrees, the unit a person reads; the run file keeps radians)::

    plant/angle          true angle theta
    encoder/angle        reading theta_enc
    reference/angle      set-point theta_d
    encoder/edges        one point per capture-timer edge, at its interpolated time
    controller/command   amplifier command, volts

Timelines: ``step`` (control sample index) and ``time`` (simulated time, duration).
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
from pathlib import Path
from typing import Any

import numpy as np

from rosdrill.io.errors import InputError
from rosdrill.io.record import EdgeEvents

__all__ = ["RerunSink", "has_display", "log_record", "parse_mode"]

_DEG = 180.0 / math.pi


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
    resolution_rad : encoder resolution, to place the edge points at their angles.
    recording_name : application id shown in the viewer.
    """

    def __init__(
        self,
        mode: str,
        *,
        fallback_path: str | Path = "rosdrill.rrd",
        resolution_rad: float = 2 * math.pi / 4000,
        recording_name: str = "rosdrill",
        notify: Any = print,
    ) -> None:
        import rerun as rr

        self._rr = rr
        self.resolution_deg = resolution_rad * _DEG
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
        styles = {
            "plant/angle": ("θ true (deg)", [31, 119, 180]),
            "encoder/angle": ("θ_enc reading (deg)", [214, 39, 40]),
            "reference/angle": ("θ_d reference (deg)", [44, 160, 44]),
            "controller/command": ("command (V)", [148, 103, 189]),
        }
        for path, (name, color) in styles.items():
            rec.log(path, rr.SeriesLines(names=name, colors=[color]), static=True)
        rec.log(
            "encoder/edges",
            rr.SeriesPoints(names="edge (deg)", markers="circle", marker_sizes=2.0),
            static=True,
        )
        try:
            import rerun.blueprint as rrb

            blueprint = rrb.Blueprint(
                rrb.Vertical(
                    rrb.TimeSeriesView(
                        origin="/",
                        contents=["plant/angle", "encoder/angle", "reference/angle", "encoder/edges"],
                        name="angle: true, encoder, reference",
                    ),
                    rrb.TimeSeriesView(origin="/controller", name="command"),
                )
            )
            rec.send_blueprint(blueprint)
        except Exception:  # a blueprint is a convenience; the data stands without it
            pass

    def log_block(self, start: int, channels: dict[str, np.ndarray], edges: EdgeEvents) -> None:
        rr = self._rr
        t = channels["time_s"]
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
            edge_idx = [rr.TimeColumn("time", duration=edges.time_s)]
            rr.send_columns(
                "encoder/edges",
                indexes=edge_idx,
                columns=rr.Scalars.columns(
                    scalars=edges.counts_after.astype(np.float64) * self.resolution_deg
                ),
                recording=self.rec,
            )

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

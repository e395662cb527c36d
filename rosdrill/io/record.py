"""One record for a run, and the run file it saves to and loads from.

Axis convention: time is axis 0 of every channel, one row per sample, uniform sampling.

The run file (format ``rosdrill-run/1``) is the one format for simulated and measured
runs:

``NAME.csv``
    Header row, then one row per sample. Columns ``time_s``, ``command_V``,
    ``encoder_counts``; where known ``angle_ref_rad`` (a high-resolution bench
    sensor), ``reference_rad`` (set-point), ``angle_true_rad`` (simulation only).
    ``command_V`` is held from its row to the next; the others are values at the
    row's time.
``NAME.json``
    ``{"format": "rosdrill-run/1", "counts_per_rev": int,
    "torque_per_volt_Nm_per_V": float, "description": str}``; a simulated run adds
    ``"offset_angle_rad"`` and ``"model"`` (parameter -> value, SI). Optional:
    ``"metadata"`` (seed, versions, controller, ...), ``"edges_file"``.
``NAME.edges.csv`` (optional)
    Capture-timer edge events: ``time_s, counts_after, direction``.
"""

from __future__ import annotations

import io
import json
import math
import os
import secrets
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rosdrill.io import termination
from rosdrill.io.errors import InputError

__all__ = [
    "FORMAT",
    "NO_EDGES",
    "EdgeEvents",
    "RunRecord",
    "load_run",
    "quantise_edges",
    "write_files_atomically",
]

FORMAT = "rosdrill-run/1"
REQUIRED_COLUMNS = ("time_s", "command_V", "encoder_counts")
OPTIONAL_COLUMNS = ("angle_ref_rad", "reference_rad", "angle_true_rad")
REQUIRED_SIDECAR = {
    "format": str,
    "counts_per_rev": int,
    "torque_per_volt_Nm_per_V": float,
    "description": str,
}


@dataclass
class EdgeEvents:
    """Count changes with their times, as a capture timer records them.

    Attributes
    ----------
    time_s : (M,) float array
        Time of each edge, interpolated inside the physics step.
    counts_after : (M,) int array
        Count just after the edge.
    direction : (M,) int array
        +1 for an upward edge (count rose), -1 for a downward one.
    drill : (M,) int array or None
        Which drill each edge belongs to, for the events of N drills (None: one drill).
    """

    time_s: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    counts_after: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    direction: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    drill: NDArray[np.int64] | None = None

    def __len__(self) -> int:
        return int(self.time_s.shape[0])

    @classmethod
    def concatenate(cls, parts: list[EdgeEvents]) -> EdgeEvents:
        if not parts:
            return cls()
        with_drill = [p for p in parts if p.drill is not None]
        drill = None
        if with_drill:
            drill = np.concatenate(
                [p.drill if p.drill is not None else np.zeros(len(p), dtype=np.int64) for p in parts]
            ).astype(np.int64)
        return cls(
            np.concatenate([p.time_s for p in parts]),
            np.concatenate([p.counts_after for p in parts]).astype(np.int64),
            np.concatenate([p.direction for p in parts]).astype(np.int64),
            drill,
        )

    def of(self, i: int) -> EdgeEvents:
        """Drill i's events (all of them where the events have no drill index)."""
        if self.drill is None:
            return EdgeEvents(self.time_s, self.counts_after, self.direction)
        sel = self.drill == i
        return EdgeEvents(self.time_s[sel], self.counts_after[sel], self.direction[sel])


#: The empty event list (shared: events are never modified in place).
NO_EDGES = EdgeEvents()


@dataclass
class RunRecord:
    """A run: channels on a uniform time grid (axis 0 is time) plus metadata.

    One record holds one drill or N: the per-drill channels are then (T, N) arrays
    (time on axis 0, drill on axis 1), the per-drill scalars (offset angle, torque per
    volt, model parameters) (N,) arrays, and the edges carry a drill index. `drill`
    takes one drill's record out; only one-drill records are saved as run files.

    Attributes
    ----------
    time_s : (T,) float array.
    command_V : (T,) or (T, N) float array.
    encoder_counts : (T,) or (T, N) int array, counts latched at each sample.
    angle_true_rad, angle_ref_rad : (T,) or (T, N) float arrays, or None.
    reference_rad : (T,) float array or None (the set-point, shared by the drills).
    edges : capture-timer edge events, or None where not recorded.
    counts_per_rev, torque_per_volt_Nm_per_V, description : sidecar fields.
    offset_angle_rad : the encoder offset a (simulation), or None.
    model : plant parameters (SI), or None.
    metadata : seed, versions, controller, loop settings, ...
    """

    time_s: NDArray[np.float64]
    command_V: NDArray[np.float64]
    encoder_counts: NDArray[np.int64]
    counts_per_rev: int
    torque_per_volt_Nm_per_V: Any
    description: str = ""
    angle_true_rad: NDArray[np.float64] | None = None
    reference_rad: NDArray[np.float64] | None = None
    angle_ref_rad: NDArray[np.float64] | None = None
    edges: EdgeEvents | None = None
    offset_angle_rad: Any = None
    model: dict[str, Any] | None = None
    metadata: dict[str, Any] = field(default_factory=dict)

    @property
    def n_drills(self) -> int | None:
        """None for a one-drill record, else N."""
        return None if self.command_V.ndim == 1 else int(self.command_V.shape[1])

    def drill(self, i: int) -> RunRecord:
        """Drill i of an N-drill record, as a one-drill record (copies)."""
        if self.n_drills is None:
            raise ValueError("drill(i) takes one drill out of an N-drill record")

        def col(x: Any) -> Any:
            return None if x is None else np.array(x[:, i])

        def per(x: Any) -> Any:
            return float(x[i]) if isinstance(x, np.ndarray) and x.ndim == 1 else x

        return RunRecord(
            time_s=self.time_s,
            command_V=np.array(self.command_V[:, i]),
            encoder_counts=np.array(self.encoder_counts[:, i]),
            counts_per_rev=self.counts_per_rev,
            torque_per_volt_Nm_per_V=per(self.torque_per_volt_Nm_per_V),
            description=self.description,
            angle_true_rad=col(self.angle_true_rad),
            reference_rad=self.reference_rad,
            angle_ref_rad=col(self.angle_ref_rad),
            edges=None if self.edges is None else self.edges.of(i),
            offset_angle_rad=per(self.offset_angle_rad),
            model=None if self.model is None else {k: per(v) for k, v in self.model.items()},
            metadata=dict(self.metadata),
        )

    def drills(self) -> list[RunRecord]:
        """Every drill's one-drill record ([self] for a one-drill record)."""
        return [self] if self.n_drills is None else [self.drill(i) for i in range(self.n_drills)]

    @property
    def resolution_rad(self) -> float:
        return 2.0 * math.pi / self.counts_per_rev

    @property
    def reading_rad(self) -> NDArray[np.float64]:
        """Encoder reading delta * counts."""
        return self.resolution_rad * self.encoder_counts.astype(np.float64)

    @property
    def sample_period_s(self) -> float:
        return float((self.time_s[-1] - self.time_s[0]) / (len(self.time_s) - 1))

    def channels(self) -> dict[str, NDArray[Any]]:
        out: dict[str, NDArray[Any]] = {
            "time_s": self.time_s,
            "command_V": self.command_V,
            "encoder_counts": self.encoder_counts,
        }
        for name in OPTIONAL_COLUMNS:
            value = getattr(self, name)
            if value is not None:
                out[name] = value
        return out

    def sidecar(self, edges_file: str | None = None) -> dict[str, Any]:
        side: dict[str, Any] = {
            "format": FORMAT,
            "counts_per_rev": int(self.counts_per_rev),
            "torque_per_volt_Nm_per_V": float(self.torque_per_volt_Nm_per_V),
            "description": self.description,
        }
        if self.offset_angle_rad is not None:
            side["offset_angle_rad"] = float(self.offset_angle_rad)
        if self.model is not None:
            side["model"] = self.model
        if self.metadata:
            side["metadata"] = self.metadata
        if edges_file is not None:
            side["edges_file"] = edges_file
        return side

    def save(self, stem: str | Path, extra: dict[Path, tuple[str, str]] | None = None) -> list[Path]:
        """Write NAME.csv, NAME.json (and NAME.edges.csv) atomically; return the paths.

        ``extra``: more files written in the same all-or-nothing step, path -> (text,
        the field a failure to write it is reported under).
        """
        if self.n_drills is not None:
            raise ValueError("an N-drill record is saved one drill at a time: record.drill(i).save(...)")
        stem = Path(stem)
        if stem.suffix in (".csv", ".json"):
            stem = stem.with_suffix("")
        csv_path = stem.with_name(stem.name + ".csv")
        json_path = stem.with_name(stem.name + ".json")
        files: dict[Path, str] = {csv_path: _csv_text(self.channels())}
        edges_name = None
        if self.edges is not None:
            edges_path = stem.with_name(stem.name + ".edges.csv")
            edges_name = edges_path.name
            files[edges_path] = _csv_text(
                {
                    "time_s": self.edges.time_s,
                    "counts_after": self.edges.counts_after,
                    "direction": self.edges.direction,
                }
            )
        files[json_path] = json.dumps(self.sidecar(edges_name), indent=2, sort_keys=False) + "\n"
        fields = {}
        for path, (text, name) in (extra or {}).items():
            files[path] = text
            fields[path] = name
        write_files_atomically(files, fields=fields)
        return list(files)


def _csv_text(columns: dict[str, NDArray[Any]]) -> str:
    names = list(columns)
    arrays = [np.asarray(columns[n]) for n in names]
    fmts = ["%d" if np.issubdtype(a.dtype, np.integer) else "%.17g" for a in arrays]
    buf = io.StringIO()
    buf.write(",".join(names) + "\n")
    if arrays and len(arrays[0]):
        table = np.empty((len(arrays[0]), len(arrays)), dtype=object)
        for j, a in enumerate(arrays):
            table[:, j] = a
        np.savetxt(buf, table, fmt=fmts, delimiter=",")
    return buf.getvalue()


def temporary_sibling(path: Path) -> tuple[int, Path]:
    """Create a new hidden file beside ``path`` (mode 0666 less the umask); (fd, its path)."""
    while True:
        tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
        try:
            return os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666), tmp
        except FileExistsError:  # pragma: no cover - a 32-bit collision
            continue


def write_files_atomically(
    files: Mapping[Path, str | bytes], field: str = "--out", fields: dict[Path, str] | None = None
) -> None:
    """Write every file to a temporary sibling first, then rename them all.

    Nothing is replaced unless every file was written in full; an existing file is
    only ever replaced whole. A failure is reported under ``fields[path]`` for the path
    that failed, else ``field``.
    """
    temps: list[tuple[Path, Path]] = []
    current = next(iter(files)) if files else Path(".")
    try:
        for path, text in files.items():
            current = path
            path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp_name = temporary_sibling(path)
            temps.append((tmp_name, path))
            if isinstance(text, bytes):
                with os.fdopen(fd, "wb") as fb:
                    fb.write(text)
            else:
                with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as fh:
                    fh.write(text)
        termination.check()  # stopped while writing: nothing is committed
        for tmp, target_path in temps:
            current = target_path
            os.replace(tmp, target_path)
    except BaseException as exc:
        for tmp, _ in temps:
            tmp.unlink(missing_ok=True)
        if not isinstance(exc, OSError):
            raise
        name = (fields or {}).get(current, field)
        raise InputError(name, f"a path in a writable directory ({exc.strerror})", str(current)) from None


def _read_csv(path: Path) -> tuple[list[str], NDArray[np.float64]]:
    try:
        with path.open(encoding="utf-8") as fh:
            header = fh.readline().strip()
            names = [h.strip() for h in header.split(",")]
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # "input contained no data": 0 rows
                try:
                    data = np.loadtxt(fh, delimiter=",", ndmin=2, dtype=np.float64)
                except ValueError as exc:
                    raise InputError(f"{path.name}", f"numeric CSV rows ({exc})") from None
    except UnicodeDecodeError:
        raise InputError(f"{path.name}", "a UTF-8 text file") from None
    except OSError as exc:
        raise InputError("run", f"a readable run file ({exc.strerror})", str(path)) from None
    if data.size and data.shape[1] != len(names):
        raise InputError(f"{path.name}", f"{len(names)} values per row as in the header")
    return names, data


def _run_paths(path: str | Path) -> tuple[Path, Path]:
    path = Path(path)
    if not path.name or path.is_dir():
        raise InputError("run", "an existing NAME.csv run file", str(path))
    if path.suffix == ".json":
        path = path.with_suffix(".csv")
    elif path.suffix != ".csv":
        path = path.with_name(path.name + ".csv")
    json_path = path.with_suffix(".json")
    if not path.is_file():
        raise InputError("run", "an existing NAME.csv run file", str(path))
    if not json_path.is_file():
        raise InputError("run", f"a sidecar {json_path.name} beside the CSV", str(json_path))
    return path, json_path


def _read_sidecar(json_path: Path) -> dict[str, Any]:
    try:
        side = json.loads(json_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(json_path.name, f"valid UTF-8 JSON ({exc})") from None
    if not isinstance(side, dict):
        raise InputError(json_path.name, "a JSON object")
    for key, kind in REQUIRED_SIDECAR.items():
        if key not in side:
            raise InputError(f"{json_path.name}: {key}", f"present ({kind.__name__})")
        ok = isinstance(side[key], kind) or (kind is float and isinstance(side[key], int))
        if not ok or isinstance(side[key], bool):
            article = "an" if kind.__name__[0] in "aeiou" else "a"
            raise InputError(f"{json_path.name}: {key}", f"{article} {kind.__name__}", side[key])
    if side["format"] != FORMAT:
        raise InputError(f"{json_path.name}: format", repr(FORMAT), side["format"])
    if side["counts_per_rev"] <= 0:
        raise InputError(f"{json_path.name}: counts_per_rev", "a positive integer", side["counts_per_rev"])
    kt = side["torque_per_volt_Nm_per_V"]
    if not (math.isfinite(kt) and kt > 0):
        raise InputError(f"{json_path.name}: torque_per_volt_Nm_per_V", "a finite number > 0", kt)
    offset = side.get("offset_angle_rad")
    delta = 2 * math.pi / side["counts_per_rev"]
    if offset is not None:
        if isinstance(offset, bool) or not isinstance(offset, (int, float)) or not 0 < offset < delta:
            raise InputError(f"{json_path.name}: offset_angle_rad", f"a number in (0, {delta:.6g})", offset)
    return side


def _read_channels(path: Path, check_steps: bool) -> dict[str, NDArray[np.float64]]:
    names, data = _read_csv(path)
    for col in REQUIRED_COLUMNS:
        if col not in names:
            raise InputError(f"{path.name}: column {col}", "present in the header")
    unknown = [n for n in names if n not in REQUIRED_COLUMNS + OPTIONAL_COLUMNS]
    if unknown:
        allowed = ", ".join(REQUIRED_COLUMNS + OPTIONAL_COLUMNS)
        raise InputError(f"{path.name}: column {unknown[0]}", f"one of {allowed}")
    if data.shape[0] < 2:
        raise InputError(f"{path.name}", "at least 2 samples", data.shape[0])
    cols = {n: data[:, i] for i, n in enumerate(names)}
    for n, v in cols.items():
        bad = ~np.isfinite(v)
        if bad.any():
            raise InputError(
                f"{path.name}: column {n}",
                "finite numbers (no NaN)",
                f"NaN/inf at row {int(np.argmax(bad)) + 1}",
            )
    t = cols["time_s"]
    dt = np.diff(t)
    period = (t[-1] - t[0]) / (len(t) - 1)
    if not period > 0 or np.max(np.abs(dt - period)) > 1e-6 * period + 1e-12:
        raise InputError(f"{path.name}: column time_s", "uniformly sampled and increasing")
    counts = cols["encoder_counts"]
    if np.any(counts != np.round(counts)):
        raise InputError(f"{path.name}: column encoder_counts", "integers")
    if check_steps and len(counts) > 1:
        jumps = np.abs(np.diff(counts))
        if np.any(jumps > 1):
            row = int(np.argmax(jumps > 1)) + 2
            raise InputError(
                f"{path.name}: column encoder_counts",
                "changing by at most one count between samples",
                f"a jump of {int(jumps.max())} at row {row}",
            )
    return cols


def _read_edges(path: Path, side: dict[str, Any]) -> EdgeEvents | None:
    if "edges_file" not in side:
        return None
    if not isinstance(side["edges_file"], str) or "/" in side["edges_file"]:
        raise InputError(
            f"{path.with_suffix('.json').name}: edges_file", "a file name beside the run", side["edges_file"]
        )
    e_names, e_data = _read_csv(path.with_name(side["edges_file"]))
    if e_names != ["time_s", "counts_after", "direction"]:
        raise InputError(side["edges_file"], "columns time_s,counts_after,direction")
    if not e_data.size:
        return EdgeEvents()
    _check_edge_rows(side["edges_file"], e_data)
    return EdgeEvents(e_data[:, 0].copy(), e_data[:, 1].astype(np.int64), e_data[:, 2].astype(np.int64))


def _check_edge_rows(name: str, data: NDArray[np.float64]) -> None:
    """Each edge row on its own and chained to the one before (row numbers count the header)."""
    t, after, direction = data[:, 0], data[:, 1], data[:, 2]
    checks = [
        ("time_s", ~np.isfinite(t), "finite"),
        ("direction", ~np.isin(direction, (-1.0, 1.0)), "+1 or -1"),
        ("counts_after", after != np.round(after), "an integer"),
    ]
    for column, bad, allowed in checks:
        if bad.any():
            row = int(np.argmax(bad))
            raise InputError(f"{name}: {column} (row {row + 2})", allowed, data[row].tolist())
    back = np.flatnonzero(np.diff(t) < 0)
    if back.size:
        raise InputError(f"{name}: time_s (row {int(back[0]) + 3})", "non-decreasing", float(t[back[0] + 1]))
    chain = np.flatnonzero(np.diff(after) != direction[1:])
    if chain.size:
        k = int(chain[0]) + 1
        raise InputError(
            f"{name}: row {k + 2}",
            "counts_after = the previous row's counts_after + direction",
            f"{after[k - 1]:g} then {after[k]:g} with direction {direction[k]:+g}",
        )


def check_edges_against_counts(record: RunRecord, name: str) -> None:
    """The edges must reproduce the sampled counts: each sample reads the last edge's count.

    A sample at or after an edge reads its ``counts_after``; a sample before the first
    edge reads ``counts_after - direction`` of that edge.
    """
    e = record.edges
    if e is None or not len(e) or record.n_drills is not None:
        return
    idx = np.searchsorted(e.time_s, record.time_s, side="right") - 1
    expected = np.where(idx >= 0, e.counts_after[np.maximum(idx, 0)], e.counts_after[0] - e.direction[0])
    bad = np.flatnonzero(expected != record.encoder_counts)
    if bad.size:
        j = int(bad[0])
        raise InputError(
            name,
            "edges that reproduce encoder_counts (each sample reads the count after the last edge)",
            f"{bad.size} samples disagree, the first at time_s {record.time_s[j]:.9g} "
            f"(counts {int(record.encoder_counts[j])}, edges give {int(expected[j])})",
        )


def quantise_edges(record: RunRecord, resolution_s: float | None) -> None:
    """Edge times as a capture timer of ``resolution_s`` latches them: at the first tick
    at or after the edge (an edge never moves before the sample that reads it). A tick
    that reaches the next sample lands on that sample's time exactly; after the last
    sample, on the time the next would have (the run's end), which no sample reads.
    Until 2026-12-22 such an edge landed on the last sample, which then disagreed with
    it, and calibrate refused the run (`stribeck_friction-1` of `encoder_heldout26`)."""
    if resolution_s is None or record.edges is None or not len(record.edges):
        return
    t = record.edges.time_s
    grid = record.time_s
    period = float(grid[1] - grid[0])
    k = np.clip(np.searchsorted(grid, t, side="left") - 1, 0, len(grid) - 1)
    after = grid[k] + np.ceil((t - grid[k]) / resolution_s - 1e-9) * resolution_s
    nxt = np.where(k + 1 < len(grid), grid[np.minimum(k + 1, len(grid) - 1)], grid[k] + period)
    record.edges.time_s = np.where(after >= grid[k] + period - 1e-12, nxt, after)
    record.metadata["edge_resolution_s"] = resolution_s


def load_run(path: str | Path, *, check_steps: bool = True) -> RunRecord:
    """Load a run file (NAME.csv with NAME.json beside it) and validate it.

    Raises `InputError` naming the problem for a missing column or sidecar field,
    non-uniform time, NaN, or counts that jump by more than one step between samples
    (``check_steps``). Whether the counts follow the encoder law the sidecar declares is
    the encoder's to say (`rosdrill.sim.encoder.check_record`).
    """
    csv_path, json_path = _run_paths(path)
    side = _read_sidecar(json_path)
    cols = _read_channels(csv_path, check_steps)
    record = RunRecord(
        time_s=cols["time_s"].copy(),
        command_V=cols["command_V"].copy(),
        encoder_counts=cols["encoder_counts"].astype(np.int64),
        counts_per_rev=int(side["counts_per_rev"]),
        torque_per_volt_Nm_per_V=float(side["torque_per_volt_Nm_per_V"]),
        description=str(side["description"]),
        angle_true_rad=cols.get("angle_true_rad"),
        reference_rad=cols.get("reference_rad"),
        angle_ref_rad=cols.get("angle_ref_rad"),
        edges=_read_edges(csv_path, side),
        offset_angle_rad=side.get("offset_angle_rad"),
        model=side.get("model"),
        metadata=side.get("metadata", {}),
    )
    check_edges_against_counts(record, side.get("edges_file", ""))
    return record

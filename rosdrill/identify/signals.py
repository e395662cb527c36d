"""The IDIM signal chain of a run: the data set, derivatives, the filtered columns.

Step 1 to 3 of the method (`rosdrill.identify.calibration`): the measured position
low-passed forwards and backwards, its derivatives, the held command aligned to the
sample instants, and every column passed through the same decimation filter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from rosdrill.identify.effects import Effect, Signals
from rosdrill.io.errors import InputError
from rosdrill.sim.encoder import check_record

F64 = NDArray[np.float64]

__all__ = ["Dataset", "Processed", "load_dataset"]


@dataclass
class Dataset:
    name: str
    time_s: F64
    command_V: F64
    position: F64
    torque_per_volt: float
    joint: str
    zoh: bool
    counts: NDArray[np.int64] | None = None
    counts_per_rev: int | None = None
    reference: F64 | None = None  # the set-point, where recorded (its lines are excitation)
    #: "central" (the published EMPS recipe) or "five-point": central differences applied
    #: twice scale q'' by (sin x / x)^2, x = omega dt: 0.8 % low at 500 Hz for a 20 kHz run,
    #: a frequency-dependent apparent inertia; the 5-point stencil is good to x^4 / 30.
    differentiator: str = "five-point"
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def dt(self) -> float:
        return float((self.time_s[-1] - self.time_s[0]) / (len(self.time_s) - 1))


def load_dataset(path: str | Path) -> Dataset:
    """A rosdrill run file (with angle_ref_rad) or an EMPS .mat file."""
    path = Path(path)
    if path.suffix.lower() == ".mat":
        from scipy.io import loadmat

        if not path.is_file():
            raise InputError("RUN", "an existing file", str(path))
        try:
            d = loadmat(str(path))
        except Exception as exc:  # scipy raises several types on a bad file
            raise InputError("RUN", f"a readable MATLAB file ({exc})", str(path)) from None
        signals = {key: _mat_signal(path, d, key) for key in ("t", "qm", "vir", "gtau")}
        t = signals["t"]
        for key in ("qm", "vir"):
            if len(signals[key]) != len(t):
                raise InputError(f"{path.name}: {key}", f"as long as t ({len(t)} samples)", len(signals[key]))
        gtau = signals["gtau"]
        if len(gtau) != 1 or not gtau[0] > 0:
            raise InputError(f"{path.name}: gtau", "one drive gain > 0 (N/V)", gtau.tolist()[:3])
        qg = _mat_signal(path, d, "qg") if "qg" in d else None
        ds = Dataset(
            path.name,
            t,
            signals["vir"],
            signals["qm"],
            float(gtau[0]),
            "slide",
            zoh=False,
            reference=qg if qg is not None and len(qg) == len(t) else None,
            differentiator="central",
            meta={"source": "EMPS .mat"},
        )
    else:
        from rosdrill.io.record import load_run

        rec = check_record(load_run(path), f"{path.stem}.json")
        if rec.angle_ref_rad is None:
            raise InputError(
                f"{path.name}: column angle_ref_rad",
                "present: calibration needs the bench reference angle (encoder-only runs are not "
                "supported yet)",
            )
        ds = Dataset(
            path.name,
            rec.time_s,
            rec.command_V,
            rec.angle_ref_rad,
            rec.torque_per_volt_Nm_per_V,
            str((rec.model or {}).get("joint", "hinge")),
            zoh=True,
            counts=rec.encoder_counts,
            counts_per_rev=rec.counts_per_rev,
            reference=rec.reference_rad,
            meta={"source": "rosdrill run", "description": rec.description},
        )
    _check_dataset(ds)
    return ds


def _mat_signal(path: Path, d: dict[str, Any], key: str) -> F64:
    """One EMPS signal as a float vector: present, numeric, finite."""
    if key not in d:
        raise InputError(f"{path.name}: {key}", "present (EMPS signals t, qm, vir, gtau)")
    try:
        out = np.ravel(np.asarray(d[key], dtype=np.float64))
    except (TypeError, ValueError):
        raise InputError(f"{path.name}: {key}", "a numeric array") from None
    if not len(out) or not np.all(np.isfinite(out)):
        raise InputError(f"{path.name}: {key}", "a non-empty array of finite numbers")
    return out


def _check_dataset(ds: Dataset) -> None:
    for name, arr in (("time", ds.time_s), ("command", ds.command_V), ("position", ds.position)):
        if not np.all(np.isfinite(arr)):
            raise InputError(f"{ds.name}: {name}", "finite numbers (no NaN)")
    dt = np.diff(ds.time_s)
    # Uniform within 0.1 % of the period (the EMPS files store time in single precision).
    if len(dt) < 2 or not np.all(dt > 0) or np.max(np.abs(dt - dt.mean())) > 1e-3 * dt.mean():
        raise InputError(f"{ds.name}: time", "uniformly sampled and increasing")


def _five_point(x: F64, dt: float) -> F64:
    """First derivative, 5-point central stencil (np.gradient at the two ends)."""
    d = np.gradient(x, dt)
    d[2:-2] = (-x[4:] + 8 * x[3:-1] - 8 * x[1:-3] + x[:-4]) / (12 * dt)
    return d


def _five_point_second(x: F64, dt: float) -> F64:
    """Second derivative, 5-point central stencil."""
    d = np.gradient(np.gradient(x, dt), dt)
    d[2:-2] = (-x[4:] + 16 * x[3:-1] - 30 * x[2:-2] + 16 * x[1:-3] - x[:-4]) / (12 * dt * dt)
    return d


class Processed:
    """The IDIM signal chain of one data set (Butterworth, derivatives, decimation)."""

    def __init__(self, ds: Dataset, cutoff_fraction: float = 0.1, decimation: int = 10) -> None:
        self.ds = ds
        dt = ds.dt
        fs = 1.0 / dt
        self.decimation = decimation
        self.cutoff_hz = cutoff_fraction * fs
        self.trim = int(math.ceil(10.0 / self.cutoff_hz * fs / decimation))
        n_dec = len(ds.time_s) // decimation - 2 * self.trim
        if n_dec < 100:
            raise InputError(
                f"{ds.name}",
                "a run long enough to fit and hold out (at least "
                f"{(100 + 2 * self.trim) * decimation} samples)",
                len(ds.time_s),
            )
        b, a = signal.butter(4, self.cutoff_hz / (fs / 2))
        q = signal.filtfilt(b, a, ds.position)
        if ds.differentiator == "central":
            qd = np.gradient(q, dt)
            qdd = np.gradient(qd, dt)
        else:
            qd = _five_point(q, dt)
            qdd = _five_point_second(q, dt)
        self.sig = Signals(
            ds.time_s,
            q,
            qd,
            qdd,
            ds.command_V,
            dt,
            ds.torque_per_volt,
            ds.joint,
            float(np.ptp(q)),
            float(np.percentile(np.abs(qd), 90)) or 1e-9,
            interval_average=ds.differentiator != "central",
        )
        self._cache: dict[str, F64] = {}

    def dec(self, x: F64) -> F64:
        y = signal.decimate(x, self.decimation, ftype="iir", zero_phase=True)
        return y[self.trim : len(y) - self.trim]

    def column(self, key: str, values: F64, cache: bool) -> F64:
        if cache and key in self._cache:
            return self._cache[key]
        out = self.dec(values)
        if cache:
            self._cache[key] = out
        return out

    def torque(self, inputs: list[tuple[Effect, float]]) -> F64:
        """Effective torque samples for the given input effects, in their chain order.

        A held command is aligned to the sample instants (the mean of the two holds
        around each) at position 1 of the chain, unless an effect there replaces the
        alignment with its own exact response to the held command (a lag).
        """
        sig = self.sig
        x = sig.u
        aligned = False
        for e, v in sorted(inputs, key=lambda ev: ev[0].regression_order):
            if not aligned and e.regression_order >= 1:
                aligned = True
                if e.replaces_hold_alignment:
                    x = e.apply_input(x, sig, v)
                    continue
                x = self._aligned(x)
            x = e.apply_input(x, sig, v)
        if not aligned:
            x = self._aligned(x)
        key = "torque:" + ",".join(f"{e.name}={v:.6g}" for e, v in sorted(inputs, key=lambda ev: ev[0].name))
        return self.column(key, sig.torque_per_volt * x, cache=not inputs)

    def _aligned(self, u: F64) -> F64:
        """A held command at the sample instants: the mean of the holds around each."""
        if not self.ds.zoh:
            return u
        return 0.5 * (np.concatenate([[u[0]], u[:-1]]) + u)

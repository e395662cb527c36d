"""The least-squares problem: design matrix, linear solve, 1-D searches, held-out error."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import signal
from scipy.optimize import minimize_scalar

from rosdrill.identify.effects import MIN_LINE_SAMPLES, Effect, Gated
from rosdrill.identify.signals import Dataset, Processed

F64 = NDArray[np.float64]

__all__ = ["Fit", "Problem"]


@dataclass
class Fit:
    effects: list[str]
    nonlinear: dict[str, float]
    coef: dict[str, float]
    coef_std: dict[str, float]
    error_est: float
    error_held: float
    bic: float
    residual_est: F64
    residual_held: F64
    y_held: F64
    rank_deficient: bool
    #: the estimation data set's residual at every decimated sample, in time order
    #: (coefficients from the estimation samples; 0 at the samples left out as rest):
    #: for spectra, where the interleaved selections would break a line's phase
    residual_full: F64 | None = None


def _design(p: Processed, effects: list[Effect], nl: dict[str, float]) -> tuple[list[str], F64, F64]:
    cols: dict[str, F64] = {}
    inputs = []
    for e in effects:
        if e.kind == "input":
            inputs.append((e, nl[e.name]))
            continue
        if e.kind != "torque":
            continue
        v = nl.get(e.name)
        for key, column in p.effect_columns(e, v).items():
            if key not in cols:
                cols[key] = column
    names = list(cols)
    x = np.column_stack([cols[k] for k in names]) if names else np.zeros((len(p.dec(p.sig.t)), 0))
    return names, x, p.torque(inputs)


def _relerr(y: F64, r: F64) -> float:
    return float(100.0 * np.linalg.norm(r) / np.linalg.norm(y))


Selection = slice | NDArray[np.int64]


class Problem:
    """Estimation and held-out parts, each a `Processed` and a sample selection (a slice
    or the indices of the decimated samples used). ``rest`` marks the estimation data
    set's samples left out as rest (for `Fit.residual_full`)."""

    def __init__(
        self,
        est: Processed,
        held: Processed,
        est_sel: Selection,
        held_sel: Selection,
        rest: NDArray[np.bool_] | None = None,
    ) -> None:
        self.est, self.held, self.est_sel, self.held_sel = est, held, est_sel, held_sel
        self.rest = rest
        self.excitation_lines = _lines(est.ds)

    def solve(self, effects: list[Effect], nl: dict[str, float]) -> Fit:
        names, x_all, y_all = _design(self.est, effects, nl)
        x, y = x_all[self.est_sel], y_all[self.est_sel]
        coef, _, rank, _ = np.linalg.lstsq(x, y, rcond=None)
        r = y - x @ coef
        r_full = y_all - x_all @ coef
        if self.rest is not None:
            r_full[self.rest] = 0.0
        n, k = x.shape
        sigma2 = float(r @ r) / max(n - k, 1)
        try:
            cov = sigma2 * np.linalg.inv(x.T @ x)
            std = np.sqrt(np.maximum(np.diag(cov), 0.0))
        except np.linalg.LinAlgError:
            std = np.full(k, np.nan)
        names_h, xh, yh = _design(self.held, effects, nl)
        xh, yh = xh[self.held_sel], yh[self.held_sel]
        rh = yh - xh @ coef
        n_params = k + len(nl)
        bic = n * math.log(max(float(r @ r), 1e-300) / n) + n_params * math.log(n)
        return Fit(
            effects=[e.name for e in effects],
            nonlinear=dict(nl),
            coef=dict(zip(names, coef.tolist(), strict=True)),
            coef_std=dict(zip(names, std.tolist(), strict=True)),
            error_est=_relerr(y, r),
            error_held=_relerr(yh, rh),
            bic=bic,
            residual_est=r,
            residual_held=rh,
            y_held=yh,
            rank_deficient=bool(rank < k),
            residual_full=r_full,
        )

    def fit(
        self, effects: list[Effect], start: dict[str, float] | None = None, only: str | None = None
    ) -> Fit:
        """Linear LS inside a coordinate search over the nonlinear parameters.

        ``only``: search that effect's parameter alone, the others held at ``start``
        (how a candidate is scored); otherwise every nonlinear parameter is searched
        (how an accepted model is refitted).
        """
        nl = dict(start or {})
        searchable = [e for e in effects if e.nonlinear is not None and e.kind != "encoder"]
        for e in searchable:
            if e.name not in nl:
                nl[e.name] = e.initial_nonlinear(self.est.sig)
        if only is not None:
            searchable = [e for e in searchable if e.name == only]
        for _ in range(2 if len(searchable) > 1 else 1):
            for e in searchable:
                nl[e.name] = self._search(effects, nl, e)
        return self.solve(effects, nl)

    def _search(self, effects: list[Effect], nl: dict[str, float], e: Effect) -> float:
        lo, hi, log = e.bounds(self.est.sig)
        if e.refines_from_residual:
            base = self.solve(
                [x for x in effects if x.name != e.name], {k: v for k, v in nl.items() if k != e.name}
            )
            dt = self.est.sig.dt * self.est.decimation
            assert base.residual_full is not None
            position = self.est.column("q_plain", self.est.sig.q, cache=True)
            located = base.residual_full
            if isinstance(e, Gated):  # a line acting in part of the run: located in its window
                inside = located * (self.est.dec(e.window(self.est.sig.t)) > 0.5)
                if np.count_nonzero(inside) >= MIN_LINE_SAMPLES:  # else the window holds rest only
                    located = inside
            lo, hi, log = e.refine_bounds(
                located,
                dt,
                lo,
                hi,
                self.excitation_lines,
                position=position,
                barred=e.excluded(self.est.sig),
            )

        def cost(v: float) -> float:
            trial = dict(nl)
            trial[e.name] = math.exp(v) if log else v
            names, x, y = _design(self.est, effects, trial)
            x, y = x[self.est_sel], y[self.est_sel]
            coef, *_ = np.linalg.lstsq(x, y, rcond=None)
            r = y - x @ coef
            return float(r @ r)

        a, b = (math.log(lo), math.log(hi)) if log else (lo, hi)
        banned = [((math.log(x), math.log(y)) if log else (x, y)) for x, y in e.excluded(self.est.sig)]

        def allowed(v: float) -> bool:
            return not any(x <= v <= y for x, y in banned)

        grid = np.array([g for g in np.linspace(a, b, 13) if allowed(g)])
        costs = [cost(g) for g in grid]
        i = int(np.argmin(costs))
        lo_g, hi_g = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
        for x, y in banned:  # the refinement stays on the allowed side of a barred interval
            if x <= grid[i] <= y:
                continue
            if lo_g < y < grid[i]:
                lo_g = y
            if grid[i] < x < hi_g:
                hi_g = x
        res = minimize_scalar(cost, bounds=(lo_g, hi_g), method="bounded", options={"xatol": (b - a) * 1e-4})
        best = float(res.x) if res.fun <= costs[i] else float(grid[i])
        return math.exp(best) if log else best


def _lines(ds: Dataset) -> list[float]:
    """The reference's spectral lines (power above 1e-4 of its peak), Hz."""
    if ds.reference is None or np.ptp(ds.reference) == 0:
        return []
    x = ds.reference - ds.reference.mean()
    spec = np.abs(np.fft.rfft(x * np.hanning(len(x)))) ** 2
    freqs = np.fft.rfftfreq(len(x), ds.dt)
    peaks, _ = signal.find_peaks(spec, height=1e-4 * spec.max())
    return [float(freqs[i]) for i in peaks if freqs[i] > 0]

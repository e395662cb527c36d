"""What a run determines: the singular values of the edge fit's Jacobian (issue 14).

The edge fit's Jacobian (residual in counts per unit of each parameter's scale: its
value where the fit started, or a floor where that was not above 0) is taken per unit
of the smaller of that scale and the parameter's fitted value, J, and decomposed,
J = U S V^T. A direction v_i of those parameters moves the residual by s_i per unit, so
with the residual's rms sigma over m targets its 95 % half-width is 1.96 sigma / s_i
(relative: the parameters are shares of their values, and of their starts where those
were larger). The encoder's offset angle and hysteresis keep their own scales (shares
of a count). Judged against the start alone, a parameter the fit moved far below its
start looked determined while its fitted value was not: on the fifty-ninth encoder
family's ramped-sine `clean-2` (seen) the viscous damping started at the floor, 186
times its fitted value, and came out at -67 % with a 95 % half-width of 93 % of its
value, in no direction named. A direction is *not determined* where
that half-width exceeds `MAX_RELATIVE_HALF_WIDTH`, or where s_i < `COLLINEAR` s_max
(the columns are dependent whatever the noise: on a single 500 Hz sine, inertia and
stiffness enter only as J w^2 - k). The report names the parameters each such
direction mixes (|v_ij| >= `MIX_SHARE`) and the excitation that separates them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rosdrill.identify.edge_fit import EdgeFit, EdgeProblem

F64 = NDArray[np.float64]

__all__ = ["COLLINEAR", "MAX_RELATIVE_HALF_WIDTH", "MIX_SHARE", "identifiability", "separating_excitation"]

MAX_RELATIVE_HALF_WIDTH = 0.05
COLLINEAR = 1e-4
MIX_SHARE = 0.3

#: (parameters, excitation that separates them), most specific first
_SEPARATE = (
    (
        {"inertia_kg_m2", "torsional_stiffness.stiffness"},
        "two or more frequencies a factor >= 3 apart (a multisine: `rosdrill excite`): one frequency w shows "
        "inertia and stiffness only as J w^2 - k",
    ),
    (
        {"viscous_Nm_s_per_rad", "coulomb_Nm"},
        "several speed amplitudes (a multisine whose amplitude varies, or a chirp at two levels): Coulomb "
        "friction F_c sign(v) and viscous damping b v differ only across speeds",
    ),
    (
        {"inertia_kg_m2", "viscous_Nm_s_per_rad"},
        "frequencies below and above the drill's mechanical corner b / (2 pi J)",
    ),
    (
        {"input_delay.delay", "motor_inductance.electrical_time_constant"},
        "frequencies near 1 / (2 pi tau): a delay's phase grows as w tau, a lag's saturates at 90 degrees",
    ),
    (
        {"offset_angle_rad", "torque_bias.torque_bias"},
        "a run that starts from rest and moves both ways, with rests in between",
    ),
    (
        {"offset_angle_rad"},
        "a run that starts from rest at its origin and moves by several counts within its first 0.1 s",
    ),
    (
        {"coulomb_Nm", "stribeck_friction.stribeck"},
        "slow passes through zero speed (a chirp starting below 5 Hz or a step-and-hold): the Stribeck "
        "hump shows only below its velocity",
    ),
)
_GENERIC = (
    "a multisine over a decade of frequencies at two or more amplitudes (`rosdrill excite`), moving "
    "the drill through tens of counts"
)


def separating_excitation(names: list[str]) -> str:
    """The excitation that separates the parameters ``names`` (see the module)."""
    got = set(names)
    for params, how in _SEPARATE:
        if params <= got and len(params) >= min(2, len(got)):
            return how
    return _GENERIC


#: parameters judged in their own scales (shares of a count), not as shares of their values
_OWN_SCALE = ("offset_angle_rad", "hysteresis_rad")


def _value_units(fit: EdgeFit) -> F64:
    """Per column, what turns a unit of the parameter's scale into a unit of the smaller
    of its scale and its fitted value (1 for the encoder's offset and hysteresis, and
    where the fitted value is 0)."""
    scale = np.abs(np.asarray(fit.scale, dtype=np.float64))
    value = np.abs(np.asarray(fit.values, dtype=np.float64))
    out = np.ones(len(fit.names))
    for k, name in enumerate(fit.names):
        if name in _OWN_SCALE or not (value[k] > 0 and scale[k] > 0):
            continue
        out[k] = min(value[k], scale[k]) / scale[k]
    return out


def identifiability(fit: EdgeFit, prob: EdgeProblem | None) -> dict[str, Any]:
    """Singular values, the determined and undetermined directions, and per-parameter
    relative 95 % half-widths of an edge fit (see the module)."""
    j = np.asarray(fit.jacobian, dtype=np.float64)
    m, p = j.shape
    if m == 0 or p == 0:
        return {"parameters": list(fit.names), "singular_values": [], "undetermined": [], "condition": None}
    sigma = fit.rms_estimation_counts
    if not math.isfinite(sigma) or sigma <= 0:
        sigma = 1e-6
    sigma = max(sigma, 1e-4)  # a floor: 1e-4 count
    residual_rms = sigma
    # The residuals of one window are not independent (a model error bends a whole
    # window's trajectory): the half-widths count windows, not targets, as the
    # independent samples, sigma sqrt(m / windows). Without it, the operating case's
    # viscous damping came out "determined to 7 %" while 42 % off.
    if prob is not None:
        sigma *= math.sqrt(m / max(1 + len(prob.estimation), 1))
    u, s, vt = np.linalg.svd(j * _value_units(fit), full_matrices=False)
    smax = float(s[0]) if len(s) else 0.0
    half = 1.96 * sigma / np.maximum(s, 1e-300)
    undetermined = []
    for i in range(len(s)):
        if half[i] <= MAX_RELATIVE_HALF_WIDTH and s[i] >= COLLINEAR * smax:
            continue
        v = vt[i]
        v = v * np.sign(v[np.argmax(np.abs(v))])
        mixed = [(fit.names[k], float(v[k])) for k in np.argsort(-np.abs(v)) if abs(v[k]) >= MIX_SHARE]
        names = [n for n, _ in mixed]
        undetermined.append(
            {
                "combination": " ".join(f"{c:+.2f} {n}" for n, c in mixed),
                "parameters": names,
                "singular_value": float(s[i]),
                "relative_half_width": float(half[i]),
                "collinear": bool(s[i] < COLLINEAR * smax),
                "separate_with": separating_excitation(names),
            }
        )
    try:
        cov = np.linalg.pinv(j.T @ j) * sigma**2
        rel = 1.96 * np.sqrt(np.maximum(np.diag(cov), 0.0))
    except np.linalg.LinAlgError:
        rel = np.full(p, math.inf)
    scale_over_value = np.abs(fit.scale) / np.maximum(np.abs(fit.values), 1e-300)
    return {
        "parameters": list(fit.names),
        "singular_values": [float(x) for x in s],
        "condition": float(smax / s[-1]) if s[-1] > 0 else math.inf,
        "residual_rms_counts": residual_rms,
        "sigma_per_window_counts": sigma,
        "relative_half_width": {
            n: float(r * q) for n, r, q in zip(fit.names, rel, scale_over_value, strict=True)
        },
        "undetermined": undetermined,
        "determined": not undetermined,
    }

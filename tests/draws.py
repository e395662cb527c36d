"""A frozen family against a fresh draw of its generator.

The draws are sums, logs and powers of seeded random numbers. numpy's vectorised math
may round the last bit differently on another CPU (seen on 2026-12-20: five components
of ``encoder_heldout`` one ulp apart, the same seeds, names, kinds and effects). So the
floats are compared to 1e-12 relative, everything else exactly, and a change to the
generator still shows: its draws differ in the first digits, not the last.
"""

from __future__ import annotations

import math
from typing import Any

#: the floats of a draw agree to this (relative); a changed generator moves them by far more
DRAW_REL = 1e-12


def differences(a: Any, b: Any, path: str = "") -> list[str]:
    """Where ``a`` (a fresh draw, as dicts and lists) departs from ``b`` (the frozen file)."""
    if isinstance(a, bool) or isinstance(b, bool) or isinstance(a, str) or a is None or b is None:
        return [] if a == b and type(a) is type(b) else [f"{path}: {a!r} != {b!r}"]
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        if isinstance(a, int) and isinstance(b, int):
            return [] if a == b else [f"{path}: {a} != {b}"]
        ok = math.isclose(float(a), float(b), rel_tol=DRAW_REL, abs_tol=0.0)
        return [] if ok else [f"{path}: {a!r} != {b!r}"]
    if isinstance(a, dict) and isinstance(b, dict):
        if set(a) != set(b):
            return [f"{path}: keys {sorted(set(a) ^ set(b))} differ"]
        return [d for k in a for d in differences(a[k], b[k], f"{path}.{k}")]
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: {len(a)} items != {len(b)}"]
        pairs = enumerate(zip(a, b, strict=True))
        return [d for i, (x, y) in pairs for d in differences(x, y, f"{path}[{i}]")]
    return [f"{path}: {type(a).__name__} != {type(b).__name__}"]


def assert_same_draw(drawn: list[dict[str, Any]], frozen: list[dict[str, Any]], name: str = "") -> None:
    diffs = differences(drawn, frozen)
    what = f"the frozen family {name}" if name else "the frozen family"
    assert not diffs, f"the generator no longer draws {what}:\n" + "\n".join(diffs[:10])

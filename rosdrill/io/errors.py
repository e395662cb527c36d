"""One error type for bad input: it names the field and what is allowed.

The CLI turns it into one line on stderr and exit status 2.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from typing import Any, TypeVar

__all__ = ["InputError", "check_divides", "check_seconds", "exit_on_input_error"]

T = TypeVar("T")


class InputError(ValueError):
    """Bad input: ``field`` is wrong; ``allowed`` says what would be accepted."""

    def __init__(self, field: str, allowed: str, got: Any = None) -> None:
        self.field = field
        self.allowed = allowed
        self.got = got
        got_text = "" if got is None else f" (got {got!r})"
        super().__init__(f"{field}: must be {allowed}{got_text}")

    def __reduce__(self) -> tuple[type[InputError], tuple[str, str, Any]]:
        """Pickled whole, so an error raised in a worker process reaches the parent intact."""
        return (type(self), (self.field, self.allowed, self.got))


def check_seconds(value: Any, lo: float, hi: float, field: str, *, lo_open: bool = False) -> float:
    """A number of seconds in [lo, hi] (in (lo, hi] with ``lo_open``); `InputError`
    naming ``field`` otherwise. A string is read as a number (a script's option); a bool
    and anything that is not a number are refused."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        x = math.nan
    above = lo < x if lo_open else lo <= x
    if isinstance(value, bool) or not (above and x <= hi):
        raise InputError(field, f"a number of seconds in {'(' if lo_open else '['}{lo:g}, {hi:g}]", value)
    return x


def check_divides(step_s: float, period_s: float, field: str, period: str, got: Any) -> float:
    """``step_s``, where it divides ``period_s`` a whole number of times (to 1e-6 of the
    ratio); `InputError` naming ``field`` and the period (``period``: its name) otherwise."""
    ratio = period_s / step_s
    if abs(ratio - round(ratio)) > 1e-6 * ratio:
        raise InputError(field, f"a step that divides {period} {period_s:g} s a whole number of times", got)
    return step_s


def exit_on_input_error(prog: str, check: Callable[..., T], *args: Any) -> T:
    """``check(*args)``, or, where it raises `InputError`, one line ``prog: field: must
    be ...`` on stderr and exit status 2 (a script's options, checked before it runs)."""
    try:
        return check(*args)
    except InputError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        raise SystemExit(2) from None

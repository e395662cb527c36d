"""One error type for bad input: it names the field and what is allowed.

The CLI turns it into one line on stderr and exit status 2.
"""

from __future__ import annotations

from typing import Any

__all__ = ["InputError"]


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

"""One error type for bad user input, and the small validators that raise it.

Every message names the field (a dotted path such as ``problems[3].start[1]``) and, where the
value came from a file, the file, so that a user can fix the input without reading a traceback.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np


class InputError(ValueError):
    """Bad input: a malformed file, a missing or non-finite field, a value out of range."""

    def __init__(self, message: str, field: str | None = None, source: str | None = None):
        self.message = message
        self.field = field
        self.source = source
        super().__init__(self._text())

    def _text(self) -> str:
        parts = [p for p in (self.source, self.field) if p]
        return ": ".join(parts + [self.message])

    def with_source(self, source: str) -> InputError:
        """The same error, naming the file it came from."""
        return InputError(self.message, self.field, self.source or source)


def _join(where: str, key: str | int) -> str:
    if isinstance(key, int):
        return f"{where}[{key}]"
    return f"{where}.{key}" if where else key


def require_mapping(obj, where: str) -> Mapping:
    if not isinstance(obj, Mapping):
        raise InputError(f"expected an object, got {type(obj).__name__}", where or "<root>")
    return obj


def require_key(obj: Mapping, key: str, where: str):
    if key not in obj:
        raise InputError("missing required field", _join(where, key))
    return obj[key]


def as_float(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise InputError(f"expected a number, got {value!r}", where)
    x = float(value)
    if not math.isfinite(x):
        raise InputError(f"must be finite, got {x}", where)
    return x


def as_vector(value, n: int, where: str) -> tuple[float, ...]:
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)):
        raise InputError(f"expected a list of {n} numbers, got {value!r}", where)
    if len(value) != n:
        raise InputError(f"expected {n} numbers, got {len(value)}", where)
    return tuple(as_float(v, _join(where, i)) for i, v in enumerate(value))


def as_positive(value, where: str, allow_zero: bool = False) -> float:
    x = as_float(value, where)
    if x < 0 or (x == 0 and not allow_zero):
        raise InputError(f"must be {'non-negative' if allow_zero else 'positive'}, got {x}", where)
    return x


def as_unit_quaternion(value, where: str, tol: float = 1e-3) -> tuple[float, float, float, float]:
    q = as_vector(value, 4, where)
    n = math.sqrt(sum(c * c for c in q))
    if abs(n - 1.0) > tol:
        raise InputError(f"quaternion (w, x, y, z) must have unit norm, got norm {n:.6g}", where)
    if abs(n - 1.0) <= 1e-12:  # already unit: keep the values bit for bit (files round-trip)
        return q  # type: ignore[return-value]
    return tuple(c / n for c in q)  # type: ignore[return-value]

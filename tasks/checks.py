"""Checks of user-given values: a clear error naming the value and what is allowed, never a silent fix.

Every check raises :class:`InputError`, which is both a ``ValueError`` and a ``TypeError``: a
caller may catch either, and the command line reports it in one line.
"""

from __future__ import annotations

import math
from numbers import Integral, Real

import numpy as np


class InputError(ValueError, TypeError):
    """A value given to safenav that is of the wrong type or outside what is allowed."""


def _shown(bound: float) -> str:
    return str(int(bound)) if float(bound).is_integer() and abs(bound) < 2**63 else f"{bound:g}"


def number(
    name: str,
    value,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
    integer: bool = False,
) -> float | int:
    """``value`` as a finite real (or whole) number within the bounds, or InputError naming ``name``."""
    kind = "a whole number" if integer else "a finite number"
    bounds = []
    if low is not None:
        bounds.append(f"{'>' if low_open else '>='} {_shown(low)}")
    if high is not None:
        bounds.append(f"{'<' if high_open else '<='} {_shown(high)}")
    allowed = kind + (" " + " and ".join(bounds) if bounds else "")
    ok_type = isinstance(value, Integral if integer else Real) and not isinstance(value, bool)
    if not ok_type or not math.isfinite(value):
        raise InputError(f"{name} must be {allowed}, got {value!r} ({type(value).__name__})")
    if low is not None and (value <= low if low_open else value < low):
        raise InputError(f"{name} must be {allowed}, got {value!r}")
    if high is not None and (value >= high if high_open else value > high):
        raise InputError(f"{name} must be {allowed}, got {value!r}")
    return int(value) if integer else float(value)


def flag(name: str, value) -> bool:
    """``value`` if it is a bool, or InputError naming ``name``."""
    if not isinstance(value, (bool, np.bool_)):
        raise InputError(f"{name} must be True or False, got {value!r} ({type(value).__name__})")
    return bool(value)


def overrides(name: str, value, cls) -> dict:
    """A dict of field overrides for the dataclass ``cls`` (None: none), or InputError naming the bad key."""
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise InputError(f"{name} must be a {cls.__name__} or a dict of its fields, got {type(value).__name__}")
    fields = list(cls.__dataclass_fields__)
    unknown = [k for k in value if k not in fields]
    if unknown:
        raise InputError(f"{name} has unknown field(s) {unknown}; {cls.__name__} has {', '.join(fields)}")
    return value


def real_vector(name: str, value, size: int) -> np.ndarray:
    """``value`` as ``size`` float64 values if it holds exactly that many real numbers, else InputError.

    Bools, strings and complex numbers are refused rather than cast (``[True, 0]`` is no action).
    """
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError):  # ragged nestings
        raw = np.asarray(None)
    elements = value if isinstance(value, (list, tuple)) else ()
    if raw.dtype.kind not in "iuf" or raw.shape != (size,) or any(isinstance(v, (bool, np.bool_)) for v in elements):
        raise InputError(f"{name} must be {size} real numbers, got {value!r} (dtype {raw.dtype}, shape {raw.shape})")
    return raw.astype(np.float64)

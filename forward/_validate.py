"""Input checks at the public boundary of :mod:`evertcal.forward`."""

from __future__ import annotations

import numpy as np

__all__ = ["LAWS", "as_float", "check_law", "finite", "nonnegative", "positive"]

LAWS = ("comer", "seed-eq8")

# Hints for the most common unit slip per quantity, added to the error message.
_HINTS = {
    "pressure": " (did you pass kPa?)",
    "length": " (did you pass mm or cm?)",
    "radius": " (did you pass mm?)",
    "thickness": " (did you pass mm?)",
    "modulus": " (did you pass MPa?)",
}


def as_float(name: str, value) -> np.ndarray:
    """Return ``value`` as a float64 array, or raise TypeError naming ``name``."""
    # Look at the kind before converting: a float64 cast would turn None into NaN, parse
    # strings, and drop imaginary parts with only a warning.
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError):  # e.g. ragged sequences
        raw = np.asarray(None)
    if raw.dtype.kind == "c":
        raise TypeError(f"{name} must be real, got a complex value")
    if raw.dtype.kind not in "biuf":
        raise TypeError(f"{name} must be a real number or array of them, got {value!r}")
    return raw.astype(np.float64, copy=False)


def _first_bad(arr: np.ndarray, bad: np.ndarray) -> float:
    return float(arr[bad].flat[0]) if arr.ndim else float(arr)


def positive(name: str, value, unit: str) -> np.ndarray:
    """Check that every element of ``value`` is finite and > 0, in SI ``unit``."""
    arr = as_float(name, value)
    # two reductions and no temporaries on the hot path; NaN propagates through min/max
    if arr.size and arr.min() > 0 and arr.max() < np.inf:
        return arr
    ok = np.isfinite(arr) & (arr > 0)
    if not ok.all():
        got = _first_bad(arr, ~ok)
        hint = _HINTS.get(name, "") if np.isfinite(got) and got > 0 else ""
        raise ValueError(f"{name} must be finite and > 0 {unit}, got {got!r}{hint}")
    return arr


def finite(name: str, value, unit: str) -> np.ndarray:
    """Check that every element of ``value`` is finite (any sign), in SI ``unit``."""
    arr = as_float(name, value)
    if arr.size and np.isfinite(arr.min()) and np.isfinite(arr.max()):
        return arr
    ok = np.isfinite(arr)
    if not ok.all():
        raise ValueError(
            f"{name} must be finite (in {unit}), got {_first_bad(arr, ~ok)!r}; "
            "any finite value, of either sign, is allowed"
        )
    return arr


def nonnegative(name: str, value, unit: str) -> np.ndarray:
    """Check that every element of ``value`` is finite and >= 0, in SI ``unit``."""
    arr = as_float(name, value)
    if arr.size and arr.min() >= 0 and arr.max() < np.inf:
        return arr
    ok = np.isfinite(arr) & (arr >= 0)
    if not ok.all():
        raise ValueError(f"{name} must be finite and >= 0 {unit}, got {_first_bad(arr, ~ok)!r}")
    return arr


def check_law(law: str) -> str:
    """Return ``law`` if it is one of :data:`LAWS`, else raise ValueError."""
    if law not in LAWS:
        raise ValueError(f"law must be one of {LAWS}, got {law!r}")
    return law

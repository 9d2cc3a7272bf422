"""What every part of the calibration report shares: titles, display units, number formats."""

from __future__ import annotations

import html

import numpy as np

from .rounding import format_interval, format_pm

__all__ = [
    "DISPLAY",
    "GRID",
    "MAP_GRID",
    "SCENE_TITLES",
    "SECTION_TITLES",
    "SWEEP_SCENES",
    "SWEPT",
    "esc",
    "fmt_mean",
    "interval_si",
    "mean_se",
    "pm_si",
]

SCENE_TITLES = {
    "load_sweep": "Load sweep",
    "length_sweep": "Length sweep",
    "pressure_sweep": "Pressure sweep",
    "profile": "Profile",
    "obstacle": "Obstacle",
}
"""The heading of each scene's section."""
SECTION_TITLES = {
    "data": "Data",
    "physics": "Physics of each run",
    "parameters": "Parameters",
    "comparison": "Model comparison",
    "probability": "Collapse probability",
    "diagnostics": "Diagnostics",
    "validation": "Validation against the seed",
    "numerics": "Numerics",
    "design": "What to measure next",
    "provenance": "Provenance",
}
"""The headings of the sections that do not belong to one scene."""
GRID = 120  # points of each modelled curve
MAP_GRID = 70  # points per axis of a probability map

# swept variable of each sweep scene: name, factor to display units, axis label
SWEPT = {
    "load_sweep": ("load", 1.0, "tip load, N"),
    "length_sweep": ("length", 1e3, "length, mm"),
    "pressure_sweep": ("pressure", 1e-3, "pressure, kPa"),
}
SWEEP_SCENES = tuple(SWEPT)
# display units of fit.summary's units: factor and symbol
DISPLAY = {"Pa": (1e-6, "MPa"), "m": (1e3, "mm"), "rad": (1.0, "rad"), "1": (1.0, "")}


def esc(x) -> str:
    """The text, HTML-escaped."""
    return html.escape(str(x))


def pm_si(mean: float, sd: float, unit: str) -> str:
    """``mean ± sd`` of an SI value, in its display unit (MPa, mm)."""
    k, sym = DISPLAY.get(unit, (1.0, unit))
    return format_pm(mean * k, sd * k, unit=sym)


def interval_si(lo: float, hi: float, sd: float, unit: str) -> str:
    """An interval of an SI value, in its display unit, rounded by its sd."""
    k, sym = DISPLAY.get(unit, (1.0, unit))
    return format_interval(lo * k, hi * k, sd * k, unit=sym)


def mean_se(x) -> tuple[float, float]:
    """Mean and its standard error.

    The error is inf for a single value (nothing measures its spread) and exactly 0 when
    the values agree to rounding (for example every sweep collapsing at the same step).
    """
    x = np.asarray(x, dtype=float)
    if x.size < 2:
        return float(x.mean()), np.inf
    sd = float(x.std(ddof=1))
    if sd <= 1e-9 * float(np.max(np.abs(x))):
        return float(x.mean()), 0.0
    return float(x.mean()), sd / np.sqrt(x.size)


def fmt_mean(mean: float, se: float, unit: str = "") -> str:
    """``mean ± se``; values that all agree are written as such, not as an exact ``± 0``."""
    if se == 0:
        return f"{mean:.4g} {unit} (all equal)".replace("  ", " ")
    return format_pm(mean, se, unit=unit)

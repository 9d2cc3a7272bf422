"""Transverse collapse of the inflated cantilever (Comer and Levy 1963; seed eq. 7).

The tube collapses when the root moment Q L reaches pi p R^3, the moment at
which the wrinkle angle at the root reaches theta0 = pi (xi_L = pi).
"""

from __future__ import annotations

import numpy as np

from ._validate import finite, positive

__all__ = ["collapse_length", "collapse_load", "collapse_margin", "collapse_pressure"]


def collapse_load(length, pressure, radius) -> np.ndarray:
    """Tip load at collapse, Q_max = pi p R^3 / L, in N.

    Parameters
    ----------
    length : array_like of float
        Beam length L in m (L > 0).
    pressure : array_like of float
        Gauge inflation pressure p in Pa (p > 0).
    radius : array_like of float
        Tube radius R in m (R > 0). All three broadcast.

    Examples
    --------
    >>> round(float(collapse_load(0.357, 10.34e3, 0.0127)), 4)
    0.1864
    """
    length = positive("length", length, "m")
    pressure = positive("pressure", pressure, "Pa")
    radius = positive("radius", radius, "m")
    return np.pi * pressure * radius**3 / length


def collapse_length(load, pressure, radius) -> np.ndarray:
    """Length at collapse under tip load Q, L_max = pi p R^3 / Q, in m.

    A zero load never collapses the tube: L_max = +inf. Only |Q| matters.

    Examples
    --------
    >>> round(float(collapse_length(0.155, 10.34e3, 0.0127)), 4)
    0.4293
    """
    load = np.abs(finite("load", load, "N"))
    pressure = positive("pressure", pressure, "Pa")
    radius = positive("radius", radius, "m")
    with np.errstate(divide="ignore"):
        return np.pi * pressure * radius**3 / load


def collapse_pressure(load, length, radius) -> np.ndarray:
    """Smallest pressure that carries tip load Q at length L, p_min = Q L / (pi R^3), in Pa.

    Examples
    --------
    >>> round(float(collapse_pressure(0.155, 0.357, 0.0127)))
    8599
    """
    load = np.abs(finite("load", load, "N"))
    length = positive("length", length, "m")
    radius = positive("radius", radius, "m")
    return load * length / (np.pi * radius**3)


def collapse_margin(load, length, pressure, radius) -> np.ndarray:
    """Fraction of the collapse moment still in reserve, 1 - |Q| L / (pi p R^3).

    1 for an unloaded tube, 0 at collapse, negative beyond.
    """
    load = np.abs(finite("load", load, "N"))
    return 1.0 - load / collapse_load(length, pressure, radius)

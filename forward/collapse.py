"""Transverse collapse of the inflated cantilever (Comer and Levy 1963; seed eq. 7).

The tube collapses when the root moment Q L reaches pi p R^3, the moment at
which the wrinkle angle at the root reaches theta0 = pi (xi_L = pi).

With self-weight w per length (N/m, default 0) the root moment is
Q L + w L^2 / 2 (the largest moment along the tube for Q >= 0), so

    Q_max = pi p R^3 / L - w L / 2,
    L_max = 2 pi p R^3 / (Q + sqrt(Q^2 + 2 pi p R^3 w))   (root of w L^2 / 2 + Q L = pi p R^3),
    p_min = (Q L + w L^2 / 2) / (pi R^3).

Q_max <= 0 means the tube collapses under its own weight. w = 0 runs the
weightless formulas unchanged.
"""

from __future__ import annotations

import numpy as np

from ._validate import finite, nonnegative, positive
from .weight import check_load_sign, widen

__all__ = ["collapse_length", "collapse_load", "collapse_margin", "collapse_pressure"]


def collapse_load(length, pressure, radius, *, weight_per_length=0.0) -> np.ndarray:
    """Tip load at collapse, Q_max = pi p R^3 / L, in N.

    Parameters
    ----------
    length : array_like of float
        Beam length L in m (L > 0).
    pressure : array_like of float
        Gauge inflation pressure p in Pa (p > 0).
    radius : array_like of float
        Tube radius R in m (R > 0). All broadcast.
    weight_per_length : array_like of float
        Self-weight w in N/m (w >= 0, default 0): Q_max = pi p R^3 / L - w L / 2,
        which is <= 0 when the tube collapses under its own weight.

    Examples
    --------
    >>> round(float(collapse_load(0.357, 10.34e3, 0.0127)), 4)
    0.1864
    """
    w = nonnegative("weight_per_length", weight_per_length, "N/m")
    length = positive("length", length, "m")
    pressure = positive("pressure", pressure, "Pa")
    radius = positive("radius", radius, "m")
    if not np.any(w):
        return widen(np.pi * pressure * radius**3 / length, w)
    return np.pi * pressure * radius**3 / length - 0.5 * w * length


def collapse_length(load, pressure, radius, *, weight_per_length=0.0) -> np.ndarray:
    """Length at collapse under tip load Q, L_max = pi p R^3 / Q, in m.

    A zero load never collapses a weightless tube: L_max = +inf. Only |Q| matters
    for w = 0. With self-weight w > 0 (N/m; then Q >= 0) L_max is the positive
    root of w L^2 / 2 + Q L = pi p R^3, formed as
    2 pi p R^3 / (Q + sqrt(Q^2 + 2 pi p R^3 w)) (no cancellation); under w alone
    it is sqrt(2 pi p R^3 / w).

    Examples
    --------
    >>> round(float(collapse_length(0.155, 10.34e3, 0.0127)), 4)
    0.4293
    """
    w = nonnegative("weight_per_length", weight_per_length, "N/m")
    q = finite("load", load, "N")
    check_load_sign(q, w)
    load = np.abs(q)
    pressure = positive("pressure", pressure, "Pa")
    radius = positive("radius", radius, "m")
    if not np.any(w):
        with np.errstate(divide="ignore"):
            return widen(np.pi * pressure * radius**3 / load, w)
    m = np.pi * pressure * radius**3
    with np.errstate(divide="ignore"):
        return 2.0 * m / (load + np.sqrt(load * load + 2.0 * m * w))


def collapse_pressure(load, length, radius, *, weight_per_length=0.0) -> np.ndarray:
    """Smallest pressure that carries tip load Q at length L, p_min = Q L / (pi R^3), in Pa.

    With self-weight w > 0 (N/m; then Q >= 0), p_min = (Q L + w L^2 / 2) / (pi R^3).

    Examples
    --------
    >>> round(float(collapse_pressure(0.155, 0.357, 0.0127)))
    8599
    """
    w = nonnegative("weight_per_length", weight_per_length, "N/m")
    q = finite("load", load, "N")
    check_load_sign(q, w)
    load = np.abs(q)
    length = positive("length", length, "m")
    radius = positive("radius", radius, "m")
    if not np.any(w):
        return widen(load * length / (np.pi * radius**3), w)
    return (load + 0.5 * w * length) * length / (np.pi * radius**3)


def collapse_margin(load, length, pressure, radius, *, weight_per_length=0.0) -> np.ndarray:
    """Fraction of the collapse moment still in reserve, 1 - |Q| L / (pi p R^3).

    1 for an unloaded weightless tube, 0 at collapse, negative beyond. With
    self-weight w > 0 (N/m; then Q >= 0) it is 1 - (Q L + w L^2 / 2) / (pi p R^3).
    """
    w = nonnegative("weight_per_length", weight_per_length, "N/m")
    q = finite("load", load, "N")
    check_load_sign(q, w)
    load = np.abs(q)
    if not np.any(w):
        return widen(1.0 - load / collapse_load(length, pressure, radius), w)
    length = positive("length", length, "m")
    pressure = positive("pressure", pressure, "Pa")
    radius = positive("radius", radius, "m")
    return 1.0 - (load + 0.5 * w * length) * length / (np.pi * pressure * radius**3)

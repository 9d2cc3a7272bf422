"""Axial stress at the root of the loaded inflated cantilever (seed eq. 10)."""

from __future__ import annotations

import numpy as np

from ._validate import finite, nonnegative, positive
from .universal import COLLAPSE_XI, WRINKLE_XI, curvature_factor, wrinkle_angle
from .weight import check_load_sign, widen

__all__ = ["longitudinal_stress", "root_stress"]


def longitudinal_stress(pressure, radius, thickness) -> np.ndarray:
    """Axial membrane stress of the closed pressure vessel, p R / (2 t), in Pa."""
    p = positive("pressure", pressure, "Pa")
    R = positive("radius", radius, "m")
    t = positive("thickness", thickness, "m")
    return p * R / (2.0 * t)


def root_stress(load, length, pressure, radius, thickness, *, weight_per_length=0.0) -> np.ndarray:
    """Maximum axial stress at the root, in Pa.

    Parameters
    ----------
    load : array_like of float
        Tip load Q in N (only |Q| matters).
    length, pressure, radius, thickness : array_like of float
        L in m, gauge p in Pa, R in m, t in m, all > 0. All inputs broadcast.
    weight_per_length : array_like of float
        Self-weight w in N/m (w >= 0, default 0; with w > 0 the load must be
        >= 0). The root moment becomes Q L + w L^2 / 2 and replaces Q L below.

    Returns
    -------
    numpy.ndarray of float64
        sigma_m in Pa; +inf at and beyond collapse.

    Notes
    -----
    Once the root is wrinkled (|Q| L > pi p R^3 / 2) this is eq. 10 of the seed,

        sigma_m = Q L / (t R^2) * 2 (1 + cos theta0) / (2 pi - 2 theta0 + sin 2 theta0),

    evaluated as Q L / (t R^2) * 2 sin^2(phi / 2) * (pi c) / pi with phi = pi - theta0,
    which keeps its digits near collapse. Below wrinkling the wall is in tension
    everywhere and the maximum is the pressure stress plus the classical bending
    stress, p R / (2 t) + Q L / (pi t R^2). The two agree at wrinkling onset,
    where both equal p R / t.

    Examples
    --------
    >>> round(float(root_stress(0.155, 0.357, 10.34e3, 0.0127, 50.8e-6)) / 1e6, 3)
    4.608
    """
    w = nonnegative("weight_per_length", weight_per_length, "N/m")
    q = finite("load", load, "N")
    check_load_sign(q, w)
    Q = np.abs(q)
    L = positive("length", length, "m")
    p = positive("pressure", pressure, "Pa")
    R = positive("radius", radius, "m")
    t = positive("thickness", thickness, "m")
    if np.any(w):  # root moment Q L + w L^2 / 2, here divided by p R^3 and by t R^2
        xi = (Q / p) * (L / R) / (R * R) + 0.5 * (w / p) * (L / R) ** 2 / R
        moment = xi * p * R / t
    else:
        xi = (Q / p) * (L / R) / (R * R)  # formed as the deflection functions form it
        moment = Q * L / (t * R**2)
    phi = np.pi - wrinkle_angle(xi)
    with np.errstate(invalid="ignore"):
        wrinkled = moment * 2.0 * np.sin(0.5 * phi) ** 2 * curvature_factor(xi, "comer") / np.pi
    unwrinkled = p * R / (2.0 * t) + moment / np.pi
    out = np.where(xi <= WRINKLE_XI, unwrinkled, wrinkled)
    return widen(np.where(xi >= COLLAPSE_XI, np.inf, out), w)

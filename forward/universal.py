"""The universal functions of the Comer–Levy cantilever, one variable each.

With xi = Q x / (p R^3) and the root at xi_L = Q L / (p R^3), the tip
deflection and the tip slope of the clamped inflated cantilever are

    y_tip = Q L^3 / (3 pi E t R^3) * h(xi_L),
    slope = Q L^2 / (2 pi E t R^3) * g(xi_L),

where h and g depend on xi_L alone and equal 1 below wrinkling (xi_L <= pi/2):

    h(xi) = 3 pi / xi^3 * integral_0^xi s^2 c(s) ds,
    g(xi) = 2 pi / xi^2 * integral_0^xi s   c(s) ds,

with c the curvature factor of eq. 1 of the seed (c = 1/pi unwrinkled). Their
derivatives follow from the Leibniz rule: dh/dxi = (3 / xi) (pi c - h) and
dg/dxi = (2 / xi) (pi c - g).

Written this way the model stays exact as Q -> 0, where the seed's
nondimensional form (which divides by Q^2) does not.

The fast evaluator uses piecewise Chebyshev tables (``forward/_tables.py``,
made by ``tools/fit_tables.py`` from 40-digit mpmath values) in
u = sqrt(xi - pi/2) near wrinkling onset and v = sqrt(pi - xi) near collapse.
In those variables every tabulated quantity is analytic, so both square-root
singularities of the wrinkle angle are absorbed, and the v^-1 growth of h and
g under eq. 1 (law ``"comer"``) is factored out exactly.
"""

from __future__ import annotations

import os

import numpy as np

from . import _tables
from ._validate import LAWS, as_float, check_law

__all__ = [
    "COLLAPSE_XI",
    "WRINKLE_XI",
    "curvature_factor",
    "deflection_factor",
    "deflection_factor_derivative",
    "deflection_factor_limit",
    "slope_factor",
    "slope_factor_derivative",
    "wrinkle_angle",
]

WRINKLE_XI = np.pi / 2
"""xi at which wrinkling starts at the root (seed, eq. 1 branch point)."""
COLLAPSE_XI = np.pi
"""xi at which the wrinkle reaches theta0 = pi and the tube collapses."""

# pi = PI_HI + PI_LO to twice double precision, so pi - xi is exact near collapse.
PI_HI = np.pi
PI_LO = 1.2246467991473532e-16
XI_SPLIT = 0.75 * np.pi

# quantity index within the tables
H, G, PC, ANG = 0, 1, 2, 3
_QUANTITIES = ("h", "g", "pc", "ang")
NPIECES = _tables.NPIECES
DEGREE = _tables.DEGREE
U_SCALE = NPIECES / _tables.U_MAX
V_SCALE = NPIECES / _tables.V_MAX


def _horner_tables() -> np.ndarray:
    """Monomial coefficients in the local t in [-1, 1] of every piece.

    Shape [law, quantity, k, side * NPIECES + piece]; Horner's rule on these is
    one fused multiply-add per degree, and the layout lets a compiled loop read
    one column per element.
    """
    out = np.empty((len(LAWS), 4, DEGREE + 1, 2 * NPIECES))
    for il, law in enumerate(LAWS):
        for iq, q in enumerate(_QUANTITIES):
            for iside, side in enumerate("uv"):
                key = f"{q}_{side}" if q == "ang" else f"{law}:{q}_{side}"
                for i, cheb in enumerate(_tables.TABLES[key]):
                    out[il, iq, :, iside * NPIECES + i] = np.polynomial.chebyshev.cheb2poly(cheb)
    return out


HORNER = _horner_tables()

# How the collapse-side table relates to the value: 0 table / v, 1 table, 2 table / v^3,
# 3 pi - v * table. Under eq. 1 h and g grow like 1 / v and pi c like 1 / v^3; under the
# printed eqs. 8-9 h and g stay bounded and pi c grows like 1 / v.
_MODES = {(0, H): 0, (0, G): 0, (0, PC): 2, (1, H): 1, (1, G): 1, (1, PC): 0}


def _mode(law: int, q: int) -> int:
    return 3 if q == ANG else _MODES[law, q]


def _law_index(law: str) -> int:
    return LAWS.index(check_law(law))


# --------------------------------------------------------------------------- numpy path


def _universal_numpy(xi: np.ndarray, law: int, q: int) -> np.ndarray:
    """h, g, pi c or theta0 (by ``q``) at |xi|, as float64, with the same shape as ``xi``."""
    a = np.abs(xi)
    near = a >= XI_SPLIT
    with np.errstate(invalid="ignore", divide="ignore"):
        arg = np.where(near, (PI_HI - a) + PI_LO, (a - 0.5 * PI_HI) - 0.5 * PI_LO)
        w = np.sqrt(np.maximum(arg, 0.0))
        s = w * np.where(near, V_SCALE, U_SCALE)
        i = np.minimum(s.astype(np.intp), NPIECES - 1)
        t = 2.0 * (s - i) - 1.0
        col = i + np.where(near, NPIECES, 0)
        coef = HORNER[law, q]
        acc = coef[DEGREE, col]
        for k in range(DEGREE - 1, -1, -1):
            acc = acc * t + coef[k, col]
        mode = _mode(law, q)
        f = (acc / w, acc, acc / w**3, PI_HI - acc * w)[mode]
    below = 0.0 if q == ANG else 1.0
    r = np.maximum(np.where(near, f, acc), below)  # as in the kernel: no 1-ulp dip at onset
    r = np.where(a <= WRINKLE_XI, below, r)
    return np.where(a >= COLLAPSE_XI, np.pi if q == ANG else np.inf, r)


# --------------------------------------------------------------------------- dispatch

_numba = None
if os.environ.get("EVERTCAL_NO_NUMBA", "") in ("", "0"):
    try:
        from . import _numba_kernels as _numba
    except ImportError:  # numba is optional: the numpy path gives the same numbers
        _numba = None


def _universal(xi, law: str, q: int) -> np.ndarray:
    x = as_float("xi", xi)
    il = _law_index(law)
    if np.isnan(x).any():
        raise ValueError("xi must not be NaN; the allowed range is [0, inf)")
    if _numba is not None:
        below, beyond = (0.0, np.pi) if q == ANG else (1.0, np.inf)
        return _numba.universal(x, HORNER[il, q], _mode(il, q), below, beyond)
    return _universal_numpy(x, il, q)


def wrinkle_angle(xi) -> np.ndarray:
    """Wrinkle angle theta0 of the cross-section at nondimensional position ``xi``.

    Parameters
    ----------
    xi : array_like of float
        xi = Q x / (p R^3), dimensionless. Only |xi| matters.

    Returns
    -------
    numpy.ndarray of float64
        theta0 in rad: 0 for |xi| <= pi/2 (unwrinkled), in (0, pi) between, and
        pi at and beyond collapse (|xi| >= pi).

    Notes
    -----
    theta0 solves eq. 2 of the seed,
    xi = pi (2 pi - 2 theta0 + sin 2 theta0) / (4 [sin theta0 + (pi - theta0) cos theta0]).
    Near theta0 = pi that relation loses all its digits to cancellation; the
    table is built in v = sqrt(pi - xi), where pi - theta0 = v * P(v) with P
    analytic, so the result keeps full relative accuracy in pi - theta0.

    Examples
    --------
    >>> float(wrinkle_angle(1.0))
    0.0
    >>> round(float(wrinkle_angle(3.0)), 6)
    2.461649
    """
    return _universal(xi, "comer", ANG)


def deflection_factor(xi, law: str = "comer") -> np.ndarray:
    """Universal tip-deflection factor h(xi_L); 1 below wrinkling, +inf at collapse.

    Parameters
    ----------
    xi : array_like of float
        xi_L = Q L / (p R^3) at the root. Only |xi| matters.
    law : {"comer", "seed-eq8"}
        Curvature law: eq. 1 of the seed (sin 2 theta0), or eqs. 8–9 as printed
        (sin theta0).

    Examples
    --------
    >>> float(deflection_factor(1.0))
    1.0
    """
    return _universal(xi, law, H)


def slope_factor(xi, law: str = "comer") -> np.ndarray:
    """Universal tip-slope factor g(xi_L); 1 below wrinkling, +inf at collapse."""
    return _universal(xi, law, G)


def curvature_factor(xi, law: str = "comer") -> np.ndarray:
    """Pi * c(xi), the curvature relative to the unwrinkled Q x / (pi E t R^3).

    Eq. 1 of the seed: pi c = 2 pi / (2 pi - 2 theta0 + sin 2 theta0) (law
    ``"comer"``), or with sin theta0 (law ``"seed-eq8"``). 1 for |xi| <= pi/2.
    """
    return _universal(xi, law, PC)


def _leibniz_derivative(xi, law: str, q: int, power: float) -> np.ndarray:
    """(power / xi) (pi c - f) for f = h (power 3) or g (power 2); odd in xi."""
    x = as_float("xi", xi)
    a = np.abs(x)
    f = _universal(a, law, q)
    pc = _universal(a, law, PC)
    wrinkled = (a > WRINKLE_XI) & (a < COLLAPSE_XI)
    d = np.zeros_like(a)
    with np.errstate(invalid="ignore"):  # inf - inf at and beyond collapse, replaced below
        np.divide(power * (pc - f), a, out=d, where=wrinkled)
    d = np.where(a >= COLLAPSE_XI, np.inf, d)
    return np.copysign(d, x)


def deflection_factor_derivative(xi, law: str = "comer") -> np.ndarray:
    """dh/dxi_L in closed form, (3 / xi) (pi c(xi) - h(xi)); 0 below wrinkling.

    Examples
    --------
    >>> float(deflection_factor_derivative(0.5))
    0.0
    """
    return _leibniz_derivative(xi, law, H, 3.0)


def slope_factor_derivative(xi, law: str = "comer") -> np.ndarray:
    """dg/dxi_L in closed form, (2 / xi) (pi c(xi) - g(xi)); 0 below wrinkling."""
    return _leibniz_derivative(xi, law, G, 2.0)


def deflection_factor_limit(law: str = "comer") -> float:
    """Lim h(xi) as xi -> pi from below: +inf for ``"comer"``, finite for ``"seed-eq8"``.

    Under eq. 1 the curvature near collapse grows like (pi - xi)^(-3/2), so h
    grows like 9 pi^(3/2) / 10^(3/2) (pi - xi)^(-1/2) and a hinge forms at the
    root. Under eqs. 8–9 as printed the curvature grows only like
    (pi - xi)^(-1/2), which is integrable, so the deflection stays finite.
    """
    il = _law_index(law)
    if il == 0:
        return float("inf")
    # the collapse-side table of h at v = 0: the first piece's polynomial at t = -1
    m = HORNER[il, H, :, NPIECES]
    return float(np.sum(m[::2]) - np.sum(m[1::2]))

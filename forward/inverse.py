"""Inverse problems: the tip load that produces a measured tip deflection.

This is the seed's environment-interaction inverse ("Estimating Curvature from
Environmental Interaction"): given the tip displacement imposed by an obstacle,
the length and the pressure, find the load, which is also the force on the
obstacle. The seed solves it iteratively; here it is one table evaluation.

With F = 3 pi E t y / (p L^2) the deflection law reads F = xi_L h(xi_L), which
is strictly increasing in xi_L. Its inverse is tabulated like the forward
functions: in r = sqrt(F - pi/2) near wrinkling onset (u = sqrt(xi - pi/2) is
analytic in r) and in w = 1 / F towards collapse (v = sqrt(pi - xi) is
analytic in w). The tables are fitted once per process from the forward tables,
by Newton's method at the Chebyshev nodes.
"""

from __future__ import annotations

from functools import cache

import numpy as np
from numpy.polynomial import chebyshev

from . import universal as _universal_module
from ._validate import as_float, check_law, nonnegative, positive
from .universal import (
    NPIECES,
    PC,
    PI_HI,
    PI_LO,
    XI_SPLIT,
    _universal,
    deflection_factor,
    deflection_factor_limit,
)

__all__ = ["load_from_tip_deflection", "xi_from_deflection_factor"]

_DEG = 15


def _newton_xi(F: np.ndarray, xi0: np.ndarray, law: str, near: bool) -> np.ndarray:
    """Solve xi h(xi) = F for xi on one side, Newton's method in u or v."""
    if near:
        z = np.sqrt(PI_HI - xi0)
    else:
        z = np.sqrt(xi0 - np.pi / 2)
    for _ in range(40):
        xi = PI_HI - z * z + PI_LO if near else np.pi / 2 + z * z
        h = _universal(xi, law, 0)
        pc = _universal(xi, law, PC)
        resid = xi * h - F
        dxi_dz = -2 * z if near else 2 * z
        step = resid / ((3 * pc - 2 * h) * dxi_dz)
        z = np.clip(z - step, 0.5 * z, 2.0 * z)  # damped: never leaves the side
    # Near collapse F is only known to about xi / (2 (pi - xi)) eps and z only to what
    # the float xi resolves, so convergence is judged on the step in xi = 2 z dz.
    if not np.all(np.abs(2 * z * step) <= 4e-15):
        raise ArithmeticError("Newton's method for the inverse tables did not converge")
    return z


def _v_guess(F: np.ndarray, law: str, f_max: float) -> np.ndarray:
    """Leading-order v = sqrt(pi - xi) near collapse, a start for Newton's method."""
    v_top = np.sqrt(np.pi / 4)
    if law == "comer":  # F ~ pi A / v with A = 9 (pi / 10)^(3/2)
        return np.minimum(np.pi * 9 * (np.pi / 10) ** 1.5 / F, v_top)
    # F ~ F_max - b v: b from the forward table at a small v
    v1 = 1e-4
    b = (f_max - (np.pi - v1**2) * float(deflection_factor(np.pi - v1**2, law))) / v1
    return np.clip((f_max - F) / b, 1e-8, v_top)


@cache
def _tables(law: str):
    """(onset table over r, collapse table over w, r range, w range), monomial in local t."""
    f_split = float(XI_SPLIT * deflection_factor(XI_SPLIT, law))
    r_max = np.sqrt(f_split - np.pi / 2)
    f_max = float(np.pi * deflection_factor_limit(law))
    w_min, w_max = 1.0 / f_max, 1.0 / f_split
    t = np.cos(np.pi * (np.arange(_DEG + 1) + 0.5) / (_DEG + 1))
    onset = np.empty((_DEG + 1, NPIECES))
    collapse = np.empty((_DEG + 1, NPIECES))
    for i in range(NPIECES):
        a, b = r_max * i / NPIECES, r_max * (i + 1) / NPIECES
        r = (a + b) / 2 + (b - a) / 2 * t
        u = _newton_xi(np.pi / 2 + r * r, np.pi / 2 + r * r, law, near=False)
        onset[:, i] = chebyshev.cheb2poly(chebyshev.chebfit(t, u, _DEG))
        a = w_min + (w_max - w_min) * i / NPIECES
        b = w_min + (w_max - w_min) * (i + 1) / NPIECES
        w = (a + b) / 2 + (b - a) / 2 * t
        v = _newton_xi(1.0 / w, np.pi - _v_guess(1.0 / w, law, f_max) ** 2, law, near=True)
        collapse[:, i] = chebyshev.cheb2poly(chebyshev.chebfit(t, v, _DEG))
    return onset, collapse, (0.0, r_max), (w_min, w_max), f_split


def _horner(coef: np.ndarray, z: np.ndarray, lo: float, hi: float) -> np.ndarray:
    s = (z - lo) * (NPIECES / (hi - lo))
    i = np.clip(s.astype(np.intp), 0, NPIECES - 1)
    t = 2.0 * (s - i) - 1.0
    acc = coef[-1, i]
    for k in range(coef.shape[0] - 2, -1, -1):
        acc = acc * t + coef[k, i]
    return acc


def xi_from_deflection_factor(F, law: str = "comer") -> np.ndarray:
    """xi_L such that xi_L h(xi_L) = F; odd in F.

    Under eq. 1 every finite F has a root below pi. Under the printed eqs. 8–9
    F is bounded by pi h(pi^-); at and beyond that bound the tube has buckled and
    the result is pi (the load saturates at Q_max).
    """
    check_law(law)
    F = np.asarray(F, dtype=np.float64)
    a = np.abs(F)
    onset, collapse, (r0, r1), (w0, w1), f_split = _tables(law)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.sqrt(np.clip(a - np.pi / 2, 0.0, None))
        u = _horner(onset, r, r0, r1)
        w = np.clip(1.0 / a, w0, w1)
        v = _horner(collapse, w, w0, w1)
    xi = np.where(a < f_split, np.pi / 2 + u * u, (PI_HI - v * v) + PI_LO)
    xi = np.where(a <= np.pi / 2, a, xi)
    with np.errstate(invalid="ignore"):  # inf * 0 under eq. 1, where w0 = 1 / F_max = 0
        saturated = np.isinf(a) | (a * w0 >= 1.0)
    xi = np.where(saturated, np.pi, xi)
    return np.copysign(xi, F)


def load_from_tip_deflection(
    deflection, length, pressure, radius, thickness, modulus, *, law="comer", weight_per_length=0.0
) -> np.ndarray:
    """Tip load Q that gives the tip deflection ``deflection``, in N.

    Parameters
    ----------
    deflection : array_like of float
        Tip deflection y in m, positive downward; a negative value gives a
        negative (upward) load.
    length, pressure, radius, thickness, modulus : array_like of float
        L in m, gauge p in Pa, R in m, t in m, effective E in Pa; all > 0.
    law : {"comer", "seed-eq8"}
    weight_per_length : array_like of float
        Self-weight w in N/m (w >= 0, finite; default 0). With w > 0 the
        deflection is measured from the unloaded, sagging tube, y(Q, w) - y(0, w)
        as :func:`evertcal.forward.tip_deflection` gives it, and must be >= 0.

    Returns
    -------
    numpy.ndarray of float64
        Q in N, with |Q| < Q_max = pi p R^3 / L for every finite deflection
        under eq. 1 (with weight, Q L + w L^2 / 2 < pi p R^3; 0 for a tube that
        its weight alone brings to the hinge). Under the printed eqs. 8–9, a
        deflection at or beyond the collapse deflection returns Q_max: the tube
        has buckled and carries the collapse moment as a hinge. An infinite
        deflection returns Q_max.

    Notes
    -----
    Solves 3 pi E t y / (p L^2) = xi_L h(xi_L) for xi_L, then Q = xi_L p R^3 / L.

    Examples
    --------
    >>> from evertcal.forward import tip_deflection
    >>> args = (0.357, 10.34e3, 0.0127, 50.8e-6, 227e6)
    >>> y = tip_deflection(0.15, *args)
    >>> round(float(load_from_tip_deflection(y, *args)), 12)
    0.15
    """
    check_law(law)
    y = as_float("deflection", deflection)
    if np.isnan(y).any():
        raise ValueError("deflection must not be NaN (in m); the allowed range is [-inf, inf]")
    L = positive("length", length, "m")
    p = positive("pressure", pressure, "Pa")
    R = positive("radius", radius, "m")
    t = positive("thickness", thickness, "m")
    E = positive("modulus", modulus, "Pa")
    w = nonnegative("weight_per_length", weight_per_length, "N/m")
    if np.any(w > 0.0):
        return _weighted_inverse(y, L, p, R, t, E, law, w)
    kernels = _universal_module._numba  # None when numba is absent or disabled
    if kernels is not None:
        onset, collapse, (_, r1), (w0, w1), f_split = _tables(law)
        return kernels.inverse(y, L, p, R, t, E, onset, collapse, r1, w0, w1, f_split)
    with np.errstate(invalid="ignore"):
        F = np.where(np.isinf(y), y, 3.0 * np.pi * (E / p) * t * (y / L) / L)
    xi = xi_from_deflection_factor(F, law)
    return xi * (p / L) * R**3


_BISECTIONS = 64  # each halves the bracket: 2^-64 of the wrinkled range of loads


def _weighted_inverse(y, L, p, R, t, E, law, w):
    """Q with y(Q, w) - y(0, w) = y, by bisection between bounds that hold the root.

    Where the loaded root moment Q L + w L^2 / 2 stays below the wrinkling moment
    pi p R^3 / 2, neither state wrinkles and the deflection is the classical
    Q L^3 / (3 pi E t R^3): the linear load Q0 is the answer. Wrinkling only adds
    compliance, so otherwise the root lies between the load that starts wrinkling,
    Q_w = (pi p R^3 / 2 - w L^2 / 2) / L (or 0), and min(Q0, Q_h), with the hinge's
    Q_h = (pi p R^3 - w L^2 / 2) / L, where the deflection is +inf under eq. 1. The
    deflection rises with Q, so bisection keeps the root bracketed.
    """
    from .deflection import tip_deflection

    y, L, p, R, t, E, w = np.broadcast_arrays(y, L, p, R, t, E, w)
    if (y < 0.0).any():
        bad = float(y[y < 0.0].flat[0])
        raise ValueError(
            f"deflection must be >= 0 with weight_per_length > 0 (a load against gravity is "
            f"not modelled), got {bad!r} m"
        )
    m_c = np.pi * p * R**3  # the hinge's root moment
    sag = 0.5 * w * L * L
    q_h = np.maximum((m_c - sag) / L, 0.0)
    with np.errstate(over="ignore", invalid="ignore"):
        q0 = y * 3.0 * np.pi * E * t * R**3 / L**3
    linear = q0 * L + sag <= 0.5 * m_c
    lo = np.maximum((0.5 * m_c - sag) / L, 0.0)
    hi = np.minimum(np.where(np.isfinite(q0), q0, np.inf), q_h)
    solve = ~linear & (hi > lo)
    out = np.where(linear, q0, hi)  # hi: the hinge's load for an infinite deflection
    if solve.any():
        a, b = lo[solve], hi[solve]
        args = (L[solve], p[solve], R[solve], t[solve], E[solve])
        target, ws = y[solve], w[solve]
        for _ in range(_BISECTIONS):
            mid = 0.5 * (a + b)
            above = tip_deflection(mid, *args, law=law, weight_per_length=ws) > target
            b = np.where(above, mid, b)
            a = np.where(above, a, mid)
        out[solve] = 0.5 * (a + b)
    return np.where(y == 0.0, 0.0, out)

"""Deflection of the clamped inflated cantilever under a tip load (seed eqs. 1–9).

x is measured from the tip, y is positive downward, and the root x = L is
clamped: y(L) = y'(L) = 0. With xi_L = Q L / (p R^3),

    y(0)     = Q L^3 / (3 pi E t R^3) h(xi_L)                    (tip deflection)
    slope(0) = Q L^2 / (2 pi E t R^3) g(xi_L)                    (tip slope)
    y(x)     = Q L^3 / (3 pi E t R^3) [h_L - r^3 h_x - 3/2 r (g_L - r^2 g_x)],  r = x / L

where h_x = h(r xi_L), g_x = g(r xi_L); see :mod:`.universal` for h and g.
The profile form follows from y(x) = integral_x^L (s - x) y''(s) ds.

Self-weight: every function here takes ``weight_per_length`` w (N/m, default 0).
With w > 0 the moment is M(x) = Q x + w x^2 / 2 and the curvature follows the
same local Comer law; see :mod:`.weight` for the equations and the numerics.
With w = 0 the result is exactly the weightless one above (the same code runs).
A tube with weight already sags unloaded, and a measured deflection is read
from that state: by default (``relative_to_unloaded=True``) the functions
return y(Q, w) - y(0, w); ``relative_to_unloaded=False`` gives the total.
"""

from __future__ import annotations

import numpy as np

from . import solvers
from . import universal as _universal_module
from . import weight as _weight
from ._validate import as_float, check_law, finite, nonnegative, positive
from .universal import (
    COLLAPSE_XI,
    HORNER,
    H,
    _law_index,
    _mode,
    deflection_factor,
    deflection_factor_limit,
    slope_factor,
)

__all__ = ["deflection_profile", "max_tip_deflection", "tip_deflection", "tip_slope"]

METHODS = ("fast", "quad", "ode", "poly5")


def _inputs(load, length, pressure, radius, thickness, modulus):
    return (
        finite("load", load, "N"),
        positive("length", length, "m"),
        positive("pressure", pressure, "Pa"),
        positive("radius", radius, "m"),
        positive("thickness", thickness, "m"),
        positive("modulus", modulus, "Pa"),
    )


def _tip(q, load, length, pressure, radius, thickness, modulus, law, method, weight, relative):
    check_law(law)
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    w = nonnegative("weight_per_length", weight, "N/m")
    if _weight.is_weightless(w):
        out = _tip_weightless(q, load, length, pressure, radius, thickness, modulus, law, method)
        return _weight.widen(out, w)
    if method != "fast":
        raise ValueError(
            f"method must be 'fast' when weight_per_length > 0, got {method!r}: the "
            "reference methods integrate the weightless universal functions"
        )
    Q, w, L, p, R, t, E = _weight.inputs(load, w, length, pressure, radius, thickness, modulus)
    weightless = w == 0.0
    out = _weight.tip_or_slope(
        q, np.where(weightless, np.abs(Q), Q), w, L, p, R, t, E, law, relative
    )
    if weightless.any():
        flat = _tip_weightless(q, Q, L, p, R, t, E, law, method)
        out = np.where(weightless, flat, out)
    return out


def _tip_weightless(q, load, length, pressure, radius, thickness, modulus, law, method):
    Q, L, p, R, t, E = _inputs(load, length, pressure, radius, thickness, modulus)
    kernels = _universal_module._numba  # None when numba is absent or disabled
    if method == "fast" and kernels is not None:
        il = _law_index(law)
        return kernels.tip(Q, L, p, R, t, E, HORNER[il, q], _mode(il, q), 3 if q == H else 2)
    # Overflow and 0 * inf (Q / E underflowing) only happen at or beyond collapse, or where
    # the deflection exceeds the float range: the result is inf there, as in the kernel.
    with np.errstate(over="ignore"):
        lr = L / R
        xi = (Q / p) * lr / (R * R)
    if method == "fast":
        f = (deflection_factor if q == H else slope_factor)(xi, law)
    else:
        f = solvers.universal(xi, law=law, method=method, quantity="h" if q == H else "g")
    with np.errstate(over="ignore", invalid="ignore"):
        if q == H:
            out = (Q / E) * lr**3 / (3.0 * np.pi * t) * f
        else:
            out = (Q / E) * lr**2 / (2.0 * np.pi * t * R) * f
    out = np.where(np.abs(xi) >= COLLAPSE_XI, np.copysign(np.inf, Q), out)
    return np.where(Q == 0.0, 0.0, out)


def tip_deflection(
    load,
    length,
    pressure,
    radius,
    thickness,
    modulus,
    *,
    law="comer",
    method="fast",
    weight_per_length=0.0,
    relative_to_unloaded=True,
) -> np.ndarray:
    """Tip deflection y(0) of the inflated cantilever, in m, positive downward.

    Parameters
    ----------
    load : array_like of float
        Tip load Q in N. A negative load mirrors the positive one.
    length : array_like of float
        Beam length L in m (L > 0), root to tip.
    pressure : array_like of float
        Gauge inflation pressure p in Pa (p > 0).
    radius : array_like of float
        Tube radius R in m (R > 0).
    thickness : array_like of float
        Wall thickness t in m (t > 0).
    modulus : array_like of float
        Effective Young's modulus E in Pa (E > 0). All six inputs broadcast.
    law : {"comer", "seed-eq8"}
        Curvature law: eq. 1 of the seed (default) or eqs. 8–9 as printed.
    method : {"fast", "quad", "ode", "poly5"}
        ``"fast"``: tabulated universal function (default, about 1e-15).
        ``"quad"``: adaptive quadrature reference. ``"ode"``: RK45 from root
        to tip, the seed's ode45 route. ``"poly5"``: the seed's 5th-order
        polynomial wrinkle angle. The last three loop in Python and need
        ``weight_per_length`` 0.
    weight_per_length : array_like of float
        Self-weight w in N/m (w >= 0, finite; default 0, the weightless tube):
        the wall and whatever the tube carries (an everted tube's tail). With
        w > 0 the load must be >= 0 (a load against gravity is not modelled).
    relative_to_unloaded : bool
        With w > 0: True (default) returns y(Q, w) - y(0, w), the deflection
        measured from the tube's unloaded, already sagging state; False returns
        the total y(Q, w) from the straight line of the root. No effect for w = 0.

    Returns
    -------
    numpy.ndarray of float64
        y(0) in m. ``+inf`` at and beyond collapse (|Q| L + w L^2 / 2 >= pi p R^3).

    Notes
    -----
    y(0) = Q L^3 / (3 pi E t R^3) h(Q L / (p R^3)); below wrinkling h = 1 and
    this is the classical Q L^3 / (3 E I) with I = pi R^3 t. With self-weight,
    y(0) = integral_0^L x kappa(x) dx with kappa = M c(M / p R^3) / (E t R^3) and
    M = Q x + w x^2 / 2 (see :mod:`.weight`); unwrinkled, it is the classical
    Q L^3 / (3 E I) + w L^4 / (8 E I).

    Examples
    --------
    >>> y = tip_deflection(0.1, 0.357, 10.34e3, 0.0127, 50.8e-6, 227e6)
    >>> round(float(y), 5)
    0.02046
    """
    return _tip(
        H,
        load,
        length,
        pressure,
        radius,
        thickness,
        modulus,
        law,
        method,
        weight_per_length,
        relative_to_unloaded,
    )


def tip_slope(
    load,
    length,
    pressure,
    radius,
    thickness,
    modulus,
    *,
    law="comer",
    method="fast",
    weight_per_length=0.0,
    relative_to_unloaded=True,
) -> np.ndarray:
    """Slope of the deflected beam at the tip, -dy/dx at x = 0 (dimensionless).

    Positive when the tip points downward (x runs from the tip to the root, so
    dy/dx itself is negative there). Arguments as in :func:`tip_deflection`;
    with ``relative_to_unloaded`` (default) and w > 0 it is the change of slope
    from the unloaded, sagging tube.

    Notes
    -----
    slope = Q L^2 / (2 pi E t R^3) g(Q L / (p R^3)). The seed's eq. 12 gives
    the tip rotation as eta_2 p^2 R^3 / (Q E t), the same quantity. With
    self-weight, slope = integral_0^L kappa(x) dx (classical unwrinkled:
    Q L^2 / (2 E I) + w L^3 / (6 E I)).
    """
    return _tip(
        1,
        load,
        length,
        pressure,
        radius,
        thickness,
        modulus,
        law,
        method,
        weight_per_length,
        relative_to_unloaded,
    )


def deflection_profile(
    position,
    load,
    length,
    pressure,
    radius,
    thickness,
    modulus,
    *,
    law="comer",
    weight_per_length=0.0,
    relative_to_unloaded=True,
) -> np.ndarray:
    """Deflection y(x) at distance ``position`` from the tip, in m, positive downward.

    Parameters
    ----------
    position : array_like of float
        Distance x from the tip in m, 0 <= x <= L. Broadcasts with the rest.
    load, length, pressure, radius, thickness, modulus, law
        As in :func:`tip_deflection`.
    weight_per_length, relative_to_unloaded
        As in :func:`tip_deflection`: with w > 0, y(x) = integral_x^L (s - x)
        kappa(s) ds under M = Q s + w s^2 / 2, by default less the unloaded sag.

    Returns
    -------
    numpy.ndarray of float64
        y(x); 0 at the root, the tip deflection at x = 0, ``+inf`` everywhere
        at and beyond collapse. Only the positions asked for are evaluated.
    """
    check_law(law)
    w = nonnegative("weight_per_length", weight_per_length, "N/m")
    x = finite("position", position, "m")
    if _weight.is_weightless(w):
        Q, L, p, R, t, E = _inputs(load, length, pressure, radius, thickness, modulus)
    else:
        Q, w, L, p, R, t, E = _weight.inputs(load, w, length, pressure, radius, thickness, modulus)
    _check_position(x, L)
    if _weight.is_weightless(w):
        return _weight.widen(_profile_weightless(x, Q, L, p, R, t, E, law), w)
    weightless = w == 0.0
    out = _weight.profile(
        x, np.where(weightless, np.abs(Q), Q), w, L, p, R, t, E, law, relative_to_unloaded
    )
    if weightless.any():
        out = np.where(weightless, _profile_weightless(x, Q, L, p, R, t, E, law), out)
    return out


def _check_position(x, L):
    if np.any((x < 0) | (x > L)):
        bad = np.broadcast_to(x, np.broadcast_shapes(x.shape, L.shape))
        lb = np.broadcast_to(L, bad.shape)
        i = np.flatnonzero((bad < 0) | (bad > lb))[0]
        raise ValueError(
            f"position must lie in [0, length] m, got {float(bad.flat[i])!r} "
            f"for length {float(lb.flat[i])!r} m"
        )


def _profile_weightless(x, Q, L, p, R, t, E, law):
    lr = L / R
    xil = (Q / p) * lr / (R * R)
    r = x / L
    hl, gl = deflection_factor(xil, law), slope_factor(xil, law)
    hx, gx = deflection_factor(r * xil, law), slope_factor(r * xil, law)
    collapsed = np.abs(xil) >= COLLAPSE_XI
    with np.errstate(invalid="ignore"):
        shape = np.where(collapsed, 0.0, hl - r**3 * hx - 1.5 * r * (gl - r * r * gx))
    y = (Q / E) * lr**3 / (3.0 * np.pi * t) * shape
    return np.where(collapsed, np.copysign(np.inf, Q), np.where(Q == 0.0, 0.0, y))


def max_tip_deflection(length, pressure, thickness, modulus, *, law="comer") -> np.ndarray:
    """Tip deflection as the load approaches collapse, p L^2 h(pi^-) / (3 E t), in m.

    ``length`` and ``pressure`` are the conditions at collapse, so this is the
    seed's "theoretical maximum displacement" of a load sweep (at Q_max), a
    length sweep (at L = L_max) or a pressure sweep (at p = p_min) alike.
    Under eq. 1 (``"comer"``) it is +inf: a hinge forms at the root. Under
    eqs. 8–9 as printed it is finite.
    """
    L = positive("length", length, "m")
    p = positive("pressure", pressure, "Pa")
    t = positive("thickness", thickness, "m")
    E = positive("modulus", modulus, "Pa")
    return as_float("h", deflection_factor_limit(law)) * p * L**2 / (3.0 * E * t)

"""The beam of the misspecified worlds, integrated from its moment-curvature law directly.

This is the physics of :mod:`.worlds`, written apart from :mod:`evertcal.forward`
so that data drawn from it are not the calibration model's own output. It
imports numpy alone (no evertcal module): a test loads it with the forward and
calibration layers made unimportable.

Moment-curvature law
--------------------
x is the distance from the tip, y is positive downward, the root x = L is
clamped (y(L) = y'(L) = 0), so the tip deflection is

    y(0) = integral_0^L x kappa(x) dx.

The bending moment of a tip load Q and a weight w per length is
M(x) = Q x + w x^2 / 2. With the wrinkling moment scale P = s p R^3 (s = 1 for the
seed's law; s > 1 moves wrinkling and the hinge up by s, as the model does for
straight tubes) and m = M / P, the curvature is (Comer and Levy 1963, the seed's
eq. 1 with Q x replaced by M)

    kappa = M / (E t R^3) * k(m) / pi,
    k = 1                                   for m <= pi / 2,
    k = 2 pi / (2 pi - 2 theta0 + sin 2 theta0)   (eq. 1, law ``"comer"``), or
    k = 2 pi / (2 pi - 2 theta0 + sin theta0)     (eqs. 8-9 as printed, ``"seed-eq8"``),

with theta0 from m = pi (2 pi - 2 theta0 + sin 2 theta0) / (4 [sin theta0 +
(pi - theta0) cos theta0]) (the seed's eq. 2).

Numerics (not those of :mod:`evertcal.forward`)
-----------------------------------------------
- theta0 is found by bisection in phi = pi - theta0 on the *distance to the
  hinge*, pi - m(phi) = pi (4 D - N) / (4 D) with N = 2 phi - sin 2 phi and
  D = sin phi - phi cos phi; near phi = 0 all three are evaluated by their
  Taylor series (4 D - N = 2 phi^5 / 15 + ...), so no digits are lost at the
  hinge, and the distance of each node to the hinge is formed from its distance
  to the root (M(L) - M(x) = (L - x)(Q + w (L + x) / 2)), not as pi - m.
- y = [Q L^3 / 3 + w L^4 / 8 + integral_{x_w}^L x M (k - 1) dx] / (pi E t R^3):
  the unwrinkled beam in closed form, plus the excess of the wrinkled part
  (x_w, where m = pi / 2). The excess is integrated by Gauss-Legendre in two
  pieces: on the onset half in v = sqrt(x - x_w) (k - 1 grows like
  (m - pi/2)^(3/2)), on the root half in u = log(L - x + eps), eps the distance
  to the hinge in length (k grows like (pi - m)^(-3/2) there, which u turns
  into exp(-u / 2) on composite panels).

A tube at or beyond its hinge (m(L) >= pi under eq. 1) has no finite
deflection: +inf is returned, as the model's own law gives.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["LAWS", "hinge_distance", "root_moment", "tip_deflection", "wrinkle_factor"]

LAWS = ("comer", "seed-eq8")
SERIES_PHI = 0.5  # below this phi, N, D and 4 D - N by their Taylor series (12 terms)
BISECTIONS = 64  # phi in (0, pi) to pi / 2^64 absolute
ONSET_NODES = 48
ROOT_PANELS, ROOT_NODES = 12, 24

_K = np.arange(1, 13)
_FACT = np.array([math.factorial(2 * k + 1) for k in _K], dtype=float)
_SIGN = np.where(_K % 2 == 1, 1.0, -1.0)
_C_N = _SIGN * 2.0 ** (2 * _K + 1) / _FACT  # 2 phi - sin 2 phi
_C_D = _SIGN * 2.0 * _K / _FACT  # sin phi - phi cos phi
_C_G = _SIGN * (8.0 * _K - 2.0 ** (2 * _K + 1)) / _FACT  # 4 D - N


def _series(coef: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """sum_k coef[k - 1] phi^(2k + 1), by Horner's rule in phi^2."""
    p2 = phi * phi
    acc = np.full_like(phi, coef[-1])
    for c in coef[-2::-1]:
        acc = acc * p2 + c
    return acc * phi * p2


def _n_d_gap(phi: np.ndarray):
    """N, D and 4 D - N at phi, by series below SERIES_PHI."""
    phi = np.asarray(phi, dtype=np.float64)
    small = phi < SERIES_PHI
    s = np.where(small, phi, SERIES_PHI)  # keep the series' argument small everywhere
    n_direct = 2 * phi - np.sin(2 * phi)
    d_direct = np.sin(phi) - phi * np.cos(phi)
    n = np.where(small, _series(_C_N, s), n_direct)
    d = np.where(small, _series(_C_D, s), d_direct)
    g = np.where(small, _series(_C_G, s), 4 * d_direct - n_direct)
    return n, d, g


def hinge_distance(phi) -> np.ndarray:
    """The distance pi - m(theta0) to the hinge at phi = pi - theta0 (seed eq. 2), exact near 0."""
    _, d, g = _n_d_gap(phi)
    return np.pi * g / (4 * d)


def _phi_of_gap(gap: np.ndarray) -> np.ndarray:
    """The angle phi in (0, pi) with hinge_distance(phi) = gap (0 < gap < pi / 2), by bisection."""
    lo = np.zeros_like(gap)
    hi = np.full_like(gap, np.pi)
    for _ in range(BISECTIONS):
        mid = 0.5 * (lo + hi)
        below = hinge_distance(mid) < gap  # the distance grows with phi
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    return 0.5 * (lo + hi)


def wrinkle_factor(gap, law: str = "comer") -> np.ndarray:
    """The factor k = pi kappa E t R^3 / M at ``gap`` = pi - m from the hinge; 1 unwrinkled."""
    if law not in LAWS:
        raise ValueError(f"law must be one of {LAWS}, got {law!r}")
    gap = np.asarray(gap, dtype=np.float64)
    wrinkled = gap < np.pi / 2
    phi = _phi_of_gap(np.clip(gap, 1e-300, np.pi / 2))
    n, _, _ = _n_d_gap(phi)
    den = n if law == "comer" else 2 * phi + np.sin(phi)
    with np.errstate(divide="ignore"):
        k = 2 * np.pi / den
    return np.where(wrinkled, k, 1.0)


def root_moment(load, length, weight=0.0):
    """M(L) = Q L + w L^2 / 2 in N m."""
    return np.asarray(load) * length + 0.5 * np.asarray(weight) * np.asarray(length) ** 2


def _excess(q, length, w, scale_moment, gap_root, law):
    """Integral over the wrinkled part of x M (k - 1) dx, in N m^3 (module docstring).

    Vectorized over 1-D arrays of wrinkled tubes below their hinge (0 < gap_root < pi/2).
    """
    col = (slice(None), None)
    # onset x_w: Q x + w x^2 / 2 = (pi / 2) P, in the stable root form
    half = 0.5 * np.pi * scale_moment
    x_w = 2 * half / (q + np.sqrt(q * q + 2 * w * half))
    x_mid = x_w + 0.5 * (length - x_w)

    def integrand(x, s):  # s = L - x, for the node's distance to the hinge
        moment = q[col] * x + 0.5 * w[col] * x * x
        gap = gap_root[col] + s * (q[col] + 0.5 * w[col] * (length[col] + x)) / scale_moment[col]
        return x * moment * (wrinkle_factor(gap, law) - 1.0)

    t, wt = np.polynomial.legendre.leggauss(ONSET_NODES)
    v_end = np.sqrt(x_mid - x_w)[col]
    v = 0.5 * v_end * (t + 1)
    x = x_w[col] + v * v
    onset = (0.5 * v_end * wt * integrand(x, length[col] - x) * 2 * v).sum(-1)
    # root half: s = L - x in [0, L - x_mid], u = log(s + eps), composite panels
    eps = np.maximum(gap_root * scale_moment / (q + w * length), 1e-300)
    u0, u1 = np.log(eps), np.log(length - x_mid + eps)
    t, wt = np.polynomial.legendre.leggauss(ROOT_NODES)
    width = (u1 - u0) / ROOT_PANELS
    left = u0[col] + width[col] * np.arange(ROOT_PANELS)  # (n, panels)
    u = (left[..., None] + 0.5 * width[:, None, None] * (t + 1)).reshape(len(q), -1)
    s = np.maximum(np.exp(u) - eps[col], 0.0)
    wts = np.tile(0.5 * wt, ROOT_PANELS) * width[col]
    root = (wts * integrand(length[col] - s, s) * (s + eps[col])).sum(-1)
    return onset + root


def _tip(q, length, pressure, radius, thickness, modulus, w, scale, law):
    """y(0) of 1-D arrays of tubes (module docstring); +inf at or beyond the hinge."""
    scale_moment = scale * pressure * radius**3
    gap_root = np.pi - root_moment(q, length, w) / scale_moment
    classical = q * length**3 / 3 + w * length**4 / 8
    wrinkled = (gap_root > 0) & (gap_root < np.pi / 2)
    excess = np.zeros_like(q)
    if wrinkled.any():
        i = np.flatnonzero(wrinkled)
        excess[i] = _excess(q[i], length[i], w[i], scale_moment[i], gap_root[i], law)
    y = (classical + excess) / (np.pi * modulus * thickness * radius**3)
    # at or beyond the hinge: collapsed (eqs. 8-9 too, as the model has it)
    return np.where(gap_root > 0, y, np.inf)


def tip_deflection(
    load,
    length,
    pressure,
    radius,
    thickness,
    modulus,
    *,
    weight=0.0,
    scale=1.0,
    law: str = "comer",
    relative_to_unloaded: bool = True,
) -> np.ndarray:
    """Tip deflection in m of the clamped tube under a tip load and its own weight.

    Parameters
    ----------
    load : array_like of float
        Tip load Q in N (Q >= 0).
    length, pressure, radius, thickness, modulus : array_like of float
        L (m), gauge pressure p (Pa), R (m), wall t (m), effective modulus E (Pa);
        all > 0.
    weight : array_like of float
        Self-weight w in N/m (>= 0).
    scale : array_like of float
        Wrinkling scale s (> 0): wrinkling and the hinge at s times the seed's moments.
    law : {"comer", "seed-eq8"}
        Curvature law (module docstring).
    relative_to_unloaded : bool
        Return y(Q, w) - y(0, w), the deflection read from the tube's own unloaded sag
        (default); else the total.

    Returns
    -------
    numpy.ndarray
        y(0) in m, broadcast over the inputs; +inf at or beyond the hinge (eq. 1).
    """
    names = ("load", "length", "pressure", "radius", "thickness", "modulus", "weight", "scale")
    arrays = np.broadcast_arrays(
        *(
            np.asarray(v, dtype=np.float64)
            for v in (load, length, pressure, radius, thickness, modulus, weight, scale)
        )
    )
    for name, arr in zip(names, arrays, strict=True):
        low_ok = arr >= 0 if name in ("load", "weight") else arr > 0
        bad = ~(np.isfinite(arr) & low_ok)
        if bad.any():
            rel = ">= 0" if name in ("load", "weight") else "> 0"
            raise ValueError(f"{name} must be finite and {rel} (SI), got {arr[bad].flat[0]!r}")
    if law not in LAWS:
        raise ValueError(f"law must be one of {LAWS}, got {law!r}")
    shape = arrays[0].shape
    q, length, p, r, t, e, w, s = (a.ravel() for a in arrays)
    y = _tip(q, length, p, r, t, e, w, s, law)
    if relative_to_unloaded and (w > 0).any():
        sag = _tip(np.zeros_like(q), length, p, r, t, e, w, s, law)
        with np.errstate(invalid="ignore"):  # inf - finite stays inf
            y = np.where(np.isfinite(y), y - sag, y)
    return y.reshape(shape)

"""Self-weight: the inflated cantilever under a tip load Q and its own weight w per length.

x is measured from the tip, y is positive downward, the root x = L is clamped.
The bending moment is (w in N/m, the weight of everything the tube carries)

    M(x) = Q x + w x^2 / 2.

The Comer moment-curvature law is local (seed eq. 1 with Q x replaced by M):

    kappa(x) = M c(M / (p R^3)) / (E t R^3),

with c = 1/pi unwrinkled and c = 2 / (2 pi - 2 theta0 + sin 2 theta0) once
wrinkled, theta0 from xi = M / (p R^3) by the wrinkle relation (seed eq. 2).
So any moment distribution integrates with it, and with y(L) = y'(L) = 0

    y(0)     = integral_0^L x kappa dx,   slope(0) = integral_0^L kappa dx,
    y(x0)    = integral_x0^L (x - x0) kappa dx.

The tube collapses when the largest moment, the root moment Q L + w L^2 / 2,
reaches pi p R^3 (seed eq. 7 with the weight's moment added).

Nondimensional form
-------------------
With r = x / L, A = Q L / (p R^3), B = w L^2 / (2 p R^3) the moment is
m(r) = M / (p R^3) = A r + B r^2, the root is at xi_L = A + B, and

    y(0)   = p L^2 / (E t) * integral_0^1 r m c(m) dr,
    slope  = p L   / (E t) * integral_0^1   m c(m) dr.

Split c = 1/pi + (c - 1/pi). The first part is the classical beam and
integrates in closed form: y(0) = Q L^3 / (3 E I) + w L^4 / (8 E I) with
I = pi R^3 t, slope = Q L^2 / (2 E I) + w L^3 / (6 E I). The second part, N,
vanishes where the wall is unwrinkled (m <= pi/2). With Q >= 0 and w >= 0, m
increases along the tube, so in the variable xi = m it is

    N = integral_{pi/2}^{xi_L} xi (c(xi) - 1/pi) phi(xi) dxi,
    phi = r r'   (deflection),   phi = r'   (slope),   phi = (r - r0) r'   (profile),

with r(xi) = 2 xi / (A + D), r'(xi) = 1 / D, D = sqrt(A^2 + 4 B xi). phi is
analytic on the wrinkled range (its one branch point is at xi = -A^2 / (4B) <= 0).

Numerics
--------
c is singular at xi = pi: (c - 1/pi) grows like (pi - xi)^(-3/2) under eq. 1.
That part is carried exactly by the tabulated universal functions of
:mod:`.universal`, whose moments are I_1 = xi^2 (g - 1) / (2 pi) and
I_2 = xi^3 (h - 1) / (3 pi) (nonlinear parts of int s^k c ds). Write
phi = phi(pi) + phi'(pi) (xi - pi) + rho(xi); then

    N = phi(pi) dI_1 + phi'(pi) (dI_2 - pi dI_1) + integral xi (c - 1/pi) rho dxi,

where rho = O((pi - xi)^2) makes the last integrand O(pi - xi)^(1/2) at
worst, and analytic in v = sqrt(pi - xi). It is integrated by 8-point
Gauss-Legendre on each side of xi = 3 pi / 4: in u = sqrt(xi - pi/2) on the
onset side (absorbing the square root of wrinkling onset) and in v on the
collapse side, with c read from the same Chebyshev tables at the node's u or v
directly (no round trip through xi, so no digits are lost near collapse).
For Q = 0 or w = 0 the deflection's phi is linear in xi and rho = 0 exactly.

Accuracy (tests/forward/test_weight.py, against an mpmath quadrature written in
the test): 1e-10 relative or better wherever xi_L is not within a few ulps
of pi. Near collapse the result inherits the tables' conditioning,
xi_L / (2 (pi - xi_L)) eps relative per ulp of xi_L, as the weightless model does.

The unloaded, already sagging state
-----------------------------------
A tube with weight sags before any tip load is applied, and a deflection
measured under a tip load is read from that sagging state. The functions of
:mod:`.deflection` therefore return y(Q, w) - y(0, w) by default
(``relative_to_unloaded=True``) and the total y(Q, w) with
``relative_to_unloaded=False``. The difference is formed as
Q L^3 / (3 E I) + N(A, B) - N(0, B), so the classical parts cancel exactly; N(0, B)
is nonzero only when the unloaded tube is itself wrinkled at the root
(w L^2 / 2 > pi p R^3 / 2), and there a small load's difference loses
log10(N(0, B) / difference) digits. Under w alone the tip deflection is exactly
w L^4 / (8 E I) g(B) (phi is constant, so N = dI_1 / (2 B)).

The weight per length is the caller's: for an everted tube it is the wall and
the tail carried inside it (see ``datasets``).

Limits
------
A tip load against gravity (Q < 0 with w > 0) reverses the moment along the
tube; it is not modelled here and raises ValueError.
"""

from __future__ import annotations

import numpy as np

from . import _tables
from . import universal as _universal_module
from ._validate import check_law, finite, nonnegative, positive
from .universal import (
    COLLAPSE_XI,
    HORNER,
    NPIECES,
    PC,
    PI_HI,
    PI_LO,
    U_SCALE,
    V_SCALE,
    WRINKLE_XI,
    XI_SPLIT,
    G,
    H,
    _law_index,
    _mode,
    _universal,
)

__all__ = ["nonlinear_part", "self_weight_tip_deflection"]

# Gauss-Legendre orders on each side of xi = 3 pi / 4, from a convergence study against
# 60-node sums over (A, B) in the wrinkled triangle: the worst error relative to the total
# was 1.4e-12 with (8, 8), 4.9e-12 with (8, 6), 2e-11 with (7, 7), 1.7e-10 with (8, 5).
NODES_U, NODES_V = 8, 6
GL_U = np.polynomial.legendre.leggauss(NODES_U)
GL_V = np.polynomial.legendre.leggauss(NODES_V)
SPLIT_UV = float(np.sqrt(np.pi / 4))
"""u = sqrt(xi - pi/2) and v = sqrt(pi - xi) both equal sqrt(pi/4) at XI_SPLIT."""
KINDS = ("tip", "slope", "profile")
U_FULL = 0.5 * SPLIT_UV * (1.0 + GL_U[0])
"""Onset-side nodes when that side is the whole interval [0, sqrt(pi/4)] (xi_L > 3 pi / 4)."""
CHUNK = 1 << 16
"""Elements per block of the numpy path, so its (block, node) temporaries stay small."""


# The remainder integral is at most about 1 % of the total, so the curvature it needs is
# the tables' Chebyshev series truncated: at degree 10 on the onset side and 8 on the
# collapse side the dropped coefficients sum to <= 4.4e-13 relative (both laws, every piece).
DEGREE_U, DEGREE_V = 10, 8


def _truncated(law: str, side: str, degree: int) -> np.ndarray:
    """Monomial coefficients [k, piece] of the pi c table truncated at ``degree``."""
    pieces = _tables.TABLES[f"{law}:pc_{side}"]
    return np.stack(
        [np.polynomial.chebyshev.cheb2poly(np.asarray(c[: degree + 1])) for c in pieces], axis=1
    )


PC_U = tuple(_truncated(law, "u", DEGREE_U) for law in ("comer", "seed-eq8"))
PC_V = tuple(_truncated(law, "v", DEGREE_V) for law in ("comer", "seed-eq8"))


def _pc_minus_one(w: np.ndarray, law: int, near: bool) -> np.ndarray:
    """Pi c - 1 at u = w (onset side) or v = w (collapse side), from the truncated tables."""
    s = w * (V_SCALE if near else U_SCALE)
    i = np.minimum(s.astype(np.intp), NPIECES - 1)
    t = 2.0 * (s - i) - 1.0
    coef = (PC_V if near else PC_U)[law]
    acc = coef[-1, i]
    for k in range(coef.shape[0] - 2, -1, -1):
        acc = acc * t + coef[k, i]
    if not near:
        return acc - 1.0
    return (acc / w**3 if _mode(law, PC) == 2 else acc / w) - 1.0


PCM1_U_FULL = np.stack([_pc_minus_one(U_FULL, il, near=False) for il in range(2)])
"""Pi c - 1 at U_FULL for each law, computed once: the compiled path reads it."""


def _phi(xi, A, B, r0, kind: str):
    """(phi, D, r) at xi; see the module docstring."""
    D = np.sqrt(A * A + 4.0 * B * xi)
    r = 2.0 * xi / (A + D)
    if kind == "tip":
        return r / D, D, r
    if kind == "slope":
        return 1.0 / D, D, r
    return (r - r0) / D, D, r


def _moments(xi: np.ndarray, law: str):
    """Nonlinear moments I_1, I_2 of pi c - 1 from 0 to xi (0 at and below pi/2)."""
    h = _universal(xi, law, H)
    g = _universal(xi, law, G)
    return (g - 1.0) * xi * xi / (2.0 * np.pi), (h - 1.0) * xi**3 / (3.0 * np.pi)


def _nonlinear_block(A, B, r0, xil, xia, kind: str, law: str) -> np.ndarray:
    il = _law_index(law)
    fp, D, r = _phi(np.pi, A, B, r0, kind)
    d3 = D**3
    ds = -2.0 * B / d3  # d(1/D)/dxi
    dt = 1.0 / (D * D) - 2.0 * B * r / d3  # d(r/D)/dxi
    dp = {"tip": dt, "slope": ds, "profile": dt - r0 * ds}[kind]
    i1b, i2b = _moments(xil, law)
    i1a, i2a = _moments(xia, law)
    di1, di2 = i1b - i1a, i2b - i2a
    total = fp * di1 + dp * (di2 - np.pi * di1)
    x, wgt = GL_U
    # onset side, u from u_a to min(u_L, sqrt(pi/4))
    ua = np.sqrt(np.clip(xia - WRINKLE_XI, 0.0, None))
    ub = np.sqrt(np.clip(np.minimum(xil, XI_SPLIT) - WRINKLE_XI, 0.0, None))
    half = 0.5 * np.maximum(ub - ua, 0.0)
    u = (ua + half)[:, None] + half[:, None] * x
    xi = WRINKLE_XI + u * u
    ph = _phi(xi, A[:, None], B[:, None], r0[:, None], kind)[0]
    rho = ph - fp[:, None] + dp[:, None] * (np.pi - xi)
    f = xi * _pc_minus_one(u, il, near=False) * rho * (2.0 * u)
    total = total + half * (f @ wgt) / np.pi
    # collapse side, v from v_L to min(v_a, sqrt(pi/4))
    near = xil > XI_SPLIT
    vb = np.sqrt(np.where(near, (PI_HI - xil) + PI_LO, SPLIT_UV**2))
    va = np.sqrt(np.clip((PI_HI - np.maximum(xia, XI_SPLIT)) + PI_LO, 0.0, SPLIT_UV**2))
    half = 0.5 * np.maximum(va - vb, 0.0)
    x, wgt = GL_V
    v = (vb + half)[:, None] + half[:, None] * x
    xi = PI_HI - v * v
    ph = _phi(xi, A[:, None], B[:, None], r0[:, None], kind)[0]
    rho = ph - fp[:, None] + dp[:, None] * (v * v)
    with np.errstate(divide="ignore", invalid="ignore"):  # blocks with no collapse side
        f = xi * _pc_minus_one(v, il, near=True) * rho * (2.0 * v)
        seg = np.where(half > 0, half * (f @ wgt) / np.pi, 0.0)
    return total + seg


def nonlinear_part(A, B, *, kind: str = "tip", r0=0.0, law: str = "comer") -> np.ndarray:
    """The wrinkled-wall part N of the dimensionless integrals (module docstring).

    Parameters
    ----------
    A, B : array_like of float
        A = Q L / (p R^3) >= 0 and B = w L^2 / (2 p R^3) >= 0, with A + B < pi.
    kind : {"tip", "slope", "profile"}
        Which integral: int r m (c - 1/pi) dr, int m (c - 1/pi) dr, or
        int_r0^1 (r - r0) m (c - 1/pi) dr.
    r0 : array_like of float
        x0 / L in [0, 1], for ``kind="profile"`` only.
    law : {"comer", "seed-eq8"}

    Returns
    -------
    numpy.ndarray of float64
        N; 0 where the wall is unwrinkled over the range.
    """
    check_law(law)
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    A, B, r0 = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in (A, B, r0)))
    shape = A.shape
    A, B, r0 = (np.ascontiguousarray(v).reshape(-1) for v in (A, B, r0))
    xil = A + B
    xia = A * r0 + B * r0 * r0 if kind == "profile" else np.zeros_like(A)
    xia = np.maximum(xia, WRINKLE_XI)
    out = np.zeros_like(A)
    todo = np.flatnonzero((xil > xia) & (xil < COLLAPSE_XI))
    for s in range(0, todo.size, CHUNK):
        j = todo[s : s + CHUNK]
        out[j] = _nonlinear_block(A[j], B[j], r0[j], xil[j], xia[j], kind, law)
    return out.reshape(shape)


def self_weight_tip_deflection(
    weight_per_length, length, pressure, radius, thickness, modulus, *, law="comer"
) -> np.ndarray:
    """Tip sag of the unloaded tube under its own weight, y(0, w), in m.

    Parameters
    ----------
    weight_per_length : array_like of float
        w in N/m (w >= 0): the weight of the wall and of whatever the tube
        carries (an everted tube's tail), per unit length.
    length, pressure, radius, thickness, modulus : array_like of float
        L in m, gauge p in Pa, R in m, t in m, E in Pa, all > 0. All broadcast.
    law : {"comer", "seed-eq8"}

    Returns
    -------
    numpy.ndarray of float64
        w L^4 / (8 E I) g(w L^2 / (2 p R^3)) with I = pi R^3 t; +inf where
        w L^2 / 2 >= pi p R^3 (the tube collapses under its own weight).

    Notes
    -----
    Under w alone phi = r r' = 1 / (2 B) is constant, so the wrinkled part is
    dI_1 / (2 B) exactly and the sag is the classical w L^4 / (8 E I) times the
    universal slope factor g at B = w L^2 / (2 p R^3).

    Examples
    --------
    >>> y = self_weight_tip_deflection(0.07, 0.357, 10.34e3, 0.0127, 50.8e-6, 227e6)
    >>> round(float(y) * 1e3, 4)
    1.9153
    """
    check_law(law)
    w = nonnegative("weight_per_length", weight_per_length, "N/m")
    L = positive("length", length, "m")
    p = positive("pressure", pressure, "Pa")
    R = positive("radius", radius, "m")
    t = positive("thickness", thickness, "m")
    E = positive("modulus", modulus, "Pa")
    lr = L / R
    B = 0.5 * (w / p) * lr * lr / R
    g = _universal(B, law, G)
    with np.errstate(over="ignore", invalid="ignore"):
        y = (w / E) * lr**3 * L / (8.0 * np.pi * t) * g
    return np.where(B >= COLLAPSE_XI, np.inf, np.where(w == 0.0, 0.0, y))


# --------------------------------------------------------------------------- public glue


def inputs(load, weight_per_length, length, pressure, radius, thickness, modulus):
    """Validated (Q, w, L, p, R, t, E) for the weighted functions."""
    Q = finite("load", load, "N")
    w = nonnegative("weight_per_length", weight_per_length, "N/m")
    check_load_sign(Q, w)
    return (
        Q,
        w,
        positive("length", length, "m"),
        positive("pressure", pressure, "Pa"),
        positive("radius", radius, "m"),
        positive("thickness", thickness, "m"),
        positive("modulus", modulus, "Pa"),
    )


def check_load_sign(Q: np.ndarray, w: np.ndarray) -> None:
    """Q must be >= 0 wherever w > 0 (a load against gravity is not modelled)."""
    if Q.size == 0 or Q.min() >= 0:  # one reduction on the common path
        return
    bad = (Q < 0) & (w > 0)
    if bad.any():
        q = np.broadcast_to(Q, bad.shape)[bad].flat[0]
        raise ValueError(
            f"load must be >= 0 N where weight_per_length > 0, got {float(q)!r}: a tip "
            "load against gravity reverses the moment along the tube and is not modelled"
        )


def widen(out: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``out`` broadcast against the shape of ``w`` (the weightless path ignores w's shape)."""
    if w.ndim == 0 or out.shape == np.broadcast_shapes(out.shape, w.shape):
        return out
    return np.array(np.broadcast_to(out, np.broadcast_shapes(out.shape, w.shape)))


def is_weightless(w: np.ndarray) -> bool:
    """True when every w is 0: the caller takes today's tip-load-only path unchanged."""
    return not np.any(w)


def tip_or_slope(q: int, Q, w, L, p, R, t, E, law: str, relative: bool) -> np.ndarray:
    """Weighted tip deflection (q = H) or tip slope (q = G) over broadcast inputs."""
    kernels = _universal_module._numba
    il = _law_index(law)
    if kernels is not None:
        return kernels.weighted_tip(
            Q,
            w,
            L,
            p,
            R,
            t,
            E,
            HORNER[il, H],
            HORNER[il, G],
            PC_U[il],
            PC_V[il],
            _mode(il, H),
            _mode(il, PC),
            *GL_U,
            *GL_V,
            PCM1_U_FULL[il],
            q == H,
            relative,
        )
    Q, w, L, p, R, t, E = np.broadcast_arrays(Q, w, L, p, R, t, E)
    lr = L / R
    A = (Q / p) * lr / (R * R)
    B = 0.5 * (w / p) * lr * lr / R
    kind = "tip" if q == H else "slope"
    n = nonlinear_part(A, B, kind=kind, law=law)
    if relative:
        if kind == "tip":
            n0 = np.where(B > WRINKLE_XI, (_universal(B, law, G) - 1.0) * B / (4.0 * np.pi), 0.0)
        else:
            n0 = nonlinear_part(np.zeros_like(A), B, kind=kind, law=law)
        lin = A / (3.0 * np.pi) if kind == "tip" else A / (2.0 * np.pi)
        n = n - n0
    else:
        lin = (A / 3.0 + B / 4.0) / np.pi if kind == "tip" else (A / 2.0 + B / 3.0) / np.pi
    scale = (p / E) * L / t * (L if kind == "tip" else 1.0)
    with np.errstate(over="ignore", invalid="ignore"):
        out = scale * (lin + n)
    out = np.where(A + B >= COLLAPSE_XI, np.inf, out)
    return np.where((Q == 0.0) & relative, 0.0, out)


def profile(x, Q, w, L, p, R, t, E, law: str, relative: bool) -> np.ndarray:
    """Weighted deflection y(x0) at x0 = ``x`` from the tip (see :func:`deflection_profile`)."""
    x, Q, w, L, p, R, t, E = np.broadcast_arrays(x, Q, w, L, p, R, t, E)
    lr = L / R
    A = (Q / p) * lr / (R * R)
    B = 0.5 * (w / p) * lr * lr / R
    r0 = x / L
    one = 1.0 - r0
    lin_q = A * one * one * (2.0 + r0) / (6.0 * np.pi)
    lin_w = B * one * one * (3.0 + r0 * (2.0 + r0)) / (12.0 * np.pi)
    n = nonlinear_part(A, B, kind="profile", r0=r0, law=law)
    if relative:
        n = n - nonlinear_part(np.zeros_like(A), B, kind="profile", r0=r0, law=law)
        lin = lin_q
    else:
        lin = lin_q + lin_w
    with np.errstate(over="ignore", invalid="ignore"):
        out = (p / E) * L * L / t * (lin + n)
    out = np.where(A + B >= COLLAPSE_XI, np.inf, out)
    return np.where((Q == 0.0) & relative, 0.0, out)

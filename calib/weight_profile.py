"""The self-weight Op's kernel for a marker's deflection along the tube.

:class:`evertcal.calib.weight_ops.WeightedTipOp` with ``quantity="profile"`` runs
:func:`_profile_loop`; the tip's F, the integrals' Taylor split and the quadrature
nodes are those of :mod:`evertcal.calib.weight_ops`, whose docstring gives the
construction this module extends to a marker's span.

The marker's deflection (``quantity="profile"``)
-----------------------------------------------
A marker at x0 = r0 L from the tip (the model's and :func:`evertcal.forward.
deflection_profile`'s convention: x from the tip, r0 = 0 the tip, r0 = 1 the root),
read from the sagging state, is

    y(x0; Q, w) - y(x0; 0, w) = p L^2 / (E t) * P(A, B, r0),
    P = A (1 - r0)^2 (2 + r0) / (6 pi) + N_p(A, B, r0) - N_p(0, B, r0),
    N_p = integral_r0^1 (r - r0) kappa(A r + B r^2) dr = integral (r - r0) / D kappa(m) dm

over the wrinkled part m in (xi_a, xi_L), xi_a = max(A r0 + B r0^2, pi/2) (the first
term is the classical beam's integral_r0^1 (r - r0) A r dr / pi). Differentiating
under the integral (r0 is fixed) and by parts as for the tip, where the lower end adds
nothing (kappa(pi/2) = 0, or r = r0 there):

    dN_p/dA = (1 - r0) kappa(xi_L) / (A + 2B) - integral kappa (phi_2 - r0 phi_1) dm,
    dN_p/dB = (1 - r0) kappa(xi_L) / (A + 2B) - integral kappa (phi_3 - r0 phi_2) dm,

phi_0 = d(1/D)/dm = -2 B / D^3. The integrals use the tip's Taylor split at m = pi
with the moments taken between xi_a and xi_L, and the same 8 + 6 nodes on the part of
each side that (xi_a, xi_L) covers. The weight (r - r0) / D is formed at each node, not
as a difference of the tip's and the slope's integrals, which would lose digits for a
marker near the root. N_p(0, B, r0) (the sag's wrinkled part) has no closed form in
the tables (it is a half-integer moment) and is the same integrals at A = 0. Where
w = 0 P and dP/dA are the weightless model's profile, from the same tables:

    P(A, 0, r0) = A / (3 pi) (h(A) - r0^3 h(A r0) - 3/2 r0 (g(A) - r0^2 g(A r0))),

dP/dA from d(A h)/dA = 3 pi c - 2 h and d(A g)/dA = 2 pi c - g at A and A r0. The
gradient wrt r0 is not implemented (r0 is data: a marker's measured position); r0 is
not checked inside a sampler and must lie in [0, 1].

Accuracy (tests/calib/test_weight_profile_op.py): against an mpmath quadrature in r,
1e-11 relative or better (worst 1e-11 at r0 = 0.6 with the sag itself wrinkled,
B = 2.2; 5e-12 elsewhere) for r0 up to 0.95 and root moments A + B up to 3.1;
against the forward model's numpy path, 3e-16 of the tip deflection. Near the root a
marker is small, and its relative error grows as the forward model's does; at w = 0
the closed form above, as today's model, loses eps / (1 - r0)^2 relative there.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .weight_ops import (
    _HALF_PI,
    _LO,
    _OPTS,
    _PI,
    _SPLIT,
    _SPLIT_UV,
    _dphi,
    _eval,
    _phi,
    _table_u,
    _table_v,
)

__all__: list[str] = []


@numba.njit(inline="always", **_OPTS)
def _profile_phis(xi, A, B, r0):
    """((r - r0) / D, phi_2 - r0 phi_1, phi_3 - r0 phi_2) at m = xi: the profile's weights."""
    D = math.sqrt(A * A + 4.0 * B * xi)
    r = 2.0 * xi / (A + D)
    p1 = _phi(1, r, B, D)
    p2 = _phi(2, r, B, D)
    return (r - r0) / D, p2 - r0 * p1, _phi(3, r, B, D) - r0 * p2


@numba.njit(**_OPTS)
def _profile_integrals(
    A, B, r0, coef_h, coef_g, coef_pc, mode_hg, mode_pc, pc_u, pc_v, ux, uw, vx, vw, pcu
):
    """(N_p, K_1, K_2, (1 - r0) kappa(xi_L) / (A + 2B)) of a marker at r0 (module docstring).

    Over m in (xi_a, xi_L), xi_a = max(A r0 + B r0^2, pi/2); the caller ensures xi_a < xi_L.
    """
    xil = A + B
    xia = max(A * r0 + B * r0 * r0, _HALF_PI)
    # Taylor data of the three weights at m = pi
    D = math.sqrt(A * A + 4.0 * B * math.pi)
    r = 2.0 * math.pi / (A + D)
    fp0 = (r - r0) / D
    dp0 = _phi(1, r, B, D) - r0 * _phi(0, r, B, D)
    fp1 = _phi(2, r, B, D) - r0 * _phi(1, r, B, D)
    dp1 = _dphi(2, r, B, D) - r0 * _dphi(1, r, B, D)
    fp2 = _phi(3, r, B, D) - r0 * _phi(2, r, B, D)
    dp2 = _dphi(3, r, B, D) - r0 * _dphi(2, r, B, D)
    h = _eval(xil, coef_h, mode_hg, 1.0, math.inf)
    g = _eval(xil, coef_g, mode_hg, 1.0, math.inf)
    pc = _eval(xil, coef_pc, mode_pc, 1.0, math.inf)
    ha = _eval(xia, coef_h, mode_hg, 1.0, math.inf)
    ga = _eval(xia, coef_g, mode_hg, 1.0, math.inf)
    i1 = ((g - 1.0) * xil * xil - (ga - 1.0) * xia * xia) / (2.0 * math.pi)
    i2 = ((h - 1.0) * xil * xil * xil - (ha - 1.0) * xia * xia * xia) / (3.0 * math.pi)
    j0 = fp0 * i1 + dp0 * (i2 - math.pi * i1)
    j1 = fp1 * i1 + dp1 * (i2 - math.pi * i1)
    j2 = fp2 * i1 + dp2 * (i2 - math.pi * i1)
    # onset side: u from sqrt(xi_a - pi/2) to sqrt(min(xi_L, 3 pi / 4) - pi/2)
    ua = math.sqrt(xia - _HALF_PI)
    ub = _SPLIT_UV if xil > _SPLIT else math.sqrt(xil - _HALF_PI)
    if ub > ua:
        fixed = ua == 0.0 and xil > _SPLIT  # the full interval: pi c - 1 at its nodes given
        half = 0.5 * (ub - ua)
        a0 = a1 = a2 = 0.0
        for j in range(ux.shape[0]):
            u = ua + half + half * ux[j]
            xi = _HALF_PI + u * u
            q0, q1, q2 = _profile_phis(xi, A, B, r0)
            pcm1 = pcu[j] if fixed else _table_u(u, pc_u) - 1.0
            k = uw[j] * xi * pcm1 * (2.0 * u)
            s = math.pi - xi
            a0 += k * (q0 - fp0 + dp0 * s)
            a1 += k * (q1 - fp1 + dp1 * s)
            a2 += k * (q2 - fp2 + dp2 * s)
        j0 += half * a0 / math.pi
        j1 += half * a1 / math.pi
        j2 += half * a2 / math.pi
    # collapse side: v from sqrt(pi - xi_L) to sqrt(pi - max(xi_a, 3 pi / 4))
    if xil > _SPLIT:
        vb = math.sqrt((_PI - xil) + _LO)
        va = _SPLIT_UV if xia <= _SPLIT else math.sqrt((_PI - xia) + _LO)
        if va > vb:
            half = 0.5 * (va - vb)
            a0 = a1 = a2 = 0.0
            for j in range(vx.shape[0]):
                v = vb + half + half * vx[j]
                v2 = v * v
                xi = _PI - v2
                tv = _table_v(v, pc_v)
                q0, q1, q2 = _profile_phis(xi, A, B, r0)
                fv = 2.0 * (tv - v2 * v) / v2 if mode_pc == 2 else 2.0 * (tv - v)
                k = vw[j] * xi * fv
                a0 += k * (q0 - fp0 + dp0 * v2)
                a1 += k * (q1 - fp1 + dp1 * v2)
                a2 += k * (q2 - fp2 + dp2 * v2)
            j0 += half * a0 / math.pi
            j1 += half * a1 / math.pi
            j2 += half * a2 / math.pi
    return j0, j1, j2, (1.0 - r0) * xil * (pc - 1.0) / math.pi / (A + 2.0 * B)


@numba.njit(**_OPTS)
def _profile_point(
    A, B, r0, coef_h, coef_g, coef_pc, mode_hg, mode_pc, pc_u, pc_v, ux, uw, vx, vw, pcu
):
    """(P, dP/dA, dP/dB) of a marker at r0 in [0, 1], A, B >= 0, A + B < pi (docstring)."""
    one = 1.0 - r0
    lin = one * one * (2.0 + r0) / (6.0 * math.pi)
    f = A * lin
    fa = lin
    fb = 0.0
    xil = A + B
    if xil > max(A * r0 + B * r0 * r0, _HALF_PI):  # part of the marker's span is wrinkled
        j0, j1, j2, kl = _profile_integrals(
            A, B, r0, coef_h, coef_g, coef_pc, mode_hg, mode_pc, pc_u, pc_v, ux, uw, vx, vw, pcu
        )
        f += j0
        fa += kl - j1
        fb += kl - j2
    if B == 0.0:  # the weightless model's profile, from the same tables
        ax = A * r0
        hl = _eval(A, coef_h, mode_hg, 1.0, math.inf)
        gl = _eval(A, coef_g, mode_hg, 1.0, math.inf)
        pcl = _eval(A, coef_pc, mode_pc, 1.0, math.inf)
        hx = _eval(ax, coef_h, mode_hg, 1.0, math.inf)
        gx = _eval(ax, coef_g, mode_hg, 1.0, math.inf)
        pcx = _eval(ax, coef_pc, mode_pc, 1.0, math.inf)
        r3 = r0 * r0 * r0
        f = A / (3.0 * math.pi) * (hl - r3 * hx - 1.5 * r0 * (gl - r0 * r0 * gx))
        fa = ((3.0 * pcl - 2.0 * hl) - r3 * (3.0 * pcx - 2.0 * hx)) / (3.0 * math.pi) - r0 * (
            (2.0 * pcl - gl) - r0 * r0 * (2.0 * pcx - gx)
        ) / (2.0 * math.pi)
    if B > max(B * r0 * r0, _HALF_PI):  # the sag's wrinkled part N_p(0, B, r0), subtracted
        s0, _, s2, sl = _profile_integrals(
            0.0, B, r0, coef_h, coef_g, coef_pc, mode_hg, mode_pc, pc_u, pc_v, ux, uw, vx, vw, pcu
        )
        f -= s0
        fb -= sl - s2
    if A == 0.0:
        f = 0.0
    return f, fa, fb


# cached on disk only under the installed module name, as the tip's loop
@numba.njit(cache=__name__ == "evertcal.calib.weight_profile", **_OPTS)
def _profile_loop(
    a, b, c, coef_h, coef_g, coef_pc, mode_hg, mode_pc, pc_u, pc_v, ux, uw, vx, vw, pcu
):
    """(P, dP/dA, dP/dB) over flat arrays ``a``, ``b``, ``c`` = r0 of one length."""
    size = a.shape[0]
    f = np.empty(size)
    fa = np.empty(size)
    fb = np.empty(size)
    for j in range(size):
        x, y, r0 = a[j], b[j], c[j]
        if math.isnan(x) or math.isnan(y) or math.isnan(r0):
            f[j] = fa[j] = fb[j] = math.nan
        elif x + y >= _PI:
            f[j] = fa[j] = fb[j] = math.inf
        else:
            f[j], fa[j], fb[j] = _profile_point(
                x, y, r0, coef_h, coef_g, coef_pc, mode_hg, mode_pc, pc_u, pc_v, ux, uw, vx, vw,
                pcu,
            )  # fmt: skip
    return f, fa, fb

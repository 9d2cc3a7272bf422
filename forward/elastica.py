"""Large rotation: the inflated cantilever as an elastica with the Comer moment-curvature law.

Geometry and unknowns
---------------------
s is the arc length from the tip (s = 0) to the clamped root (s = L), theta(s) the
angle of the tangent below the horizontal, X(s) the horizontal distance from the
tip to the section at s. A vertical dead load Q hangs at the tip. The section at s
carries the moment of the load about it, whose arm is the *deformed* horizontal
distance X(s):

    M(s) = Q X(s),   dX/ds = cos theta,   so  dM/ds = Q cos theta.

The Comer law is local, so the curvature follows from the moment alone
(seed eq. 1 with Q x replaced by M):

    -dtheta/ds = kappa(M) = M c(m) / (E t R^3),   m = M / (p R^3),

c = 1/pi unwrinkled (m <= pi/2), c = 2 / (2 pi - 2 theta0 + sin 2 theta0) once
wrinkled, theta0(m) from the wrinkle relation (seed eq. 2). The root is clamped,
theta(L) = 0, and the wall is taken inextensible (no axial or shear strain).

The axial component of the load
-------------------------------
The resultant on a section is the vertical Q. Along the tangent it has the
component Q sin theta, a tension on the section (it pulls the outboard part
away). Comer and Levy's wrinkling criterion counts the axial membrane force,
p pi R^2 from the pressure on the end cap, so a tension T would raise the
wrinkling and collapse moments by the factor 1 + T / (p pi R^2). It is left out
here, for two reasons. (i) At the root, where the moment is largest and collapse
is decided, theta = 0 exactly, so T = 0 and the collapse criterion
M(L) = pi p R^3 is untouched. (ii) Elsewhere T / (p pi R^2) = (Q L / (p R^3))
(R / L) sin(theta) / pi <= (R / L) sin(theta), the same order as the beam theory's
own neglect of the section's size against its length (3.6 % sin(theta) at the
seed's R / L = 0.036), and it only acts where the wall is wrinkled, which is near
the root, where theta is small. Keeping it would add R / L as a third
dimensionless group for an effect below the model's own error.

A first integral
----------------
Divide the two equations: cos(theta) dtheta = -kappa(M) dM / Q. With
kappa = (p / (E t)) m c(m) and K(m) = integral_0^m mu c(mu) dmu = m^2 g(m) / (2 pi)
(g the universal slope factor of :mod:`.universal`), and theta = 0 at the root,

    sin theta(m) = lambda (K(m_L) - K(m)),   lambda = p^2 R^3 / (Q E t),        (1)

with m_L = Q X(L) / (p R^3) the root moment ratio. The length fixes m_L: with
A = Q L / (p R^3) (the small-rotation root moment ratio, xi_L) and
ds = dm (p R^3 / Q) / cos theta,

    A = integral_0^m_L dm / cos theta(m).                                        (2)

The problem has two dimensionless groups only: the load ratio A and the
slenderness-stiffness group beta = p L / (E t), with lambda = beta / A. Given
m_L, every output is a quadrature of (1):

    y_tip / L      = (1 / A) integral_0^m_L tan theta dm         (vertical tip deflection),
    delta / L      = (1 / A) integral_0^m_L (sec theta - 1) dm   (horizontal shortening,
                                                                  L - X(L) = L (1 - m_L / A)),
    sin theta_tip  = lambda K(m_L)                               (tip angle),
    s(m) / L       = (1 / A) integral_0^m sec theta dm,
    y(s) / L       = (1 / A) integral_m^m_L tan theta dm         (profile).

Small rotation
--------------
With theta small, sec theta = 1 + S^2 / 2, tan theta = S + S^3 / 2 (S = sin theta),
so (2) gives m_L = A - (1/2) integral_0^A S_0^2 dm + O(lambda^4), S_0 = lambda
(K(A) - K(m)), and with J(A) = integral_0^A (K(A) - K(m)) dm = A^3 h(A) / (3 pi)

    y_tip / y_small = 1 - lambda^2 C(A) + O(lambda^4),
    C(A) = [ A^2 c(A) integral_0^A (K(A) - K)^2 dm - integral_0^A (K(A) - K)^3 dm ] / (2 J(A)).

The first term is the shortened moment arm, the second the difference between
the arc's tan and sin; y_small is :func:`.deflection.tip_deflection`. Unwrinkled
(c = 1/pi) C = (4 / 35) A^4 / pi^2, so y / y_small = 1 - (16 / 35) theta_tip^2: the
elastica deflects less than the small-rotation beam, and the ratio tends to 1 as
Q -> 0.

Near and beyond the small-rotation collapse load Q_max = pi p R^3 / L
---------------------------------------------------------------------
Under eq. 1 (law ``"comer"``) c grows like (pi - m)^(-3/2) near collapse, so
K(m) -> infinity like K_0 (pi - m)^(-1/2) as m -> pi. Equation (1) at the tip needs
lambda K(m_L) = sin theta_tip <= 1, so

    pi - m_L >= (K_0 beta / A)^2 > 0   for every finite load.

The root moment never reaches pi p R^3: the wrinkled root turns like a hinge whose
rotation grows without bound as its moment nears pi p R^3, the tube beyond it
swings down, its arm X(L) shortens, and the load the tip can carry with the root
moment just below pi p R^3 grows as Q = m_L p R^3 / X(L). So the elastica under eq. 1
predicts:

* no limit point: equation (2) has one root m_L in (0, min(A, pi)) for every A
  (its right side increases with m_L from 0 to +infinity at lambda K(m_L) = 1), and
  the tip deflection increases with the load (dy/dQ > 0) for every Q;
* at Q = Q_max a finite deflection, and beyond it a steep but finite rise; the
  width of the transition is set by beta (large beta, a soft or slender tube,
  smears it; beta -> 0 recovers the small-rotation hinge);
* a root kink only in the limit Q -> infinity, where theta_tip -> pi/2 and
  y_tip -> L (the tube hangs from its root).

So the geometrically exact model has no collapse of its own: collapse remains the
collapse law's event, a root moment Q X(L) reaching f pi p R^3 (the returned
``root_moment_ratio`` is Q X(L) / (pi p R^3)). Held loads above Q_max, as the seed's
straight tubes show, are then possible without any scaling of the wrinkling law.

Under the printed eqs. 8-9 (law ``"seed-eq8"``) c grows only like (pi - m)^(-1/2),
K(pi) is finite, and the root can reach pi p R^3 at a finite load with a finite
deflection: a limit of the moment at the root, beyond which the functions return
+inf (the tube collapsed), as the small-rotation model does.

Numerics
--------
Equation (2) is solved by Newton's method, safeguarded by bisection, in
z = logit(sin theta_tip), so that both sin theta_tip (small loads) and
1 - sin theta_tip (a tube near vertical, where (2) depends on it only through a
logarithm) keep full relative precision; m_L = K^-1(sin theta_tip / lambda) by Newton
in the tables' variables, and 1 - S = (1 - sin theta_tip) + lambda K(m) is formed
without cancellation. The root is bracketed by m_L <= min(A, pi) (sec >= 1 in (2)).
Its derivative is dR/dsigma = 1 / (lambda K'(m_L)) + integral S sec^3 theta dm,
K' = m c. The residual is written m_L - A + integral (sec - 1) dm, exact as Q -> 0, and
the deflection as 1 - integral (sec - tan) dm / A once it exceeds L / 2, which keeps
its digits as the tube hangs. Where 1 - sin theta_tip underflows (loads of order
10^4 Q_max on a soft tube) the hanging limit is returned, and below
1 - sin theta_tip = 5e-7 the derivatives are those of that limit.
The quadratures are Gauss-Legendre in pieces: in m on the unwrinkled part (graded
geometrically towards the tip when theta_tip is close to pi/2), in
u = sqrt(m - pi/2) on the wrinkling-onset side and v = sqrt(pi - m) on the collapse
side (the variables of the tables in :mod:`.universal`, which absorb the square-root
branch points), graded geometrically towards the root in v, where K varies on the
scale v_L = sqrt(pi - m_L). K is read from the slope-factor table at the node's u or
v directly. Below theta_tip ~ 1e-7 (relative correction < 1e-14) the small-rotation
results are returned.

Derivatives, for calibration: with R(m_L, A, lambda) = m_L + I_0 - A = 0,
I_0 = integral (sec - 1) dm, I_1 = integral tan dm, dS/dm_L = lambda K'(m_L) and
dS/dlambda = S / lambda (no endpoint terms: sec - 1 and tan vanish at the root),

    dR/dm_L = 1 + lambda K' J_1,  dR/dlambda = J_2 / lambda,
    dI_1/dm_L = lambda K' J_0,   dI_1/dlambda = J_1 / lambda,
    J_k = integral S^k sec^3 theta dm,

and y / L = I_1 / A with lambda = beta / A give d(y/L)/dA and d(y/L)/dbeta by the
implicit function theorem, from the same quadrature nodes.

Self-weight (``weight_per_length`` w > 0) is solved by :mod:`.elastica_weight`: with a
distributed load dM/ds = (Q + w s) cos theta and the first integral (1) is lost, so the
equations are integrated in the moment ratio from the root and the root moment found by
false position. ``elastica_tip`` and ``elastica_profile`` take ``weight_per_length``
(default 0: exactly the solver above) and ``relative_to_unloaded`` (default True: the
deflection under the tip load is measured from the unloaded, already sagging tube,
y(Q, w) - y(0, w), as in :mod:`.deflection`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from . import universal as _universal_module
from ._validate import check_law, finite, nonnegative, positive
from .universal import (
    HORNER,
    NPIECES,
    PC,
    PI_HI,
    PI_LO,
    U_SCALE,
    V_SCALE,
    XI_SPLIT,
    G,
    _law_index,
    _mode,
)

__all__ = ["Elastica", "elastica_dimensionless", "elastica_profile", "elastica_tip"]

_DEG = HORNER.shape[2] - 1
_HALF_PI = 0.5 * PI_HI
_TWO_PI = 2.0 * math.pi
N_M, N_U, N_V = 16, 12, 10
GL_M_X, GL_M_W = np.polynomial.legendre.leggauss(N_M)
GL_U_X, GL_U_W = np.polynomial.legendre.leggauss(N_U)
GL_V_X, GL_V_W = np.polynomial.legendre.leggauss(N_V)
SMALL_ANGLE = 1e-7
"""Below this tip angle the O(theta^2) correction is < 1e-14: the small-rotation result."""
MAX_ITER = 200
EPS_HANGING = 5e-7
"""1 - sin theta_tip below which the derivatives are those of the hanging limit."""
Z_VERTICAL = 690.0
"""logit(sin theta_tip) beyond which 1 - sin theta_tip underflows: the hanging limit."""


def _identity(fn):
    return fn


if _universal_module._numba is not None:
    import numba

    # cache only under the installed name (see _numba_kernels: a module name is pickled)
    _opts = {
        "cache": __name__ == "evertcal.forward.elastica",
        "error_model": "numpy",
        "nogil": True,
    }
    _jit = numba.njit(**_opts)
    _jit_parallel = numba.njit(parallel=True, **_opts)
    _prange = numba.prange
else:  # the same code runs as plain Python, one element at a time
    _jit = _jit_parallel = _identity
    _prange = range


@_jit
def _horner(coef, col, s):
    i = min(int(s), NPIECES - 1)
    t = 2.0 * (s - i) - 1.0
    acc = coef[_DEG, col + i]
    for k in range(_DEG - 1, -1, -1):
        acc = acc * t + coef[k, col + i]
    return acc


@_jit
def _k_u(u, cg):
    """K(m) at u = sqrt(m - pi/2) on the onset side: m^2 g / (2 pi)."""
    m = _HALF_PI + u * u
    g = max(_horner(cg, 0, u * U_SCALE), 1.0)
    return m * m * g / _TWO_PI


@_jit
def _k_v(v, cg, gmode):
    """K(m) at v = sqrt(pi - m) on the collapse side."""
    m = (PI_HI - v * v) + PI_LO
    acc = _horner(cg, NPIECES, v * V_SCALE)
    g = acc / v if gmode == 0 else acc
    return m * m * max(g, 1.0) / _TWO_PI


@_jit
def _k_and_c(m, cg, cp, gmode, pmode):
    """(K(m), c(m)) at a moment ratio m in [0, pi)."""
    if m <= _HALF_PI:
        return m * m / _TWO_PI, 1.0 / math.pi
    if m < XI_SPLIT:
        u = math.sqrt((m - _HALF_PI) - 0.5 * PI_LO)
        pc = max(_horner(cp, 0, u * U_SCALE), 1.0)
        return _k_u(u, cg), pc / math.pi
    v = math.sqrt((PI_HI - m) + PI_LO)
    if v == 0.0:
        return (math.inf, math.inf) if gmode == 0 else (_k_v(0.0, cg, gmode), math.inf)
    acc = _horner(cp, NPIECES, v * V_SCALE)
    pc = acc / (v * v * v) if pmode == 2 else acc / v
    return _k_v(v, cg, gmode), max(pc, 1.0) / math.pi


@_jit
def _add(out, k, kl, lam, eps1, wdm):
    """Accumulate sec - 1, tan, S sec^3, S^2 sec^3, sec^3, sec - tan at a node; False if sin >= 1.

    S = lambda (K_L - k) and 1 - S = eps1 + lambda k, eps1 = 1 - sin theta_tip given
    to full relative precision (the tube near vertical needs it).
    """
    s = lam * (kl - k)
    if s < 0.0:
        s = 0.0
    oms = min(eps1 + lam * k, 1.0)
    one = oms * (1.0 + s)
    if one <= 0.0:
        return False
    c = math.sqrt(one)
    sec3 = 1.0 / (one * c)
    out[0] += wdm * s * s / (c * (1.0 + c))
    out[1] += wdm * s / c
    out[2] += wdm * s * sec3
    out[3] += wdm * s * s * sec3
    out[4] += wdm * sec3
    out[5] += wdm * math.sqrt(oms / (1.0 + s))  # sec - tan, bounded as theta -> pi/2
    return True


@_jit
def _piece_m(out, a, b, kl, lam, eps1):
    half, mid = 0.5 * (b - a), 0.5 * (b + a)
    x, w = GL_M_X, GL_M_W
    for j in range(N_M):
        m = mid + half * x[j]
        if not _add(out, m * m / _TWO_PI, kl, lam, eps1, half * w[j]):
            return False
    return True


@_jit
def _piece_u(out, a, b, kl, lam, eps1, cg):
    half, mid = 0.5 * (b - a), 0.5 * (b + a)
    x, w = GL_U_X, GL_U_W
    for j in range(N_U):
        u = mid + half * x[j]
        if not _add(out, _k_u(u, cg), kl, lam, eps1, half * w[j] * 2.0 * u):
            return False
    return True


@_jit
def _piece_v(out, a, b, kl, lam, eps1, cg, gmode):
    half, mid = 0.5 * (b - a), 0.5 * (b + a)
    x, w = GL_V_X, GL_V_W
    for j in range(N_V):
        v = mid + half * x[j]
        if not _add(out, _k_v(v, cg, gmode), kl, lam, eps1, half * w[j] * 2.0 * v):
            return False
    return True


@_jit
def _integrals(out, mb, kl, lam, eps1, cg, gmode):
    """Integrals over [0, mb] of the five sums of :func:`_add` into ``out``; False if infeasible.

    ``kl`` is K(m_L), ``lam`` lambda, ``eps1`` = 1 - lambda K(m_L); the pieces are those
    of the module docstring.
    """
    for i in range(6):
        out[i] = 0.0
    # unwrinkled part, graded towards the tip when 1 - sin theta_tip is small
    b = min(mb, _HALF_PI)
    if eps1 <= 0.0:
        return False
    me = math.sqrt(_TWO_PI * eps1 / lam)
    a = 0.0
    if me < 0.25 * b:
        if not _piece_m(out, 0.0, me, kl, lam, eps1):
            return False
        a = me
        while 2.0 * a < b:
            if not _piece_m(out, a, 2.0 * a, kl, lam, eps1):
                return False
            a = 2.0 * a
    if not _piece_m(out, a, b, kl, lam, eps1):
        return False
    if mb <= _HALF_PI:
        return True
    # onset side in u
    ub = math.sqrt((min(mb, XI_SPLIT) - _HALF_PI) - 0.5 * PI_LO)
    if not _piece_u(out, 0.0, ub, kl, lam, eps1, cg):
        return False
    if mb <= XI_SPLIT:
        return True
    # collapse side in v, graded towards v(mb)
    va = math.sqrt((PI_HI - XI_SPLIT) + PI_LO)
    vb = math.sqrt(max((PI_HI - mb) + PI_LO, 0.0))
    if gmode == 0 and vb > 0.0:
        while 2.0 * vb < va:
            if not _piece_v(out, vb, 2.0 * vb, kl, lam, eps1, cg, gmode):
                return False
            vb = 2.0 * vb
    return _piece_v(out, vb, va, kl, lam, eps1, cg, gmode)


@_jit
def _k_inverse(target, cg, cp, gmode, pmode):
    """M with K(m) = target by safeguarded Newton (in u or v, the tables' variables).

    Returns -1 where target >= K(pi) (finite under seed-eq8 only).
    """
    k_half = math.pi / 8.0  # K(pi/2) = (pi/2)^2 / (2 pi)
    if target <= k_half:
        return math.sqrt(_TWO_PI * target)
    us = math.sqrt(0.5 * PI_HI - 0.5 * PI_LO)  # u = v = sqrt(pi/4) at XI_SPLIT
    k_split = _k_u(us, cg)
    if target < k_split:
        lo, hi = 0.0, us
        u = us * math.sqrt((target - k_half) / (k_split - k_half))
        for _ in range(MAX_ITER):
            m = _HALF_PI + u * u
            k, c = _k_and_c(m, cg, cp, gmode, pmode)
            f = k - target
            if f > 0.0:
                hi = u
            else:
                lo = u
            d = m * c * 2.0 * u
            step = f / d if d > 0.0 else 0.0
            new = u - step
            if not (lo < new < hi):
                new = 0.5 * (lo + hi)
            if abs(new - u) <= 2e-16 * us:
                u = new
                break
            u = new
        return _HALF_PI + u * u
    if gmode != 0 and target >= _k_v(0.0, cg, gmode):
        return -1.0
    # collapse side: 1 / K is nearly linear in v (K ~ K_0 / v under eq. 1)
    lo, hi = 0.0, us
    v = us * k_split / target
    for _ in range(MAX_ITER):
        m = (PI_HI - v * v) + PI_LO
        k, c = _k_and_c(m, cg, cp, gmode, pmode)
        f = 1.0 / k - 1.0 / target
        if f > 0.0:  # K too small: the root is at a smaller v (nearer collapse)
            hi = v
        else:
            lo = v
        d = 2.0 * v * m * c / (k * k)
        step = f / d if d > 0.0 else 0.0
        new = v - step
        if not (lo < new < hi):
            new = 0.5 * (lo + hi)
        if abs(new - v) <= 2e-16 * v:
            v = new
            break
        v = new
    return (PI_HI - v * v) + PI_LO


@_jit
def _solve(A, beta, cg, cp, gmode, pmode, out):
    """Solve (2) at (A, beta) into ``out``.

    out = (m_L, y/L, sin theta_tip, delta/L, iterations, d(y/L)/dA, d(y/L)/dbeta), the
    derivatives by implicit differentiation (module docstring). The unknown is
    z = logit(sin theta_tip), so that both sin theta_tip and 1 - sin theta_tip keep full
    relative precision (a tube near vertical, or barely loaded); m_L = K^-1(sin / lambda).

    Returns False where the root reaches collapse first (law seed-eq8 only).
    """
    lam = beta / A
    work = np.zeros(6)
    mcap = min(A, PI_HI)  # m_L <= A: sec >= 1 in (2)
    kcap, _ = _k_and_c(mcap, cg, cp, gmode, pmode)
    if gmode != 0 and A >= PI_HI:
        # seed-eq8: K(pi) is finite; if the arm at m_L = pi is still too short, collapsed
        kpi = _k_v(0.0, cg, gmode)
        if lam * kpi < 1.0:
            ok = _integrals(work, PI_HI, kpi, lam, 1.0 - lam * kpi, cg, gmode)
            if ok and PI_HI - A + work[0] < 0.0:
                return False
    smax = lam * kcap
    zlo, zhi = -math.inf, math.inf
    if smax < 1.0:
        zhi = math.log(smax) - math.log1p(-smax)
    s0 = min(smax, 0.999)
    z = math.log(s0) - math.log1p(-s0)
    it = 0
    m = mcap
    vertical = False
    sig, eps1, kl = s0, 1.0 - s0, s0 / lam
    for it in range(MAX_ITER):  # noqa: B007
        if z > 0.0:
            e = math.exp(-z)
            sig, eps1 = 1.0 / (1.0 + e), e / (1.0 + e)
        else:
            e = math.exp(z)
            sig, eps1 = e / (1.0 + e), 1.0 / (1.0 + e)
        kl = sig / lam
        m = _k_inverse(kl, cg, cp, gmode, pmode)
        if mcap < m <= mcap * (1.0 + 1e-12):  # K^-1(K(m_cap)) rounded past m_cap
            m = mcap
        ok = 0.0 <= m <= mcap and _integrals(work, m, kl, lam, eps1, cg, gmode)
        if not ok:  # beyond the bound m_L <= min(A, pi): sin theta_tip too large
            zhi = z
            z = 0.5 * (zlo + zhi) if zlo > -math.inf else z - 2.0
            continue
        r = m - A + work[0]
        if r > 0.0:
            zhi = z
        else:
            zlo = z
        _, cl = _k_and_c(m, cg, cp, gmode, pmode)
        drds = 1.0 / (lam * m * cl) + work[2]  # dm_L / dsigma + dI0 / dsigma
        step = r / (drds * sig * eps1)
        if abs(r) <= 1e-15 * A or abs(step) <= 1e-15 or zhi - zlo <= 1e-15 * (1.0 + abs(z)):
            break
        if r < 0.0 and z >= Z_VERTICAL:
            # 1 - sin theta_tip below 1e-300: the tube hangs vertically to double precision
            vertical = True
            break
        new = z - step
        if not (zlo <= new <= zhi):
            if zlo > -math.inf and zhi < math.inf:
                new = 0.5 * (zlo + zhi)
            elif zhi < math.inf:
                new = zhi - 2.0
            else:
                new = zlo + 2.0
        z = min(new, Z_VERTICAL)
    _, cl = _k_and_c(m, cg, cp, gmode, pmode)
    # y / L = I1 / A = 1 - integral (sec - tan) dm / A (A = integral sec dm): the second
    # form keeps its digits when the tube hangs (I1 -> A); likewise the shortening
    defl = work[1] / A if work[1] <= 0.5 * A else 1.0 - work[5] / A
    out[0] = m
    out[1] = defl
    out[2] = sig
    out[3] = work[0] / A if work[0] <= 0.5 * A else 1.0 - m / A
    out[4] = it + 1
    if vertical or eps1 < EPS_HANGING:
        # hanging from the root (theta_tip within 1e-3 rad of vertical): the implicit
        # derivatives cancel between terms ~ 1 / (1 - sin theta_tip); use the limit
        # y / L = 1 - D / A with D = integral (sec - tan) dm held fixed
        out[5] = work[5] / (A * A)
        out[6] = 0.0
        return True
    # implicit differentiation of R = m + I0 - A = 0 with lambda = beta / A
    lk = lam * m * cl  # lambda K'(m_L)
    r_m = 1.0 + lk * work[2]  # dR/dm
    r_lam = work[3] / lam  # dR/dlambda
    i1_m = lk * work[4]  # dI1/dm
    i1_lam = work[2] / lam  # dI1/dlambda
    dm_db = -(r_lam / A) / r_m
    dm_da = (1.0 + r_lam * lam / A) / r_m
    out[5] = -work[1] / (A * A) + (i1_m * dm_da - i1_lam * lam / A) / A
    out[6] = (i1_m * dm_db + i1_lam / A) / A
    return True


@_jit_parallel
def _solve_many(A, beta, cg, cp, gmode, pmode, out):
    for j in _prange(A.shape[0]):
        row = np.empty(7)
        if _solve(A[j], beta[j], cg, cp, gmode, pmode, row):
            for k in range(7):
                out[j, k] = row[k]
        else:
            for k in range(7):
                out[j, k] = math.inf
            out[j, 0] = PI_HI
            out[j, 2] = math.nan
            out[j, 4] = 0.0


def _coefs(law: str):
    il = _law_index(law)
    return HORNER[il, G], HORNER[il, PC], _mode(il, G), _mode(il, PC)


def elastica_dimensionless(load_ratio, beta, *, law: str = "comer") -> dict:
    """Solve the elastica in its two dimensionless groups (module docstring, eqs. 1-2).

    Parameters
    ----------
    load_ratio : array_like of float
        A = Q L / (p R^3) > 0 (finite), the small-rotation root moment ratio xi_L.
    beta : array_like of float
        beta = p L / (E t) > 0 (finite), the slenderness-stiffness group. Broadcasts
        with ``load_ratio``.
    law : {"comer", "seed-eq8"}

    Returns
    -------
    dict of numpy.ndarray
        ``root_moment`` m_L = Q X(L) / (p R^3); ``deflection`` y_tip / L;
        ``sin_tip_angle`` sin theta_tip; ``shortening`` (L - X(L)) / L;
        ``iterations`` of the Newton-bisection solve; ``deflection_d_load_ratio`` and
        ``deflection_d_beta``, the partial derivatives of y_tip / L (implicit
        differentiation of eq. 2, module docstring). Under ``"seed-eq8"``, where the
        root reaches collapse first, m_L = pi, the deflection and shortening are +inf,
        the tip angle's sine is NaN and iterations 0. The solve is run at every
        element, also at loads so small that :func:`elastica_tip` returns the
        small-rotation value instead.
    """
    check_law(law)
    a = positive("load_ratio", load_ratio, "(dimensionless, Q L / (p R^3))")
    b = positive("beta", beta, "(dimensionless, p L / (E t))")
    a, b = np.broadcast_arrays(a, b)
    shape = a.shape
    fa = np.ascontiguousarray(a, dtype=np.float64).reshape(-1)
    fb = np.ascontiguousarray(b, dtype=np.float64).reshape(-1)
    out = np.empty((fa.size, 7))
    cg, cp, gmode, pmode = _coefs(law)
    _solve_many(fa, fb, cg, cp, gmode, pmode, out)
    keys = (
        "root_moment",
        "deflection",
        "sin_tip_angle",
        "shortening",
        "iterations",
        "deflection_d_load_ratio",
        "deflection_d_beta",
    )
    return {k: out[:, i].reshape(shape) for i, k in enumerate(keys)}


class Elastica(NamedTuple):
    """The elastica's outputs, each a float64 array of the broadcast input shape."""

    tip_deflection: np.ndarray
    """Vertical tip deflection below the root's height, m (positive down for Q > 0)."""
    horizontal_shortening: np.ndarray
    """L - X(L), m: how much nearer the root the tip has moved horizontally (>= 0)."""
    tip_angle: np.ndarray
    """Theta at the tip, rad, in [0, pi/2) (sign of Q)."""
    tip_slope: np.ndarray
    """Tan theta at the tip, -dy/dX (the small-rotation ``tip_slope``'s counterpart)."""
    root_moment_ratio: np.ndarray
    """Q X(L) / (pi p R^3): the root moment as a fraction of the collapse moment."""


def _inputs(load, length, pressure, radius, thickness, modulus):
    return np.broadcast_arrays(
        finite("load", load, "N"),
        positive("length", length, "m"),
        positive("pressure", pressure, "Pa"),
        positive("radius", radius, "m"),
        positive("thickness", thickness, "m"),
        positive("modulus", modulus, "Pa"),
    )


def elastica_tip(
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
) -> Elastica:
    """Tip deflection, shortening and tip angle of the inflated cantilever at large rotation.

    Parameters
    ----------
    load : array_like of float
        Tip load Q in N (finite); a negative load mirrors the positive one.
    length : array_like of float
        Undeformed length L in m (L > 0), the arc length root to tip.
    pressure, radius, thickness, modulus : array_like of float
        Gauge pressure p in Pa, radius R in m, wall thickness t in m, effective modulus
        E in Pa, each > 0 and finite. All six inputs broadcast.
    law : {"comer", "seed-eq8"}
        The curvature law, as in :func:`.deflection.tip_deflection`.
    weight_per_length : array_like of float
        Self-weight w in N/m (w >= 0, finite; default 0, the weightless tube, exactly
        today's solver). With w > 0 the load must be >= 0 there, and the elastica with
        self-weight of :mod:`.elastica_weight` is solved. Broadcasts with the rest.
    relative_to_unloaded : bool
        With w > 0: True (default) returns the tip deflection, horizontal shortening,
        tip angle and tip slope as changes from the unloaded, already sagging tube
        (y(Q, w) - y(0, w), as :func:`.deflection.tip_deflection`); False the totals.
        ``root_moment_ratio`` is always the total. No effect for w = 0.

    Returns
    -------
    Elastica
        Named arrays ``tip_deflection`` (m), ``horizontal_shortening`` (m),
        ``tip_angle`` (rad), ``tip_slope`` (tan of the angle) and ``root_moment_ratio``
        Q X(L) / (pi p R^3). Under eq. 1 every value is finite for every load (the
        root moment stays below pi p R^3, module docstring); under ``"seed-eq8"`` a
        load whose root moment reaches pi p R^3 gives +inf deflection and shortening,
        tip angle pi/2 and root moment ratio 1.

    Notes
    -----
    With A = Q L / (p R^3), beta = p L / (E t) and lambda = beta / A, the root moment
    ratio m_L solves A = int_0^m_L dm / cos theta with sin theta = lambda (K(m_L) - K(m)),
    K(m) = m^2 g(m) / (2 pi); then y_tip = (L / A) int_0^m_L tan theta dm,
    L - X(L) = (L / A) int_0^m_L (sec theta - 1) dm and sin theta_tip = lambda K(m_L).
    As Q -> 0 the results tend to :func:`.deflection.tip_deflection` and
    :func:`.deflection.tip_slope` with relative correction -lambda^2 C(A) (module
    docstring).

    Examples
    --------
    >>> e = elastica_tip(0.1, 0.357, 10.34e3, 0.0127, 50.8e-6, 227e6)
    >>> round(float(e.tip_deflection), 5)
    0.02039
    """
    check_law(law)
    w = nonnegative("weight_per_length", weight_per_length, "N/m")
    if np.any(w):
        return _weighted_tip(
            load, w, length, pressure, radius, thickness, modulus, law, bool(relative_to_unloaded)
        )
    Q, L, p, R, t, E = _inputs(load, length, pressure, radius, thickness, modulus)
    if w.ndim and np.broadcast_shapes(Q.shape, w.shape) != Q.shape:
        Q, L, p, R, t, E, _ = np.broadcast_arrays(Q, L, p, R, t, E, w)
    shape = Q.shape
    lr = L / R
    with np.errstate(over="ignore", under="ignore"):
        A = np.abs(Q / p) * lr / (R * R)
        beta = (p / E) * (L / t)
    # small rotation: the small-rotation slope Q L^2 / (2 pi E t R^3) g = beta A g / (2 pi)
    from .deflection import tip_deflection, tip_slope

    small_y = tip_deflection(np.abs(Q), L, p, R, t, E, law=law)
    small_s = tip_slope(np.abs(Q), L, p, R, t, E, law=law)
    big = (small_s >= SMALL_ANGLE) & (A > 0.0)
    y = np.where(big, 0.0, small_y)
    short = np.zeros(shape)
    ang = np.where(big, 0.0, small_s)
    mroot = np.where(big, 0.0, A)
    if big.any():
        sol = elastica_dimensionless(A[big], beta[big], law=law)
        collapsed = ~np.isfinite(sol["deflection"])
        y[big] = np.where(collapsed, np.inf, sol["deflection"] * L[big])
        short[big] = np.where(collapsed, np.inf, sol["shortening"] * L[big])
        ang[big] = np.where(collapsed, 0.5 * np.pi, np.arcsin(np.minimum(sol["sin_tip_angle"], 1)))
        mroot[big] = sol["root_moment"]
    sign = np.sign(Q)
    with np.errstate(over="ignore"):
        slope = np.where(ang >= 0.5 * np.pi, np.inf, np.tan(ang))
    return Elastica(
        tip_deflection=sign * y,
        horizontal_shortening=np.where(Q == 0.0, 0.0, short),
        tip_angle=sign * ang,
        tip_slope=sign * slope,
        root_moment_ratio=sign * mroot / np.pi,
    )


def _check_position(s, L):
    if np.any((s < 0) | (s > L)):
        i = np.flatnonzero((s < 0) | (s > L))[0]
        raise ValueError(
            f"position must lie in [0, length] m, got {float(s.flat[i])!r} "
            f"for length {float(L.flat[i])!r} m"
        )


def _weighted_tip(load, w, length, pressure, radius, thickness, modulus, law, relative):
    """Some w > 0: :mod:`.elastica_weight`, and today's solver where w = 0 (any load sign)."""
    from . import elastica_weight
    from .weight import inputs

    Q, w, L, p, R, t, E = np.broadcast_arrays(
        *inputs(load, w, length, pressure, radius, thickness, modulus)
    )
    out = elastica_weight.weighted_tip(np.abs(Q), w, L, p, R, t, E, law, relative)
    zero = w == 0
    if zero.any():
        today = elastica_tip(Q[zero], L[zero], p[zero], R[zero], t[zero], E[zero], law=law)
        for field, value in zip(out, today, strict=True):
            field[zero] = value
    return out


def elastica_profile(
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
) -> tuple[np.ndarray, np.ndarray]:
    """The deformed shape at arc length ``position`` from the tip: (X from the root, y).

    Parameters
    ----------
    position : array_like of float
        Arc length s from the tip in m, 0 <= s <= L (the undeformed distance, where a
        marker painted on the tube sits). Broadcasts with the rest.
    load, length, pressure, radius, thickness, modulus, law
        As in :func:`elastica_tip`.
    weight_per_length, relative_to_unloaded
        As in :func:`elastica_tip`; with w > 0 and ``relative_to_unloaded`` the
        deflection is y(s; Q, w) - y(s; 0, w) at the same material point, and the
        horizontal distance is the loaded tube's.

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        The horizontal distance of the point from the root, m, and its deflection below
        the root's height, m. At s = 0 the tip: X(L) and ``tip_deflection``; at s = L
        the root: (0, 0).

    Notes
    -----
    The point's moment ratio m solves s / L = (1 / A) int_0^m sec theta dm' (Newton's
    method, derivative sec theta(m) / A); then the distance from the root is
    L (m_L - m) / A and y = (L / A) int_m^m_L tan theta dm'. One element at a time:
    this is the reference path for profile data, not a calibration kernel.
    """
    check_law(law)
    s = finite("position", position, "m")
    w = nonnegative("weight_per_length", weight_per_length, "N/m")
    if np.any(w):
        from . import elastica_weight
        from .weight import inputs

        Q, w, L, p, R, t, E = inputs(load, w, length, pressure, radius, thickness, modulus)
        s, Q, w, L, p, R, t, E = np.broadcast_arrays(s, Q, w, L, p, R, t, E)
        _check_position(s, L)
        x, y = elastica_weight.weighted_profile(
            s, np.abs(Q), w, L, p, R, t, E, law, bool(relative_to_unloaded)
        )
        zero = w == 0
        if zero.any():
            xz, yz = elastica_profile(
                s[zero], Q[zero], L[zero], p[zero], R[zero], t[zero], E[zero], law=law
            )
            x[zero], y[zero] = xz, yz
        return x, y
    Q, L, p, R, t, E = _inputs(load, length, pressure, radius, thickness, modulus)
    s, Q, L, p, R, t, E, _ = np.broadcast_arrays(s, Q, L, p, R, t, E, w)
    _check_position(s, L)
    tip = elastica_tip(Q, L, p, R, t, E, law=law)
    cg, cp, gmode, pmode = _coefs(law)
    x_out = np.empty(s.shape)
    y_out = np.empty(s.shape)
    work = np.zeros(6)
    for j in np.ndindex(s.shape):
        q, ll = abs(float(Q[j])), float(L[j])
        A = q / float(p[j]) * (ll / float(R[j])) / float(R[j]) ** 2
        r0 = float(s[j]) / ll
        if q == 0.0 or not math.isfinite(float(tip.tip_deflection[j])):
            y_out[j] = 0.0 if q == 0.0 else math.inf
            x_out[j] = ll * (1.0 - r0) if q == 0.0 else 0.0
            continue
        beta = float(p[j]) / float(E[j]) * ll / float(t[j])
        lam = beta / A
        ml = abs(float(tip.root_moment_ratio[j])) * math.pi
        if ml == A:  # small rotation: the small-rotation profile (relative error < 1e-14)
            from .deflection import deflection_profile

            y_out[j] = deflection_profile(s[j], q, ll, p[j], R[j], t[j], E[j], law=law)
            x_out[j] = ll * (1.0 - r0)
            continue
        kl, _ = _k_and_c(ml, cg, cp, gmode, pmode)
        eps1 = 1.0 - lam * kl
        _integrals(work, ml, kl, lam, eps1, cg, gmode)
        tan_l = work[1]
        target = r0 * A
        m = min(r0 * ml, ml)
        lo, hi = 0.0, ml
        for _ in range(MAX_ITER):
            k, _c = _k_and_c(m, cg, cp, gmode, pmode)
            _integrals(work, m, kl, lam, eps1, cg, gmode)
            r = m + work[0] - target
            if r > 0:
                hi = m
            else:
                lo = m
            sn = min(lam * (kl - k), 1.0)
            sec = 1.0 / math.sqrt(max((1.0 - sn) * (1.0 + sn), 1e-300))
            step = r / sec
            if abs(step) <= 4e-16 * ml:
                break
            new = m - step
            m = new if lo <= new <= hi else 0.5 * (lo + hi)
        _integrals(work, m, kl, lam, eps1, cg, gmode)
        y_out[j] = ll * (tan_l - work[1]) / A
        x_out[j] = ll * (ml - m) / A
    sign = np.sign(Q)
    return x_out, sign * y_out

"""Large rotation with self-weight: the elastica under a tip load and its own weight.

The geometry and the Comer law are those of :mod:`.elastica`: s is the arc length from
the tip (s = 0) to the clamped root (s = L), theta(s) the angle below the horizontal,
X(s) the horizontal distance from the tip, and the wall is inextensible. Besides the
tip dead load Q, a dead weight w per unit arc length hangs on the tube (the wall and,
for an everted tube, its tail). The section at s carries the moment of the load and of
the weight outboard of it, each about the section, with the *deformed* arms:

    M(s) = Q X(s) + w integral_0^s (X(s) - X(s')) ds',

    dM/ds = (Q + w s) cos theta,   -dtheta/ds = kappa(M) = M c(m) / (E t R^3),
    M(0) = 0,   theta(L) = 0,   m = M / (p R^3).                                    (1)

Q + w s is the shear force at s (the weight outboard of the section plus the load).
With w = 0 the ratio of the two equations gives the first integral of :mod:`.elastica`;
with w > 0 the shear grows along the tube and it is lost, so (1) is integrated.

Dimensionless form
------------------
With sigma = s / L, A = Q L / (p R^3), B = w L^2 / (2 p R^3) (the small-rotation root
moments of the load and of the weight, as in :mod:`.weight`) and beta = p L / (E t),

    dm/dsigma = V cos theta,   V = A + 2 B sigma,   dtheta/dsigma = -beta m c(m).

Three groups (A, B, beta); the weightless problem is B = 0.

The unknown and the residual
----------------------------
M increases from the tip to the root (V > 0 and cos theta > 0 for Q >= 0, w > 0, theta
in [0, pi/2)), so the moment ratio m is an independent variable along the tube, in
which the branch points of c (wrinkling onset at m = pi/2, collapse at m = pi) sit at
fixed places, as in :mod:`.elastica`. The unknown is the root moment ratio m_L. From
the root (m = m_L, sigma = 1, sin theta = 0) the tube is integrated towards the tip:

    dsigma/dm = 1 / (V cos theta),       d(sin theta)/dm = -beta m c(m) / V,
    dD/dm = -sin theta / (V cos theta),  dX_r/dm = -1 / V,                          (2)

D the drop of the section below the root and X_r its horizontal distance from the root
(both over L). The tip is where m = 0; the length condition is sigma(m = 0) = 0. The
shear enters through W = V^2, carried as the state beside S = sin theta,

    dW/dm = 4 B / cos theta,   V = sqrt(W),   W(m_L) = (A + 2 B)^2,                 (3)

(from dV/dm = 2 B dsigma/dm), with sigma, D and X_r quadratures of (2). W is regular
where the shear vanishes (Q = 0 at the tip, V -> 0), where sigma is not. The residual is

    r(m_L) = sigma_0 (A + B sigma_0) / (A + B) = (W_0 - A^2) / (4 B (A + B)),

sigma_0 = sigma(m = 0), W_0 = W(m = 0): it has the sign of sigma_0 and equals it for
B = 0. The first form is used where A >= B (no cancellation in sigma_0), the second
where the weight's shear dominates: with Q = 0, sigma_0 ~ sqrt(m_L* - m_L) near the root
of r, while W_0 is linear there. The outputs are then carried along the straight end
over the sigma_0 left by rounding (the curvature at the tip is O(sigma^2)), so that
sigma_0 ~ 1e-8 does not enter them.

Monotonicity and uniqueness. Take m_1 < m_2 and compare the two integrations of (2) at
the same m < m_1. At m = m_1 the first starts (sigma = 1, S = 0) while the second has
already integrated over (m_1, m_2]: sigma_2 < 1 and S_2 > 0. Going towards the tip (m
decreasing) S grows at the rate beta m c / V and sigma falls at the rate
1 / (V cos theta); a smaller sigma means a smaller V (B > 0) and a larger S a smaller
cos theta, so both rates are larger for the second. Hence S_2 > S_1 and sigma_2 < sigma_1
persist to m = 0 (a comparison argument: the system is monotone in this ordering), and
sigma_0 strictly decreases with m_L: r has at most one root. Bracket: r(0+) = 1; at
m_L = A + B (the small-rotation root moment) the straight tube would reach sigma_0 = 0
exactly (m = A sigma + B sigma^2), and cos theta < 1 only makes sigma fall faster, so
r(A + B) <= 0. The root moment is therefore at most its small-rotation value
(X(s) <= s), and m_L lies in (0, min(A + B, pi)). Where an integration reaches
sin theta >= 1 or V <= 0 before the tip, m_L is too large (the same ordering).

Collapse, and the axial component
---------------------------------
At the root theta = 0, so the resultant there (Q + w L, vertical) has no axial part and
the collapse criterion on the root moment, M(L) = f pi p R^3, stands exactly as in the
weightless module; elsewhere the tangential component (Q + w s) sin theta is a tension
that would raise the local wrinkling moment by 1 + T / (p pi R^2), left out for the
reasons given in :mod:`.elastica` (it vanishes at the root and is O(R / L) elsewhere).
Near and beyond the small-rotation collapse: under eq. 1 ("comer") d(sin theta)/dm
grows like (pi - m)^(-3/2) at the root while V <= A + 2 B, so its integral from m_L
diverges as m_L -> pi and sin theta would pass 1 before the tip: the root moment stays
below pi p R^3 for every finite load and weight, and the root turns like a hinge whose
rotation grows without bound as its moment nears pi p R^3, as in :mod:`.elastica`. The
tip deflection is finite for every load and rises steeply but finitely past
Q L + w L^2 / 2 = pi p R^3. That it rises monotonically with Q (no limit point) is
proved in :mod:`.elastica` for w = 0 only; with weight it is checked, not proved, on the
tests' load sweeps (tests/forward/test_elastica_weight.py). Under the
printed eqs. 8-9 ("seed-eq8") the integral stays finite, the root can reach pi p R^3 at
a finite load (r(pi) > 0), and there the functions return +inf, as the weightless
module does.

Numerics
--------
Equations (2)-(3) are integrated in pieces in the tables' variables, from the root
towards the tip: on the collapse side in v = sqrt(pi - m) (graded geometrically from
v_L towards sqrt(pi/4) under eq. 1, where c ~ v^-3), on the onset side in
u = sqrt(m - pi/2), and on the unwrinkled part in mu = sqrt(m) (c = 1/pi), graded
geometrically towards the tip when 0 < A is small against sqrt(B): the shear
V ~ sqrt(A^2 + 4 B m) has its branch point at mu = i A / (2 sqrt(B)) (with A = 0 the
integrand is analytic in mu). Each piece is one step of the 12-stage Gauss-Legendre
collocation method (order 24; the stage equations for (W, S) solved by fixed-point
iteration, halving the step where that does not converge); c is read from the tables at
the stage's u or v directly, as in :mod:`.elastica`. The root moment is found by the
Illinois variant of false position, in m_L on m_L <= 3 pi / 4 and in v_L = sqrt(pi - m_L)
beyond (so that pi - m_L keeps its relative precision near collapse); where the upper
end is infeasible, by the secant through the last two points below the root. About 7
integrations per element on the benchmark's wrinkled configurations.

Accuracy: tests/forward/test_elastica_weight.py, against a shooting solution of (1) in
arc length (scipy solve_ivp, DOP853, rtol 1e-13) written in the test: about 1e-11
relative or better in the tip deflection, angle, shortening, root moment and profile,
over loads 0-3 Q_max, weights 0.07-1 N/m (up to an unloaded root already wrinkled) and
tip angles up to 0.01 rad from vertical. With B = 0 it agrees with the first-integral
solver of :mod:`.elastica` to 3e-12 over A in [0.1, 100], beta in [0.01, 3]. Near
vertical the tip's cos theta is formed from sin theta integrated from the root (the
weightless module keeps 1 - sin theta_tip exact through its first integral; here there
is none), so the tip angle and the shortening lose digits: against the weightless solver
with w = 1e-12 N/m, 4e-13 at 1 - sin theta_tip = 2e-8, 5e-10 at 1e-14, 1e-8 to 4e-8
where the tip hangs vertical to double precision; the deflection and the root moment
keep 4e-13 throughout. Near collapse the tables' conditioning of :mod:`.elastica`
applies. Derivatives for calibration are not provided.

The measured deflection
-----------------------
As in :mod:`.weight`, a deflection under a tip load is read from the unloaded, already
sagging tube: ``relative_to_unloaded=True`` (the default) returns y(Q, w) - y(0, w)
(and likewise the change of tip angle, tip slope and horizontal shortening), False the
totals from the root's horizontal. Both states are solved, so a load whose deflection
is small against the sag loses log10(y(0, w) / difference) digits in the difference.
The root moment ratio is always the total, the collapse criterion's.
"""

from __future__ import annotations

import math

import numpy as np

from .elastica import _HALF_PI, _horner, _jit, _jit_parallel, _prange
from .universal import NPIECES, PI_HI, PI_LO, U_SCALE, V_SCALE, XI_SPLIT

__all__ = ["solve_weighted", "weighted_profile", "weighted_tip"]

NS = 12
"""Stages of the Gauss-Legendre collocation step (order 2 NS)."""


def _collocation(ns: int):
    """Nodes c, weights b and matrix a_ij = integral_0^c_i l_j of Gauss-Legendre collocation.

    Each a_ij is the ns-point Gauss rule on [0, c_i] (exact for the degree ns - 1 Lagrange
    polynomial l_j), evaluated as a product of its factors: a monomial expansion of l_j
    loses five digits at ns = 12.
    """
    x, w = np.polynomial.legendre.leggauss(ns)
    c, b = 0.5 * (x + 1.0), 0.5 * w
    a = np.empty((ns, ns))
    for i in range(ns):
        t, wt = 0.5 * c[i] * (x + 1.0), 0.5 * c[i] * w
        for j in range(ns):
            lj = np.ones(ns)
            for k in range(ns):
                if k != j:
                    lj *= (t - c[k]) / (c[j] - c[k])
            a[i, j] = wt @ lj
    return c, b, a


COL_C, COL_B, COL_A = _collocation(NS)
SUBSTEPS = 1
"""Collocation steps per piece to begin with."""
MAX_FIXED = 60
MAX_ROOT = 200
MAX_GRADE = 40
"""Pieces of the geometric grading towards the tip at most (mu down to 2^-40 of its top)."""
_V_SPLIT = math.sqrt((PI_HI - XI_SPLIT) + PI_LO)  # v = u = sqrt(pi/4) at 3 pi / 4


@_jit
def _step(za, zb, kind, y, A, B, beta, cp, pmode, work):
    """One collocation step of (2) in variable ``kind`` (0: mu, 1: u, 2: v) from za to zb.

    ``y`` = (sigma, sin theta, D, X_r) is advanced in place. Returns 1 on success, 0 if
    the step reaches sin theta >= 1 or V <= 0 (m_L too large), -1 if the fixed-point
    iteration did not converge (the caller halves the step).
    """
    h = zb - za
    g1 = work[0]
    g2 = work[1]
    fs = work[2]
    fS = work[3]
    cs = work[4]
    for j in range(NS):
        z = za + h * COL_C[j]
        if kind == 0:
            m = z * z
            pc = 1.0
            d = 2.0 * z
        elif kind == 1:
            m = _HALF_PI + z * z
            pc = max(_horner(cp, 0, z * U_SCALE), 1.0)
            d = 2.0 * z
        else:
            m = (PI_HI - z * z) + PI_LO
            acc = _horner(cp, NPIECES, z * V_SCALE)
            pc = max(acc / (z * z * z) if pmode == 2 else acc / z, 1.0)
            d = -2.0 * z
        g1[j] = d
        g2[j] = -beta * m * pc / math.pi * d
    # the state is (W, S) = (V^2, sin theta): dW/dm = 4 B / cos theta is regular where the
    # shear V vanishes (Q = 0 at the tip); sigma, D and X_r are quadratures of it
    W0, S0 = y[4], y[1]
    wscale = (A + 2.0 * B) ** 2
    one = (1.0 - S0) * (1.0 + S0)
    if W0 <= 0.0 or one <= 0.0:
        return 0
    c0 = math.sqrt(one)
    v0 = math.sqrt(W0)
    for j in range(NS):
        fs[j] = 4.0 * B * g1[j] / c0  # dW/dzeta
        fS[j] = g2[j] / v0
    ok = False
    prev = math.inf
    for it in range(MAX_FIXED):
        change = 0.0
        for i in range(NS):
            wi, Si = W0, S0
            for j in range(NS):
                wi += h * COL_A[i, j] * fs[j]
                Si += h * COL_A[i, j] * fS[j]
            one = (1.0 - Si) * (1.0 + Si)
            if wi <= 0.0 or one <= 0.0 or Si >= 1.0:
                return 0
            c = math.sqrt(one)
            v = math.sqrt(wi)
            nfw = 4.0 * B * g1[i] / c
            nfS = g2[i] / v
            change = max(change, abs(h * (nfw - fs[i])) / wscale + abs(h * (nfS - fS[i])))
            fs[i] = nfw
            fS[i] = nfS
            cs[i] = c
            work[5, i] = Si
            work[6, i] = v
        # converged, or stalled at the rounding level of the stage values
        if change <= 4e-16 or (it > 2 and change < 4e-15 and change >= 0.5 * prev):
            ok = True
            break
        prev = change
    if not ok:
        return -1
    dw = ds = dS = dD = dX = 0.0
    for j in range(NS):
        sig = g1[j] / (work[6, j] * cs[j])  # dsigma/dzeta = (dm/dzeta) / (V cos theta)
        dw += COL_B[j] * fs[j]
        dS += COL_B[j] * fS[j]
        ds += COL_B[j] * sig
        dD -= COL_B[j] * work[5, j] * sig
        dX -= COL_B[j] * g1[j] / work[6, j]
    y[0] += h * ds
    y[1] += h * dS
    y[2] += h * dD
    y[3] += h * dX
    y[4] += h * dw
    return 1


@_jit
def _locate(za, zb, fb, kind, y0, A, B, beta, cp, pmode, work, st):
    """The station sigma = st[0] inside the step from za (state y0) to zb: st[2:4] = (D, X_r).

    ``fb`` is sigma(zb) - st[0] <= 0. Illinois false position on the end of a shortened
    step, whose end value is the collocation's own (order 2 NS), not an interpolant.
    """
    y = work[9]
    lo, hi = za, zb
    flo, fhi = y0[0] - st[0], fb
    side = 0
    for _ in range(MAX_ROOT):
        z = lo - flo * (hi - lo) / (fhi - flo)
        if not (min(lo, hi) < z < max(lo, hi)):
            z = 0.5 * (lo + hi)
        for i in range(5):
            y[i] = y0[i]
        if _step(za, z, kind, y, A, B, beta, cp, pmode, work) != 1:
            return
        f = y[0] - st[0]
        if f > 0.0:
            lo, flo = z, f
            if side == 1:
                fhi *= 0.5
            side = 1
        else:
            hi, fhi = z, f
            if side == -1:
                flo *= 0.5
            side = -1
        if abs(f) <= 2e-16 or abs(hi - lo) <= 4e-16 * max(abs(lo), abs(hi)):
            break
    st[1] = 1.0
    st[2] = y[2]
    st[3] = y[3]


@_jit
def _piece(za, zb, kind, y, A, B, beta, cp, pmode, work, st):
    """A piece by collocation steps, halving a step whose fixed point does not converge.

    With st[0] >= 0 and st[1] == 0, the step that passes sigma = st[0] locates it.
    """
    h = (zb - za) / SUBSTEPS
    z = za
    save = work[8]
    while True:
        if (h > 0.0 and z >= zb) or (h < 0.0 and z <= zb):
            return 1
        end = z + h
        if (h > 0.0 and end > zb) or (h < 0.0 and end < zb):
            end = zb
        for i in range(5):
            save[i] = y[i]
        res = _step(z, end, kind, y, A, B, beta, cp, pmode, work)
        if res == 1:
            if st[0] >= 0.0 and st[1] == 0.0 and y[0] <= st[0]:
                _locate(z, end, y[0] - st[0], kind, save, A, B, beta, cp, pmode, work, st)
            z = end
            continue
        if res == 0:
            return 0
        for i in range(5):
            y[i] = save[i]
        h = 0.5 * h
        if abs(h) <= 1e-6 * abs(zb - za):
            return 0


@_jit
def _integrate(ml, vl, A, B, beta, cp, pmode, gmode, y, work, st):
    """Integrate (2) from the root (m_L; v_L = sqrt(pi - m_L) when m_L > 3 pi / 4) to the tip.

    ``y`` ends as (sigma_0, sin theta_tip, D_tip, X_r tip). Returns False where m_L is
    too large (sin theta >= 1 or V <= 0 on the way).
    """
    y[0], y[1], y[2], y[3], y[4] = 1.0, 0.0, 0.0, 0.0, (A + 2.0 * B) ** 2
    if ml > XI_SPLIT:
        if gmode == 0:
            if vl <= 0.0:
                return False
            va = vl
            while 2.0 * va < _V_SPLIT:
                if _piece(va, 2.0 * va, 2, y, A, B, beta, cp, pmode, work, st) != 1:
                    return False
                va = 2.0 * va
            if _piece(va, _V_SPLIT, 2, y, A, B, beta, cp, pmode, work, st) != 1:
                return False
        elif _piece(vl, _V_SPLIT, 2, y, A, B, beta, cp, pmode, work, st) != 1:
            return False
    if ml > _HALF_PI:
        top = min(ml, XI_SPLIT)
        ut = _V_SPLIT if ml > XI_SPLIT else math.sqrt(max((top - _HALF_PI) - 0.5 * PI_LO, 0.0))
        if _piece(ut, 0.0, 1, y, A, B, beta, cp, pmode, work, st) != 1:
            return False
    mt = math.sqrt(min(ml, _HALF_PI))
    # grading towards the tip: the shear's branch point at mu = i A / (2 sqrt(B)) (with
    # A = 0 the integrand is analytic in mu), and where the tip is near vertical the zero
    # of cos theta at 1 - S(mu) = 0, |mu| ~ mu_t (eps / (eps + S_tip - S_t))^(1/3) from
    # S - S_tip ~ mu^3 or mu^4 (eps = 1 - S_tip, estimated by the caller in st[4])
    k = 0
    d = math.inf
    if B > 0.0 and A > 0.0:
        d = A / (2.0 * math.sqrt(B))
    if st[4] > 0.0:
        eps = 1.0 - st[4]
        ds = st[4] - y[1]
        if ds > 0.0 and eps < 0.5:
            d = min(d, 0.5 * mt * (eps / (eps + ds)) ** (1.0 / 3.0))
    while k < MAX_GRADE and mt * 0.5**k > d:
        k += 1
    a = mt
    for _ in range(k):
        if _piece(a, 0.5 * a, 0, y, A, B, beta, cp, pmode, work, st) != 1:
            return False
        a = 0.5 * a
    if _piece(a, 0.0, 0, y, A, B, beta, cp, pmode, work, st) != 1:
        return False
    return True


@_jit
def _tip_end(y, sig):
    """Carry the state (D, X_r) along the straight end from sigma = y[0] to ``sig``.

    The integration ends at m = 0 with sigma_0 = y[0] left over (or overshot): the
    residual's root is found to rounding in m_L, but with Q = 0 sigma_0 ~ sqrt(m_L* - m_L),
    so sigma_0 ~ 1e-8 remains. Near the tip the curvature is O(m) = O(sigma^2), so the
    end is straight to O(sigma_0^3): D += sin theta_tip sigma_0, X_r += cos theta_tip sigma_0.
    """
    d = y[0] - sig
    y[2] += y[1] * d
    y[3] += math.sqrt(max((1.0 - y[1]) * (1.0 + y[1]), 0.0)) * d
    y[0] = sig


@_jit
def _residual(y, A, B):
    """Sigma_0 (A + B sigma_0) / (A + B) = (V_0^2 - A^2) / (4 B (A + B)).

    The first form where the load's shear dominates (A >= B: no cancellation in
    sigma_0), the second, from the regular state W = V^2, where the weight's does (it
    stays linear in m_L as Q -> 0, where sigma_0 ~ sqrt(m_L* - m_L)).
    """
    if A >= B:
        s = y[0]
        return s * (A + B * s) / (A + B)
    return (y[4] - A * A) / (4.0 * B * (A + B))


@_jit
def _solve_w(A, B, beta, cp, pmode, gmode, out):
    """Root moment by Illinois false position into ``out``.

    out = (m_L, y/L, sin theta_tip, shortening / L, residual evaluations, v_L), v_L =
    sqrt(pi - m_L) to full relative precision where the solve ran in it.

    Returns False where the root reaches collapse first (law seed-eq8 only).
    """
    y = np.zeros(5)
    best = np.zeros(5)
    work = np.zeros((10, NS))
    st = np.array([-1.0, 0.0, 0.0, 0.0, -1.0])  # st[4]: sin theta_tip of the last trial
    mcap = min(A + B, PI_HI)
    use_v = False
    lo, hi = 0.0, mcap  # in m_L; r(lo) > 0
    flo, fhi, hi_ok = 1.0, 0.0, False
    n = 0
    if mcap > XI_SPLIT:
        ok = _integrate(XI_SPLIT, _V_SPLIT, A, B, beta, cp, pmode, gmode, y, work, st)
        n += 1
        if ok:
            st[4] = y[1]
        r = _residual(y, A, B) if ok else -1.0
        if ok and r > 0.0:
            # in v_L, decreasing towards the root: lo = sqrt(pi/4) (r > 0), hi = v_cap
            use_v = True
            lo, flo = _V_SPLIT, r
            hi = math.sqrt(max((PI_HI - mcap) + PI_LO, 0.0)) if mcap < PI_HI else 0.0
            for i in range(5):
                best[i] = y[i]
        else:
            hi, fhi, hi_ok = XI_SPLIT, r, ok
    if not hi_ok:
        ml = (PI_HI - hi * hi) + PI_LO if use_v else hi
        ok = _integrate(ml, hi, A, B, beta, cp, pmode, gmode, y, work, st)
        n += 1
        if ok:
            st[4] = y[1]
        if ok:
            fhi = _residual(y, A, B)
            hi_ok = True
            if fhi >= 0.0:
                if use_v:  # seed-eq8: arc left over with the root at pi: collapsed
                    return False
                _tip_end(y, 0.0)
                out[0], out[1], out[2], out[3], out[4] = hi, y[2], y[1], 1.0 - y[3], n
                out[5] = math.sqrt(max((PI_HI - hi) + PI_LO, 0.0))
                return True
            for i in range(5):
                best[i] = y[i]
    fbest = math.inf
    xbest = hi
    side = 0
    lo_prev, flo_prev = math.nan, math.nan
    for _ in range(MAX_ROOT):
        if hi_ok and fhi < 0.0:
            x = lo - flo * (hi - lo) / (fhi - flo)
        elif flo_prev == flo_prev and flo_prev != flo:
            # no value at hi (infeasible): the secant through the last two points below
            # the root (with Q = 0 the root is where the tip's shear reaches zero, the
            # edge of feasibility, and is approached from below only)
            x = lo - flo * (lo - lo_prev) / (flo - flo_prev)
        else:
            x = math.nan
        if not (min(lo, hi) < x < max(lo, hi)):
            x = 0.5 * (lo + hi)
        ml = (PI_HI - x * x) + PI_LO if use_v else x
        ok = _integrate(ml, x, A, B, beta, cp, pmode, gmode, y, work, st)
        n += 1
        if ok:
            st[4] = y[1]
        if ok:
            r = _residual(y, A, B)
            if abs(y[0]) < fbest:
                fbest, xbest = abs(y[0]), x
                for i in range(5):
                    best[i] = y[i]
            if r > 0.0:
                lo_prev, flo_prev = lo, flo
                lo, flo = x, r
                if side == 1 and hi_ok:
                    fhi *= 0.5
                side = 1
            else:
                hi, fhi, hi_ok = x, r, True
                if side == -1:
                    flo *= 0.5
                side = -1
            if r == 0.0:
                break
        else:
            hi, hi_ok, side = x, False, 0
        if abs(hi - lo) <= 4e-16 * max(abs(lo), abs(hi)) or fbest <= 2e-16:
            break
    if fbest == math.inf:  # every trial infeasible: the bracket closed on the lower end
        ml = (PI_HI - lo * lo) + PI_LO if use_v else lo
        _integrate(ml, lo, A, B, beta, cp, pmode, gmode, best, work, st)
        xbest = lo
    out[0] = (PI_HI - xbest * xbest) + PI_LO if use_v else xbest
    _tip_end(best, 0.0)
    out[1] = best[2]
    out[2] = best[1]
    out[3] = 1.0 - best[3]
    out[4] = n
    out[5] = xbest if use_v else math.sqrt(max((PI_HI - xbest) + PI_LO, 0.0))
    return True


@_jit_parallel
def _solve_many(A, B, beta, cp, pmode, gmode, out):
    for j in _prange(A.shape[0]):
        row = np.empty(6)
        if _solve_w(A[j], B[j], beta[j], cp, pmode, gmode, row):
            for k in range(6):
                out[j, k] = row[k]
        else:
            for k in range(6):
                out[j, k] = math.inf
            out[j, 0] = PI_HI
            out[j, 2] = 1.0
            out[j, 4] = 0.0
            out[j, 5] = 0.0


def solve_weighted(A, B, beta, cp, pmode, gmode) -> np.ndarray:
    """Rows (m_L, y_tip / L, sin theta_tip, shortening / L, evaluations, v_L) per element.

    ``A``, ``B``, ``beta`` are 1-d float64 arrays of the groups of the module docstring
    (A >= 0, B >= 0, A + B > 0, beta > 0); collapsed elements (seed-eq8) give m_L = pi
    and +inf.
    """
    out = np.empty((A.size, 6))
    _solve_many(
        np.ascontiguousarray(A, dtype=np.float64),
        np.ascontiguousarray(B, dtype=np.float64),
        np.ascontiguousarray(beta, dtype=np.float64),
        cp,
        pmode,
        gmode,
        out,
    )
    return out


@_jit
def _station(A, B, beta, ml, vl, stip, sig, cp, pmode, gmode, out):
    """(D, X_r) over L at sigma = ``sig`` of the solved tube (m_L, v_L, sin theta_tip)."""
    y = np.zeros(5)
    work = np.zeros((10, NS))
    st = np.array([sig, 0.0, 0.0, 0.0, stip])
    if sig >= 1.0:
        out[0], out[1] = 0.0, 0.0
        return
    _integrate(ml, vl, A, B, beta, cp, pmode, gmode, y, work, st)
    if st[1] == 0.0:  # at (or rounded past) the tip
        _tip_end(y, sig)
        out[0], out[1] = y[2], y[3]
    else:
        out[0], out[1] = st[2], st[3]


# --------------------------------------------------------------------------- public glue


def _groups(Q, w, L, p, R, t, E):
    lr = L / R
    with np.errstate(over="ignore", under="ignore"):
        A = (Q / p) * lr / (R * R)
        B = 0.5 * (w / p) * lr * lr / R
        beta = (p / E) * (L / t)
    return A, B, beta


def _total(Q, w, L, p, R, t, E, law):
    """Totals (y, shortening, theta_tip, m_L, v_L) for Q >= 0, w >= 0, broadcast 1-d arrays."""
    from .deflection import tip_deflection, tip_slope
    from .elastica import SMALL_ANGLE, _coefs

    A, B, beta = _groups(Q, w, L, p, R, t, E)
    kw = {"law": law, "weight_per_length": w, "relative_to_unloaded": False}
    small_y = tip_deflection(Q, L, p, R, t, E, **kw)
    small_s = tip_slope(Q, L, p, R, t, E, **kw)
    big = (small_s >= SMALL_ANGLE) & (A + B > 0.0)
    y = np.where(big, 0.0, small_y)
    short = np.zeros(Q.shape)
    ang = np.where(big, 0.0, small_s)
    mroot = np.where(big, 0.0, A + B)
    vl = np.sqrt(np.maximum((PI_HI - mroot) + PI_LO, 0.0))
    if big.any():
        _, cp, gmode, pmode = _coefs(law)
        rows = solve_weighted(A[big], B[big], beta[big], cp, pmode, gmode)
        collapsed = ~np.isfinite(rows[:, 1])
        y[big] = np.where(collapsed, np.inf, rows[:, 1] * L[big])
        short[big] = np.where(collapsed, np.inf, rows[:, 3] * L[big])
        ang[big] = np.where(collapsed, 0.5 * np.pi, np.arcsin(np.minimum(rows[:, 2], 1.0)))
        mroot[big] = rows[:, 0]
        vl[big] = rows[:, 5]
    return y, short, ang, mroot, vl, big


def weighted_tip(Q, w, L, p, R, t, E, law: str, relative: bool):
    """The elastica's tip outputs with self-weight (see :func:`.elastica.elastica_tip`)."""
    from .elastica import Elastica

    shape = Q.shape
    Q, w, L, p, R, t, E = (
        np.ascontiguousarray(v, dtype=np.float64).reshape(-1) for v in (Q, w, L, p, R, t, E)
    )
    y, short, ang, mroot, _, _ = _total(Q, w, L, p, R, t, E, law)
    with np.errstate(over="ignore"):
        slope = np.where(ang >= 0.5 * np.pi, np.inf, np.tan(ang))
    if relative:
        y0, short0, ang0, _, _, _ = _total(np.zeros_like(Q), w, L, p, R, t, E, law)
        gone = ~np.isfinite(y0) | ~np.isfinite(y)  # collapsed loaded or under its own weight
        with np.errstate(over="ignore", invalid="ignore"):
            slope0 = np.where(ang0 >= 0.5 * np.pi, np.inf, np.tan(ang0))
            y = np.where(gone, np.inf, y - y0)
            short = np.where(gone, np.inf, short - short0)
            slope = np.where(gone, np.inf, slope - slope0)
            ang = np.where(gone, 0.5 * np.pi, ang - ang0)
    return Elastica(
        tip_deflection=y.reshape(shape),
        horizontal_shortening=short.reshape(shape),
        tip_angle=ang.reshape(shape),
        tip_slope=slope.reshape(shape),
        root_moment_ratio=(mroot / np.pi).reshape(shape),
    )


def _profile_total(s, Q, w, L, p, R, t, E, law):
    """(X from the root, y) at arc length s from the tip, totals, 1-d arrays."""
    from .deflection import deflection_profile
    from .elastica import _coefs

    y_tip, _, ang, mroot, vl, big = _total(Q, w, L, p, R, t, E, law)
    stip = np.sin(ang)  # the tip-side grading's estimate only
    _, cp, gmode, pmode = _coefs(law)
    A, B, beta = _groups(Q, w, L, p, R, t, E)
    x_out = L - s
    y_out = np.empty(s.shape)
    small = ~big
    if small.any():
        y_out[small] = deflection_profile(
            s[small],
            Q[small],
            L[small],
            p[small],
            R[small],
            t[small],
            E[small],
            law=law,
            weight_per_length=w[small],
            relative_to_unloaded=False,
        )
    row = np.empty(2)
    for j in np.flatnonzero(big):
        if not np.isfinite(y_tip[j]):
            x_out[j], y_out[j] = 0.0, np.inf
            continue
        _station(A[j], B[j], beta[j], mroot[j], vl[j], stip[j], s[j] / L[j], cp, pmode, gmode, row)
        y_out[j] = row[0] * L[j]
        x_out[j] = row[1] * L[j]
    return x_out, y_out


def weighted_profile(s, Q, w, L, p, R, t, E, law: str, relative: bool):
    """The deformed shape with self-weight (see :func:`.elastica.elastica_profile`)."""
    shape = s.shape
    s, Q, w, L, p, R, t, E = (
        np.ascontiguousarray(v, dtype=np.float64).reshape(-1) for v in (s, Q, w, L, p, R, t, E)
    )
    x, y = _profile_total(s, Q, w, L, p, R, t, E, law)
    if relative:
        _, y0 = _profile_total(s, np.zeros_like(Q), w, L, p, R, t, E, law)
        with np.errstate(invalid="ignore"):
            y = np.where(np.isfinite(y0) & np.isfinite(y), y - y0, np.inf)
    return x.reshape(shape), y.reshape(shape)

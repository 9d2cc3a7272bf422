"""Reference solvers for the universal functions: quadrature, the seed's ODE route, poly5.

These loop in Python, one configuration at a time. They exist to measure the
fast evaluator against, and to reproduce the seed's own numerical route:

* ``"quad"``: adaptive Gauss–Kronrod (:func:`scipy.integrate.quad`) in
  phi = pi - theta0, where the wrinkle relation is explicit, so no root is
  solved inside the integral. Under eq. 1 the leading 0.3 pi^(k+1) / phi^2
  growth of the integrand is subtracted and integrated analytically.
* ``"ode"``: the seed's route. RK45 (:func:`scipy.integrate.solve_ivp`, the
  Dormand–Prince pair that MATLAB's ode45 uses) on eta'' = xi c(xi) from the
  clamped root to the tip, with theta0 found by a bracketed root solve at every
  right-hand-side call.
* ``"poly5"``: the seed's 5th-order polynomial for theta0(xi), fitted here by
  least squares to the exact relation (the seed does not print its
  coefficients), then integrated by quadrature. Its error is that of the
  polynomial, not of the integration.

Near phi = 0 the functions 2 phi - sin 2 phi and sin phi - phi cos phi lose all
their digits to cancellation, so they are evaluated from exact power series
(built once with rational arithmetic) for phi < 0.5.
"""

from __future__ import annotations

import itertools
import math
from fractions import Fraction
from functools import cache

import numpy as np
from scipy.integrate import quad, solve_ivp
from scipy.optimize import brentq

from ._validate import as_float, check_law

__all__ = ["METHODS", "phi_of_xi", "universal", "xi_of_phi"]

METHODS = ("quad", "ode", "poly5")
_SERIES_PHI = 0.5
_NTERMS = 14


def _series():
    """Exact power series in x = phi^2 of the wrinkle relation's building blocks.

    With N = 2 phi - sin 2 phi, D = sin phi - phi cos phi and K = N' D - N D'
    (N' = 4 sin^2 phi, D' = phi sin phi), returns float coefficients of
    N / phi^3, D / phi^3, (4D - N) / phi^5, K / phi^7, and S with
    R(x) / R(0) = 1 + x S(x) for R = -K / (N D^2) (all in x).
    """
    m = 2 * _NTERMS + 12
    fact = [math.factorial(k) for k in range(m + 2)]
    sin = [Fraction((-1) ** (k // 2), fact[k]) if k % 2 else Fraction(0) for k in range(m)]
    cos = [Fraction((-1) ** (k // 2), fact[k]) if k % 2 == 0 else Fraction(0) for k in range(m)]

    def mul(a, b):
        out = [Fraction(0)] * len(a)
        for i, ai in enumerate(a):
            if ai:
                for j in range(len(a) - i):
                    out[i + j] += ai * b[j]
        return out

    n = [-(2**k) * sin[k] for k in range(m)]
    n[1] += 2
    d = [sin[k] - (cos[k - 1] if k else 0) for k in range(m)]
    dn = [4 * c for c in mul(sin, sin)]
    dd = [sin[k - 1] if k else Fraction(0) for k in range(m)]
    k_ = [a - b for a, b in zip(mul(dn, d), mul(n, dd), strict=True)]
    q = [4 * a - b for a, b in zip(d, n, strict=True)]

    def take(series, lead, count=_NTERMS):
        if any(c != 0 for c in series[:lead]):
            raise ArithmeticError("leading terms must vanish")
        return [series[lead + 2 * j] for j in range(count)]

    nx, dx, kx = take(n, 3, m // 2 - 3), take(d, 3, m // 2 - 3), take(k_, 7, m // 2 - 5)
    size = len(kx)
    den = mul(nx[:size], mul(dx[:size], dx[:size]))
    r = [Fraction(0)] * size  # R = -K / (N D^2) by long division
    for i in range(size):
        r[i] = (-kx[i] - sum(r[j] * den[i - j] for j in range(i))) / den[0]
    s = [c / r[0] for c in r[1 : _NTERMS + 1]]
    return tuple(
        np.array([float(c) for c in series[:_NTERMS]]) for series in (nx, dx, take(q, 5), kx, s)
    )


_N, _D, _Q, _K, _S = _series()


def _poly(c, x2):
    acc = 0.0
    for ck in c[::-1]:
        acc = acc * x2 + ck
    return acc


def _parts(phi):
    """(N / phi^3, D / phi^3, (pi - xi) / phi^2, xi' / phi) for scalar phi in (0, pi]."""
    if phi < _SERIES_PHI:
        p2 = phi * phi
        n, d, q, k = _poly(_N, p2), _poly(_D, p2), _poly(_Q, p2), _poly(_K, p2)
        return n, d, math.pi * q / (4 * d), math.pi * k / (4 * d * d)
    s, c = math.sin(phi), math.cos(phi)
    nn = 2 * phi - math.sin(2 * phi)
    dd = s - phi * c
    p3 = phi**3
    xi = math.pi * nn / (4 * dd)
    dxi = math.pi * (4 * s * s * dd - nn * phi * s) / (4 * dd * dd)
    return nn / p3, dd / p3, (math.pi - xi) / phi**2, dxi / phi


def xi_of_phi(phi: float) -> float:
    """Xi at which the wrinkle angle is theta0 = pi - phi (seed eq. 2), scalar phi in (0, pi]."""
    return math.pi - phi * phi * _parts(phi)[2]


def phi_of_xi(xi: float, pi_minus_xi: float | None = None) -> float:
    """Phi = pi - theta0 for scalar xi in (pi/2, pi), by a bracketed root solve.

    ``pi_minus_xi`` may pass pi - xi to full relative precision near collapse.
    """
    target = (math.pi - xi) if pi_minus_xi is None else pi_minus_xi

    def f(phi):
        return phi * phi * _parts(phi)[2] - target

    lo = max(math.sqrt(10 * target / math.pi) * 0.5, 1e-300)
    return brentq(f, lo, math.pi, xtol=1e-300, rtol=4 * np.finfo(float).eps, maxiter=500)


def _pc(phi: float, law: str) -> float:
    """Pi c(phi) for the curvature law."""
    if law == "comer":
        if phi < _SERIES_PHI:
            return 2 * math.pi / (phi**3 * _poly(_N, phi * phi))
        return 2 * math.pi / (2 * phi - math.sin(2 * phi))
    return 2 * math.pi / (2 * phi + math.sin(phi))


def _pi_minus(xi: float) -> float:
    return (math.pi - xi) + 1.2246467991473532e-16


def _integral_quad(xil: float, law: str, k: int) -> float:
    """integral_0^xi_L s^k c(s) ds by quadrature in phi."""
    base = (math.pi / 2) ** (k + 1) / ((k + 1) * math.pi)
    phil = phi_of_xi(xil, _pi_minus(xil))
    lead = 0.3 * math.pi ** (k + 1) if law == "comer" else 0.0

    def f(phi):
        if lead and phi < _SERIES_PHI:
            # integrand - lead / phi^2 without cancellation: the integrand is
            # lead / phi^2 * (1 - x q / pi)^k * (1 + x S(x)), x = phi^2
            x = phi * phi
            a = math.expm1(k * math.log1p(-x * _poly(_Q, x) / (4 * _poly(_D, x))))
            sx = _poly(_S, x)
            return lead * (a / x + sx + a * sx)
        dxi = _parts(phi)[3] * phi
        xi = xi_of_phi(phi)
        return xi**k * _pc(phi, law) / math.pi * (-dxi) - lead / phi**2

    # geometric split towards phi_L, and at the switch between series and closed form
    pts = [phil]
    while pts[-1] * 4 < _SERIES_PHI:
        pts.append(pts[-1] * 4)
    pts += [_SERIES_PHI, math.pi] if phil < _SERIES_PHI else [math.pi]
    total = sum(
        quad(f, a, b, epsabs=1e-300, epsrel=1e-13, limit=200)[0] for a, b in itertools.pairwise(pts)
    )
    return base + total + lead * (1 / phil - 1 / math.pi)


def _integrals_ode(xil: float, law: str) -> tuple[float, float]:
    """(J1, J2) from the seed's IVP eta'' = xi c(xi), eta(xi_L) = eta'(xi_L) = 0, to xi = 0."""

    def rhs(xi, y):
        if xi <= math.pi / 2:
            pc = 1.0
        else:
            pc = _pc(phi_of_xi(xi, _pi_minus(xi)), law)
        return [y[1], xi * pc / math.pi]

    sol = solve_ivp(rhs, (xil, 0.0), [0.0, 0.0], method="RK45", rtol=1e-10, atol=1e-14)
    if sol.status != 0:
        # Close to collapse the curvature at the root grows like (pi - xi)^(-3/2) and the
        # explicit pair cannot take a first step: the seed's route fails there.
        raise RuntimeError(f"RK45 failed at xi_L = {xil!r}: {sol.message}")
    eta, deta = sol.y[:, -1]
    return -deta, eta


@cache
def _poly5_coefficients() -> np.ndarray:
    """Least-squares 5th-order polynomial theta0(xi) on the wrinkled range."""
    theta = np.linspace(0.0, math.pi, 400)[:-1]
    xi = np.array([xi_of_phi(math.pi - th) if th > 0 else math.pi / 2 for th in theta])
    return np.polyfit(xi, theta, 5)


def _integral_poly5(xil: float, law: str, k: int) -> float:
    coef = _poly5_coefficients()
    base = (math.pi / 2) ** (k + 1) / ((k + 1) * math.pi)

    def f(xi):
        theta = min(max(float(np.polyval(coef, xi)), 0.0), math.pi * (1 - 1e-12))
        return xi**k * _pc(math.pi - theta, law) / math.pi

    return base + quad(f, math.pi / 2, xil, epsabs=0.0, epsrel=1e-12, limit=200)[0]


def _one(xil: float, law: str, method: str, quantity: str) -> float:
    a = abs(xil)
    if a <= math.pi / 2:
        return 1.0
    if a >= math.pi:
        return math.inf
    k = 2 if quantity == "h" else 1
    if method == "quad":
        j = _integral_quad(a, law, k)
    elif method == "ode":
        j = _integrals_ode(a, law)[k - 1]
    else:
        j = _integral_poly5(a, law, k)
    return (k + 1) * math.pi * j / a ** (k + 1)


def universal(xi, *, law: str = "comer", method: str = "quad", quantity: str = "h"):
    """H (``quantity="h"``) or g (``"g"``) at ``xi`` by a reference ``method``.

    Parameters
    ----------
    xi : array_like of float
        xi_L = Q L / (p R^3).
    law : {"comer", "seed-eq8"}
    method : {"quad", "ode", "poly5"}
    quantity : {"h", "g"}

    Returns
    -------
    numpy.ndarray of float64, the shape of ``xi``.
    """
    check_law(law)
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if quantity not in ("h", "g"):
        raise ValueError(f"quantity must be 'h' or 'g', got {quantity!r}")
    x = as_float("xi", xi)
    out = np.array([_one(float(v), law, method, quantity) for v in x.ravel()])
    return out.reshape(x.shape)

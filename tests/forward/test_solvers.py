"""The reference solvers (quad, ode, poly5) against the mpmath reference.

``quad`` is an adaptive-quadrature reference and should be near double precision;
``ode`` is the seed's ode45 route (RK45 at rtol 1e-10); ``poly5`` is the seed's
5th-order polynomial wrinkle angle, a baseline that is only good to a few percent
and fails near collapse, where theta0 has a square-root singularity.
"""

import math

import numpy as np
import pytest

from evertcal.forward import solvers, tip_deflection, tip_slope

LAWS = ("comer", "seed-eq8")
EPS = np.finfo(np.float64).eps
PI = math.pi

QUAD_TOL = 1e-13
"""quad runs at epsrel 1e-13 (solvers._integral_quad); measured errors are ~1e-15."""

ODE_TOL = 1e-8
"""RK45 at rtol 1e-10, atol 1e-14: the global error accumulates to a few 1e-9 (measured)."""

POLY5_TOL = 0.03
"""Least-squares quintic theta0(xi) over the wrinkled range: h and g are within 2.5 % up to
xi = 3 (measured); closer to collapse the polynomial misses theta0's sqrt(pi - xi) behaviour."""

COND_K = 4.0
"""Conditioning allowance in units of xi / (2 (pi - xi)) eps (test_universal_reference.py)."""

QUAD_XI = [1.6, 2.0, 2.5, 3.0, 3.1, PI - 1e-4, PI - 1e-8, PI * (1 - 1e-12)]
ODE_XI = [2.0, 3.0, PI - 1e-6]
POLY5_XI = [1.7, 2.0, 2.5, 3.0]


def _check(mpref, method, xi_points, law, quantity, tol):
    values = solvers.universal(np.array(xi_points), law=law, method=method, quantity=quantity)
    assert values.shape == (len(xi_points),) and values.dtype == np.float64
    reference = mpref.h if quantity == "h" else mpref.g
    worst = 0.0
    for value, xi in zip(values, xi_points, strict=True):
        err = mpref.rel_error(value, reference(xi, law))
        allowed = tol + COND_K * xi / (2 * (PI - xi)) * EPS
        assert err <= allowed, f"{method} {quantity} ({law}) at xi = {xi!r}: {err:.3g}"
        worst = max(worst, err)
    return worst


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("quantity", ["h", "g"])
def test_quad_matches_reference(mpref, law, quantity):
    _check(mpref, "quad", QUAD_XI, law, quantity, QUAD_TOL)


@pytest.mark.parametrize("law", LAWS)
def test_ode_matches_reference(mpref, law):
    _check(mpref, "ode", ODE_XI, law, "h", ODE_TOL)
    _check(mpref, "ode", ODE_XI[:1], law, "g", ODE_TOL)


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("quantity", ["h", "g"])
def test_poly5_is_a_few_percent_away_from_collapse(mpref, law, quantity):
    _check(mpref, "poly5", POLY5_XI, law, quantity, POLY5_TOL)


def test_poly5_fails_near_collapse_under_eq1(mpref):
    # The baseline's known weakness, kept visible: the polynomial cannot follow
    # pi - theta0 ~ sqrt(pi - xi), so the eq. 1 hinge (h ~ (pi - xi)^(-1/2)) is lost.
    xi = PI - 1e-6
    value = float(solvers.universal(xi, law="comer", method="poly5")[()])
    assert mpref.rel_error(value, mpref.h(xi, "comer")) > 0.5


def test_ode_fails_very_near_collapse_under_eq1():
    # The seed's route: the curvature at the root grows like (pi - xi)^(-3/2) and RK45
    # cannot take its first step.
    with pytest.raises(RuntimeError, match=r"RK45 failed at xi_L = 3\.14159"):
        solvers.universal(PI - 1e-10, law="comer", method="ode")


@pytest.mark.parametrize("method", solvers.METHODS)
def test_edges_of_the_reference_solvers(method):
    for law in LAWS:
        out = solvers.universal(np.array([0.0, 1.0, PI / 2, PI, 4.0]), law=law, method=method)
        np.testing.assert_array_equal(out, [1.0, 1.0, 1.0, np.inf, np.inf])
        assert solvers.universal(np.zeros((2, 3)), law=law, method=method).shape == (2, 3)


def test_solver_arguments_are_checked():
    with pytest.raises(ValueError, match="method must be one of"):
        solvers.universal(2.0, method="rk4")
    with pytest.raises(ValueError, match="quantity must be 'h' or 'g'"):
        solvers.universal(2.0, quantity="k")
    with pytest.raises(ValueError, match="law must be one of"):
        solvers.universal(2.0, law="sin")


def test_wrinkle_relation_helpers_match_the_reference(mpref):
    # xi_of_phi is seed eq. 2 in phi = pi - theta0, phi_of_xi its inverse.
    for xi in (1.6, 2.2, 3.0, PI - 1e-9):
        phi = solvers.phi_of_xi(xi)
        assert mpref.rel_error(phi, mpref.phi(xi)) <= 1e-13 + COND_K * xi / (2 * (PI - xi)) * EPS
        assert abs(solvers.xi_of_phi(phi) - xi) <= 4 * EPS * xi


@pytest.mark.parametrize("method", ["quad", "ode", "poly5"])
def test_methods_are_reachable_from_the_public_functions(method):
    args = (0.16, 0.357, 10.34e3, 0.0127, 50.8e-6, 227e6)
    xi = args[0] * args[1] / (args[2] * args[3] ** 3)
    classical_y = args[0] * args[1] ** 3 / (3 * PI * args[5] * args[4] * args[3] ** 3)
    h = float(solvers.universal(xi, method=method)[()])
    assert tip_deflection(*args, method=method) == pytest.approx(classical_y * h, rel=1e-13)
    classical_s = args[0] * args[1] ** 2 / (2 * PI * args[5] * args[4] * args[3] ** 3)
    g = float(solvers.universal(xi, method=method, quantity="g")[()])
    assert tip_slope(*args, method=method) == pytest.approx(classical_s * g, rel=1e-13)

"""Tip deflection, tip slope and the deflection profile (seed eq. 1 integrated twice).

The profile is checked as the solution of y'' = Q x c(xi) / (E t R^3) with the root
clamped, y(L) = y'(L) = 0: a numerical second derivative, the two root conditions and
the tip slope. Those three together determine the solution uniquely.
"""

import math

import mpmath as mp
import numpy as np
import pytest

from evertcal.forward import (
    collapse_load,
    curvature_factor,
    deflection_factor,
    deflection_profile,
    max_tip_deflection,
    slope_factor,
    tip_deflection,
    tip_slope,
)

LAWS = ("comer", "seed-eq8")
METHODS = ("fast", "quad", "ode", "poly5")
EPS = np.finfo(np.float64).eps

# Seed conditions: LDPE tube, R = 1.27 cm, t = 0.0508 mm, p = 10.34 kPa, E = 227 MPa.
R, T, P, E = 0.0127, 50.8e-6, 10.34e3, 227e6
L = 0.357
Q_MAX = math.pi * P * R**3 / L  # seed eq. 7

CLASSICAL = 1e-13
"""Issue 2: below wrinkling the result equals Q L^3 / (3 pi E t R^3) to 1e-13."""

COND_K = 4.0
"""Conditioning allowance near collapse, in units of xi / (2 (pi - xi)) eps (see
test_universal_reference.py); forming xi from Q, L, p and R rounds four times."""


def _classical_tip(q, length, p, r, t, e):
    """Classical cantilever Q L^3 / (3 E I) with I = pi R^3 t (seed, below eq. 1)."""
    return q * length**3 / (3 * math.pi * e * t * r**3)


def _classical_slope(q, length, p, r, t, e):
    """Classical tip slope Q L^2 / (2 E I)."""
    return q * length**2 / (2 * math.pi * e * t * r**3)


UNWRINKLED = [
    # (Q, L, p, R, t, E) with xi_L = Q L / (p R^3) <= pi / 2
    (0.05, 0.357, 10.34e3, 0.0127, 50.8e-6, 227e6),
    (0.0001, 0.1, 1e3, 0.005, 1e-5, 1e6),
    (10.0, 2.0, 2e5, 0.05, 1e-3, 1e10),
    (1e-9, 1e-3, 1.0, 1e-3, 1e-6, 1e3),
    (0.5 * math.pi * 10.34e3 * 0.0127**3 / 0.357, 0.357, 10.34e3, 0.0127, 50.8e-6, 227e6),
]


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("config", UNWRINKLED)
def test_below_wrinkling_is_the_classical_beam(config, law):
    # Reference: the classical cantilever, Q L^3 / (3 E I) and Q L^2 / (2 E I).
    assert config[0] * config[1] / (config[2] * config[3] ** 3) <= math.pi / 2
    y = tip_deflection(*config, law=law)
    s = tip_slope(*config, law=law)
    assert abs(y / _classical_tip(*config) - 1) <= CLASSICAL
    assert abs(s / _classical_slope(*config) - 1) <= CLASSICAL


@pytest.mark.parametrize("method", METHODS)
def test_every_method_is_classical_below_wrinkling(method):
    config = UNWRINKLED[0]
    y = tip_deflection(*config, method=method)
    assert abs(y / _classical_tip(*config) - 1) <= CLASSICAL


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("fraction", [0.6, 0.8, 0.95, 0.999, 1 - 1e-9])
def test_wrinkled_tip_values_match_the_reference(mpref, law, fraction):
    # Reference: classical factor (exact) times the mpmath h or g at the float xi_L the code
    # forms; rounding of xi_L itself is covered by the conditioning allowance.
    q = fraction * Q_MAX
    xi = q * L / (P * R**3)
    allowed = 1e-12 + COND_K * xi / (2 * (math.pi - xi)) * EPS
    y = tip_deflection(q, L, P, R, T, E, law=law)
    s = tip_slope(q, L, P, R, T, E, law=law)
    with mp.workdps(mpref.dps):
        y_ref = mp.mpf(_classical_tip(q, L, P, R, T, E)) * mpref.h(xi, law)
        s_ref = mp.mpf(_classical_slope(q, L, P, R, T, E)) * mpref.g(xi, law)
    # the classical factor above is a float expression; allow its few roundings too
    assert mpref.rel_error(y, y_ref) <= allowed + 8 * EPS
    assert mpref.rel_error(s, s_ref) <= allowed + 8 * EPS


def test_broadcasting_and_dtype():
    q = np.array([[0.05], [0.12], [0.17]])  # (3, 1)
    length = np.array([0.2, 0.3, 0.357, 0.36])  # (4,)
    y = tip_deflection(q, length, P, R, T, E)
    assert y.shape == (3, 4) and y.dtype == np.float64
    for i in range(3):
        for j in range(4):
            assert y[i, j] == tip_deflection(float(q[i, 0]), float(length[j]), P, R, T, E)
    assert np.ndim(tip_deflection(0.1, L, P, R, T, E)) == 0
    s = tip_slope(q, length, P, R, T, E, law="seed-eq8")
    assert s.shape == (3, 4) and s.dtype == np.float64
    yp = deflection_profile(np.linspace(0, 0.2, 5)[:, None, None], q, length, P, R, T, E)
    assert yp.shape == (5, 3, 4)


@pytest.mark.parametrize("law", LAWS)
def test_negative_load_mirrors(law):
    q = np.array([0.01, 0.1, 0.18, 0.99 * Q_MAX, 2 * Q_MAX])
    for fn in (tip_deflection, tip_slope):
        np.testing.assert_array_equal(
            fn(-q, L, P, R, T, E, law=law), -fn(q, L, P, R, T, E, law=law)
        )
    x = np.array([0.0, 0.1, L])
    np.testing.assert_array_equal(
        deflection_profile(x, -0.15, L, P, R, T, E, law=law),
        -deflection_profile(x, 0.15, L, P, R, T, E, law=law),
    )


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("method", METHODS)
def test_zero_load_gives_exactly_zero(law, method):
    assert tip_deflection(0.0, L, P, R, T, E, law=law, method=method) == 0.0
    assert tip_slope(0.0, L, P, R, T, E, law=law, method=method) == 0.0


def test_zero_load_profile_is_zero():
    np.testing.assert_array_equal(deflection_profile(np.linspace(0, L, 7), 0.0, L, P, R, T, E), 0)


@pytest.mark.parametrize("law", LAWS)
def test_at_and_beyond_collapse_is_positive_infinity(law):
    q = Q_MAX * np.array([1 + 1e-12, 1.5, 10.0, 1e10])
    for fn in (tip_deflection, tip_slope):
        out = fn(q, L, P, R, T, E, law=law)
        np.testing.assert_array_equal(out, np.inf)
    # exactly at collapse: with p R^3 / L = 1 the code forms xi_L = Q exactly
    assert tip_deflection(math.pi, 1.0, 1.0, 1.0, T, E, law=law) == np.inf
    assert np.isfinite(tip_deflection(np.nextafter(math.pi, 0), 1.0, 1.0, 1.0, T, E, law=law))


def test_quad_method_matches_fast():
    # The reference-solver route through the public function: the same numbers up to the
    # quadrature's accuracy (test_solvers.py measures it against mpmath).
    q = np.array([0.1, 0.16, 0.185])
    for law in LAWS:
        fast = tip_deflection(q, L, P, R, T, E, law=law)
        quad = tip_deflection(q, L, P, R, T, E, law=law, method="quad")
        np.testing.assert_allclose(quad, fast, rtol=1e-13)
        fast = tip_slope(q, L, P, R, T, E, law=law)
        quad = tip_slope(q, L, P, R, T, E, law=law, method="quad")
        np.testing.assert_allclose(quad, fast, rtol=1e-13)


# ----------------------------------------------------------------- the profile

PROFILE_LOADS = [0.155, 0.9 * Q_MAX, 0.999 * Q_MAX]


def _curvature(x, q, law):
    """Seed eq. 1: y'' = Q x / (pi E t R^3) * (pi c(xi)), xi = Q x / (p R^3)."""
    return q * x * curvature_factor(q * x / (P * R**3), law) / (math.pi * E * T * R**3)


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("q", PROFILE_LOADS)
def test_profile_ends(law, q):
    y0 = deflection_profile(0.0, q, L, P, R, T, E, law=law)
    assert abs(y0 / tip_deflection(q, L, P, R, T, E, law=law) - 1) <= 4 * EPS
    assert deflection_profile(L, q, L, P, R, T, E, law=law) == 0.0


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("q", PROFILE_LOADS)
def test_profile_second_derivative_is_eq1(law, q):
    x_onset = math.pi * P * R**3 / (2 * q)  # wrinkling starts here (xi = pi / 2)
    step = 1e-3

    def y(x):
        return deflection_profile(x, q, L, P, R, T, E, law=law)

    # Rounding: each profile value carries a few eps of the tip deflection y0, and a
    # second difference divides that by step^2 (times the stencil's weight sum).
    y0 = float(y(0.0))
    rounding = 16 * EPS * y0 / step**2
    # Unwrinkled part (x < x_onset): y is exactly cubic, so the 3-point second difference
    # has no truncation error at all.
    x = np.linspace(3 * step, x_onset - 3 * step, 5)
    d2 = (y(x + step) - 2 * y(x) + y(x - step)) / step**2
    np.testing.assert_allclose(d2, _curvature(x, q, law), rtol=1e-12, atol=rounding)
    # Wrinkled part: 5-point difference with truncation ~ (step / ell)^4, where
    # ell = (pi - xi) p R^3 / Q is the length over which the curvature changes. At 0.999 Q_max
    # ell is about 1 cm near the root, so the points stay 30 steps from the root (ell > 3 cm)
    # and 10 steps from onset: truncation below 1e-5 of y''.
    x = np.linspace(x_onset + 10 * step, L - 30 * step, 7)
    d2 = (-y(x + 2 * step) + 16 * y(x + step) - 30 * y(x) + 16 * y(x - step) - y(x - 2 * step)) / (
        12 * step**2
    )
    np.testing.assert_allclose(d2, _curvature(x, q, law), rtol=1e-5, atol=4 * rounding)


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("q", PROFILE_LOADS)
def test_profile_slope_at_the_tip(law, q):
    # Near the tip y is exactly the cubic y0 - s x + kappa' x^3 / 6 with
    # kappa' = Q / (pi E t R^3) (eq. 1 unwrinkled), so a one-sided difference at
    # step d < x_onset recovers the slope s up to rounding (eps y0 / d ~ 1e-13).
    d = 0.01 * L
    assert d < math.pi * P * R**3 / (2 * q)
    y0 = deflection_profile(0.0, q, L, P, R, T, E, law=law)
    yd = deflection_profile(d, q, L, P, R, T, E, law=law)
    slope_fd = (y0 - yd) / d + q / (math.pi * E * T * R**3) * d**2 / 6
    assert abs(slope_fd / tip_slope(q, L, P, R, T, E, law=law) - 1) < 1e-11


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("q", [0.155, 0.9 * Q_MAX])
def test_profile_is_clamped_at_the_root(law, q):
    # y(L) = y'(L) = 0 means y(L - d) = kappa(L) d^2 / 2 + kappa'(L) d^3 / 6 + ...; the
    # relative size of the second term is d kappa' / (3 kappa) < 1e-3 for d = 1e-5 L here.
    d = 1e-5 * L
    y = deflection_profile(L - d, q, L, P, R, T, E, law=law)
    assert abs(y / (_curvature(L, q, law) * d**2 / 2) - 1) < 1e-3


@pytest.mark.parametrize("law", LAWS)
def test_profile_is_infinite_at_and_beyond_collapse(law):
    x = np.array([0.0, 0.1, L])
    for q in (Q_MAX * (1 + 1e-12), 2 * Q_MAX):
        np.testing.assert_array_equal(deflection_profile(x, q, L, P, R, T, E, law=law), np.inf)
    assert np.all(deflection_profile(x, -2 * Q_MAX, L, P, R, T, E, law=law) == -np.inf)
    np.testing.assert_array_equal(deflection_profile(x, math.pi, 1.0, 1.0, 1.0, T, E), np.inf)


@pytest.mark.parametrize("law", LAWS)
def test_profile_is_monotone_from_tip_to_root(law):
    x = np.linspace(0, L, 400)
    y = deflection_profile(x, 0.99 * Q_MAX, L, P, R, T, E, law=law)
    assert np.all(np.diff(y) < 0)
    assert np.all(np.isfinite(y))


def test_profile_uses_the_same_universal_functions():
    # y(x) = Q L^3 / (3 pi E t R^3) [h_L - r^3 h_x - 3/2 r (g_L - r^2 g_x)], r = x / L
    q, x = 0.17, 0.2
    r = x / L
    xi = q * L / (P * R**3)
    hl, gl = deflection_factor(xi), slope_factor(xi)
    hx, gx = deflection_factor(r * xi), slope_factor(r * xi)
    expected = _classical_tip(q, L, P, R, T, E) * (hl - r**3 * hx - 1.5 * r * (gl - r**2 * gx))
    assert abs(deflection_profile(x, q, L, P, R, T, E) / expected - 1) < 1e-13


# ----------------------------------------------------------------- the collapse limit


def test_max_tip_deflection_is_infinite_under_eq1():
    assert max_tip_deflection(L, P, T, E, law="comer") == np.inf


def test_max_tip_deflection_is_the_limit_of_the_load_sweep_under_eq8(mpref):
    # p L^2 h(pi^-) / (3 E t), from y = xi p L^2 h(xi) / (3 pi E t) at xi = pi; reference
    # h(pi^-) from mpmath. The sweep approaches it like h(pi) - O(sqrt(pi - xi)).
    expected = P * L**2 * float(mpref.h_limit("seed-eq8")) / (3 * E * T)
    y_max = max_tip_deflection(L, P, T, E, law="seed-eq8")
    assert abs(y_max / expected - 1) < 1e-13
    y = tip_deflection(Q_MAX * (1 - np.logspace(-4, -12, 5)), L, P, R, T, E, law="seed-eq8")
    assert np.all(y < y_max)
    gaps = 1 - y / y_max
    assert np.all(np.diff(gaps) < 0) and gaps[-1] < 1e-5


def test_max_tip_deflection_broadcasts():
    out = max_tip_deflection(np.array([0.3, 0.357]), P, T, E, law="seed-eq8")
    assert out.shape == (2,) and out.dtype == np.float64
    assert out[1] / out[0] == pytest.approx((0.357 / 0.3) ** 2, rel=1e-14)


def test_collapse_load_matches_the_tip_deflection_pole():
    q_max = collapse_load(L, P, R)
    assert np.isfinite(tip_deflection(q_max * (1 - 1e-12), L, P, R, T, E))
    assert tip_deflection(q_max * (1 + 1e-15), L, P, R, T, E) == np.inf

"""Property-based tests (hypothesis): monotonicity in every input and the scaling laws.

The scaling laws follow from y_tip = Q L^3 / (3 pi E t R^3) h(Q L / (p R^3)) and
slope = Q L^2 / (2 pi E t R^3) g(Q L / (p R^3)): any change of inputs that keeps
xi_L = Q L / (p R^3) fixed scales y by the change of its prefactor.

    E -> lam E, or t -> lam t          y -> y / lam
    (Q, p) -> lam (Q, p)               y -> lam y,       slope -> lam slope
    (L, Q) -> (lam L, Q / lam)         y -> lam^2 y,     slope -> lam slope
    (R, p) -> (lam R, p / lam^3)       y -> y / lam^3,   slope -> slope / lam^3
    (E, t) -> (lam E, t / lam)         y -> y
    (L, R, t, Q) -> (lam L, lam R, lam t, lam^2 Q)
                                       y -> lam y,       slope -> slope (geometric similarity)
    Q -> -Q                            y -> -y
"""

import math

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from evertcal.forward import deflection_profile, tip_deflection, tip_slope

LAWS = ("comer", "seed-eq8")
EPS = np.finfo(np.float64).eps
COND_K = 4.0
"""Conditioning allowance in units of xi / (2 (pi - xi)) eps (test_universal_reference.py)."""

settings.register_profile("forward", deadline=None, max_examples=100)
settings.load_profile("forward")


def _log_uniform(nominal: float, decades: float = 2.0):
    return st.floats(-decades, decades).map(lambda e: nominal * 10.0**e)


lengths = _log_uniform(0.357)
pressures = _log_uniform(10.34e3)
radii = _log_uniform(0.0127, 1.0)
thicknesses = _log_uniform(50.8e-6)
moduli = _log_uniform(227e6)
# the load as a fraction of Q_max = pi p R^3 / L, from far below wrinkling to 1 - 1e-9
fractions = st.one_of(st.floats(1e-6, 1 - 1e-9), st.floats(-9, -1).map(lambda e: 1 - 10.0**e))
laws = st.sampled_from(LAWS)
lams = st.floats(-3, 3).map(lambda e: 10.0**e)


def _q_max(length, pressure, radius):
    return math.pi * pressure * radius**3 / length


def _rtol(q, length, pressure, radius):
    """Relative tolerance for two evaluations at the same xi_L formed with different roundings."""
    xi = q * length / (pressure * radius**3)
    return 1e-13 + COND_K * xi / (2 * (math.pi - xi)) * EPS


def _close(a, b, rtol):
    return abs(a - b) <= rtol * abs(b)


# ----------------------------------------------------------------- monotonicity


@given(lengths, pressures, radii, thicknesses, moduli, fractions, fractions, laws)
def test_increases_with_load(length, p, r, t, e, f1, f2, law):
    assume(f2 > f1 * (1 + 1e-9))
    q1, q2 = f1 * _q_max(length, p, r), f2 * _q_max(length, p, r)
    for fn in (tip_deflection, tip_slope):
        y1, y2 = fn(q1, length, p, r, t, e, law=law), fn(q2, length, p, r, t, e, law=law)
        assert np.isfinite(y2) and y2 > y1 > 0


@given(lengths, pressures, radii, thicknesses, moduli, fractions, st.floats(1e-9, 10.0), laws)
def test_increases_with_length(length2, p, r, t, e, f, stretch, law):
    length1 = length2 / (1 + stretch)
    q = f * _q_max(length2, p, r)  # below collapse at the longer length too
    y1 = tip_deflection(q, length1, p, r, t, e, law=law)
    y2 = tip_deflection(q, length2, p, r, t, e, law=law)
    assert np.isfinite(y2) and y2 > y1 > 0
    assert tip_slope(q, length2, p, r, t, e, law=law) > tip_slope(q, length1, p, r, t, e, law=law)


@given(lengths, pressures, radii, thicknesses, moduli, fractions, st.floats(1e-3, 10.0), laws)
def test_decreases_with_pressure(length, p1, r, t, e, f, rise, law):
    p2 = p1 * (1 + rise)
    q = f * _q_max(length, p1, r)
    y1 = tip_deflection(q, length, p1, r, t, e, law=law)
    y2 = tip_deflection(q, length, p2, r, t, e, law=law)
    assert y2 <= y1  # pressure only enters through h(xi_L), which is flat below wrinkling
    xi1 = q * length / (p1 * r**3)
    if xi1 > 1.7:  # h(xi) is strictly increasing once the root is well wrinkled
        assert y2 < y1


@given(lengths, pressures, radii, thicknesses, moduli, fractions, st.floats(1e-12, 10.0), laws)
def test_decreases_with_modulus_and_thickness(length, p, r, t, e, f, rise, law):
    q = f * _q_max(length, p, r)
    y = tip_deflection(q, length, p, r, t, e, law=law)
    assert tip_deflection(q, length, p, r, t, e * (1 + rise), law=law) < y
    assert tip_deflection(q, length, p, r, t * (1 + rise), e, law=law) < y


@given(lengths, pressures, radii, thicknesses, moduli, fractions, st.floats(1e-9, 10.0), laws)
def test_decreases_with_radius(length, p, r1, t, e, f, rise, law):
    q = f * _q_max(length, p, r1)
    y1 = tip_deflection(q, length, p, r1, t, e, law=law)
    assert tip_deflection(q, length, p, r1 * (1 + rise), t, e, law=law) < y1


# ----------------------------------------------------------------- scaling laws


@given(lengths, pressures, radii, thicknesses, moduli, fractions, lams, laws)
def test_deflection_times_modulus_and_thickness_is_constant(length, p, r, t, e, f, lam, law):
    q = f * _q_max(length, p, r)
    y = tip_deflection(q, length, p, r, t, e, law=law)
    # xi_L is untouched, so only the prefactor's roundings differ
    assert _close(tip_deflection(q, length, p, r, t, lam * e, law=law) * lam, y, 8 * EPS)
    assert _close(tip_deflection(q, length, p, r, lam * t, e, law=law) * lam, y, 8 * EPS)
    assert _close(tip_deflection(q, length, p, r, t / lam, lam * e, law=law), y, 8 * EPS)


@given(lengths, pressures, radii, thicknesses, moduli, fractions, lams, laws)
def test_load_and_pressure_together(length, p, r, t, e, f, lam, law):
    q = f * _q_max(length, p, r)
    rtol = _rtol(q, length, p, r)
    y = tip_deflection(q, length, p, r, t, e, law=law)
    s = tip_slope(q, length, p, r, t, e, law=law)
    assert _close(tip_deflection(lam * q, length, lam * p, r, t, e, law=law), lam * y, rtol)
    assert _close(tip_slope(lam * q, length, lam * p, r, t, e, law=law), lam * s, rtol)


@given(lengths, pressures, radii, thicknesses, moduli, fractions, lams, laws)
def test_length_and_load_inversely(length, p, r, t, e, f, lam, law):
    q = f * _q_max(length, p, r)
    rtol = _rtol(q, length, p, r)
    y = tip_deflection(q, length, p, r, t, e, law=law)
    s = tip_slope(q, length, p, r, t, e, law=law)
    assert _close(tip_deflection(q / lam, lam * length, p, r, t, e, law=law), lam**2 * y, rtol)
    assert _close(tip_slope(q / lam, lam * length, p, r, t, e, law=law), lam * s, rtol)


@given(lengths, pressures, radii, thicknesses, moduli, fractions, st.floats(-1, 1), laws)
def test_radius_and_pressure(length, p, r, t, e, f, exponent, law):
    lam = 10.0**exponent
    q = f * _q_max(length, p, r)
    rtol = _rtol(q, length, p, r)
    y = tip_deflection(q, length, p, r, t, e, law=law)
    s = tip_slope(q, length, p, r, t, e, law=law)
    y2 = tip_deflection(q, length, p / lam**3, lam * r, t, e, law=law)
    assert _close(y2, y / lam**3, rtol)
    assert _close(tip_slope(q, length, p / lam**3, lam * r, t, e, law=law), s / lam**3, rtol)


@given(lengths, pressures, radii, thicknesses, moduli, fractions, lams, laws)
def test_geometric_similarity(length, p, r, t, e, f, lam, law):
    # every length times lam and the load times lam^2 (a force is a pressure times an area)
    q = f * _q_max(length, p, r)
    rtol = _rtol(q, length, p, r)
    y = tip_deflection(q, length, p, r, t, e, law=law)
    s = tip_slope(q, length, p, r, t, e, law=law)
    scaled = (lam**2 * q, lam * length, p, lam * r, lam * t, e)
    assert _close(tip_deflection(*scaled, law=law), lam * y, rtol)
    assert _close(tip_slope(*scaled, law=law), s, rtol)
    x = 0.3 * length
    y_x = deflection_profile(x, q, length, p, r, t, e, law=law)
    y_x2 = deflection_profile(lam * x, *scaled, law=law)
    # the profile is a difference of terms of size y(0): compare on that scale
    assert abs(y_x2 - lam * y_x) <= (rtol + 16 * EPS) * lam * y


@given(lengths, pressures, radii, thicknesses, moduli, fractions, laws)
def test_negative_load_mirrors(length, p, r, t, e, f, law):
    q = f * _q_max(length, p, r)
    for fn in (tip_deflection, tip_slope):
        assert fn(-q, length, p, r, t, e, law=law) == -fn(q, length, p, r, t, e, law=law)


@given(lengths, pressures, radii, thicknesses, moduli, fractions, laws)
def test_profile_lies_between_zero_and_the_tip(length, p, r, t, e, f, law):
    q = f * _q_max(length, p, r)
    x = np.linspace(0.0, length, 33)
    y = deflection_profile(x, q, length, p, r, t, e, law=law)
    tip = tip_deflection(q, length, p, r, t, e, law=law)
    assert np.all(np.isfinite(y))
    assert np.all(y <= tip * (1 + 8 * EPS)) and np.all(y >= -8 * EPS * tip)

"""The universal functions h, g, pi c and theta0 against the mpmath reference (conftest.py).

Issue 2, section 3: ``fast`` is within 1e-12 relative error of a >= 30-digit reference
everywhere on [0, pi), apart from the conditioning of the problem near pi.
"""

import math

import mpmath as mp
import numpy as np
import pytest

from evertcal.forward import (
    curvature_factor,
    deflection_factor,
    deflection_factor_derivative,
    deflection_factor_limit,
    slope_factor,
    slope_factor_derivative,
    wrinkle_angle,
)

LAWS = ("comer", "seed-eq8")
EPS = np.finfo(np.float64).eps

ACCURACY = 1e-12
"""Relative accuracy the issue asks of ``fast`` away from collapse."""

COND_K = 4.0
"""Conditioning allowance. A function growing like (pi - xi)^(-a) has relative
condition number a xi / (pi - xi); for h and g (a = 1/2) that is the issue's
xi / (2 (pi - xi)) eps. K = 4 allows a few roundings of xi's last bit inside the
evaluator (forming pi - xi, the table variable sqrt(pi - xi))."""

PI = math.pi
HALF_PI = math.pi / 2


def _xi_points() -> np.ndarray:
    """About 40 xi_L across [0, pi), dense at wrinkling onset and near collapse."""
    below = [0.0, 0.5, 1.0, HALF_PI]  # float(pi/2) is just below the true pi/2
    onset = [np.nextafter(HALF_PI, 4.0), HALF_PI + 1e-12, HALF_PI + 1e-9, HALF_PI + 1e-6]
    split = 0.75 * PI
    middle = [1.6, 1.7, 1.8, 1.9, 2.0, 2.2, 2.3, np.nextafter(split, 0.0), split]
    middle += [np.nextafter(split, 4.0), 2.4, 2.6, 2.8, 2.9, 3.0, 3.05, 3.1, 3.12, 3.135]
    near = [PI - 10.0**-k for k in range(2, 11)]  # within 1e-10 of pi
    near += [PI * (1 - 1e-11), PI * (1 - 1e-12), PI * (1 - 1e-13)]
    return np.array(below + onset + middle + near)


XI = _xi_points()


def _allowed(xi: float, power: float) -> float:
    """ACCURACY plus the conditioning allowance for a function growing like (pi - xi)^-power."""
    return ACCURACY + COND_K * power * xi / (PI - xi) * EPS


# ----------------------------------------------------------------- the reference itself


@pytest.mark.parametrize("law", LAWS)
def test_reference_agrees_with_direct_integration_in_xi(mpref, law):
    # Independent check of the phi substitution in the reference: integrate s^2 c(s) in xi
    # itself, with theta0 from a root solve of seed eq. 2 at every node (mpmath, 30 digits).
    xi_l = 2.5
    with mp.workdps(30):

        def theta0(s):
            def rel(th):
                num = mp.pi * (2 * mp.pi - 2 * th + mp.sin(2 * th))
                return num / (4 * (mp.sin(th) + (mp.pi - th) * mp.cos(th))) - s

            # bracketing solve: eq. 2 is flat at theta0 = 0, where c no longer depends on it
            bracket = (mp.mpf(0), mp.pi - mp.mpf("1e-3"))
            return mp.findroot(rel, bracket, solver="illinois", verify=False)

        def c(s):
            th = theta0(s)
            sin_term = mp.sin(2 * th) if law == "comer" else mp.sin(th)
            return 2 / (2 * mp.pi - 2 * th + sin_term)

        i2 = (mp.pi / 2) ** 3 / (3 * mp.pi) + mp.quad(lambda s: s**2 * c(s), [mp.pi / 2, xi_l])
        h_direct = 3 * mp.pi * i2 / mp.mpf(xi_l) ** 3
    # The xi route loses digits where eq. 2 is flat (theta0 -> 0 at the lower end); it
    # still agrees far below double rounding, which is all the reference is used for.
    assert mpref.rel_error(h_direct, mpref.h(xi_l, law)) < 1e-17


def test_reference_has_the_collapse_asymptote(mpref):
    # Analytic limit (derived in conftest.py): under eq. 1, h sqrt(1 - xi/pi) -> 9 pi / (10 sqrt 10)
    # with a next-order correction O(sqrt(pi - xi)); at pi - xi = 1e-40 that is O(1e-20).
    with mp.workdps(mpref.dps):
        pmx = mp.mpf(10) ** -40
        value = mpref.h_pmx(pmx, "comer") * mp.sqrt(pmx / mp.pi)
        limit = 9 * mp.pi / (10 * mp.sqrt(10))
        assert abs(value / limit - 1) < 1e-18


def test_reference_below_wrinkling_is_exactly_one(mpref):
    for law in LAWS:
        assert mpref.h(1.0, law) == 1
        assert mpref.g(HALF_PI, law) == 1


# ----------------------------------------------------------------- fast against the reference


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize(
    ("name", "fast", "ref"),
    [("h", deflection_factor, "h"), ("g", slope_factor, "g")],
)
def test_fast_matches_reference(mpref, law, name, fast, ref):
    # Reference: mpmath in the test (conftest.py), at the exact doubles in XI.
    values = fast(XI, law)
    assert values.dtype == np.float64 and values.shape == XI.shape
    reference = getattr(mpref, ref)
    errors = np.array(
        [mpref.rel_error(v, reference(x, law)) for v, x in zip(values, XI, strict=True)]
    )
    allowed = np.array([_allowed(x, 0.5) for x in XI])
    worst = int(np.argmax(errors / allowed))
    assert np.all(errors <= allowed), (
        f"{name} ({law}) at xi = {XI[worst]!r}: relative error {errors[worst]:.3g} "
        f"> {allowed[worst]:.3g}"
    )


@pytest.mark.parametrize("law", LAWS)
def test_fast_scalar_calls_match_the_vectorised_call(law):
    vector = deflection_factor(XI, law)
    scalars = np.array([deflection_factor(float(x), law) for x in XI])
    np.testing.assert_array_equal(vector, scalars)


def test_wrinkle_angle_matches_reference(mpref):
    # theta0 ~ sqrt(xi - pi/2) at onset and pi - theta0 ~ sqrt(pi - xi) at collapse: each
    # end has relative condition number xi / (2 |xi - end|) in the quantity that vanishes.
    theta = wrinkle_angle(XI)
    for value, x in zip(theta, XI, strict=True):
        ref = mpref.theta0(x)
        err = abs(float(value) - float(ref)) if ref == 0 else float(abs(mp.mpf(value) - ref))
        if x <= HALF_PI:
            assert value == 0.0
            continue
        phi = float(mp.pi - ref)
        allowed = ACCURACY * float(ref) + COND_K * EPS * (
            x / (2 * (x - HALF_PI)) * float(ref) + x / (2 * (PI - x)) * phi
        )
        assert err <= allowed, f"theta0 at xi = {x!r}: error {err:.3g} > {allowed:.3g}"


@pytest.mark.parametrize(("law", "power"), [("comer", 1.5), ("seed-eq8", 0.5)])
def test_curvature_factor_matches_reference(mpref, law, power):
    # pi c grows like (pi - xi)^(-3/2) under eq. 1 and like (pi - xi)^(-1/2) under eq. 8.
    values = curvature_factor(XI, law)
    for value, x in zip(values, XI, strict=True):
        err = mpref.rel_error(value, mpref.pc(x, law))
        assert err <= _allowed(x, power), f"pi c ({law}) at xi = {x!r}: {err:.3g}"


# ----------------------------------------------------------------- derivatives


DERIVATIVE_XI = [1.8, 2.5, 3.0, 3.1, PI - 1e-6]


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize(
    ("quantity", "function"),
    [("h", deflection_factor_derivative), ("g", slope_factor_derivative)],
)
def test_closed_form_derivative_matches_reference_difference(mpref, law, quantity, function):
    # Reference: central difference of the mpmath h (or g) with step 1e-12 at 50 digits;
    # truncation ~ 1e-24 (pi - xi)^-2 relative, far below the tolerance. The derivative
    # grows like (pi - xi)^(-3/2), hence power 3/2 in the allowance.
    ref = mpref.h_pmx if quantity == "h" else mpref.g_pmx
    values = function(np.array(DERIVATIVE_XI), law)
    with mp.workdps(mpref.dps):
        step = mp.mpf(10) ** -12
        for value, x in zip(values, DERIVATIVE_XI, strict=True):
            pmx = mpref.pmx(x)
            diff = (ref(pmx - step, law) - ref(pmx + step, law)) / (2 * step)
            err = mpref.rel_error(value, diff)
            assert err <= _allowed(x, 1.5), f"d{quantity}/dxi ({law}) at {x!r}: {err:.3g}"


@pytest.mark.parametrize("law", LAWS)
def test_derivatives_below_wrinkling_odd_and_infinite_at_collapse(law):
    xi = np.array([0.0, 0.7, HALF_PI])
    for function in (deflection_factor_derivative, slope_factor_derivative):
        np.testing.assert_array_equal(function(xi, law), 0.0)
        x = np.array([1.9, 2.7, 3.1])
        np.testing.assert_array_equal(function(-x, law), -function(x, law))
        assert np.all(function(x, law) > 0)
        np.testing.assert_array_equal(function(np.array([PI, 4.0]), law), np.inf)


@pytest.mark.parametrize("law", LAWS)
def test_derivative_is_the_leibniz_rule(law):
    # dh/dxi = (3 / xi) (pi c - h) and dg/dxi = (2 / xi) (pi c - g): the calibration layer
    # relies on these being the derivatives of the same tabulated h and g.
    xi = np.linspace(1.6, 3.14, 200)
    pc = curvature_factor(xi, law)
    np.testing.assert_allclose(
        deflection_factor_derivative(xi, law),
        3 / xi * (pc - deflection_factor(xi, law)),
        rtol=1e-13,
    )
    np.testing.assert_allclose(
        slope_factor_derivative(xi, law), 2 / xi * (pc - slope_factor(xi, law)), rtol=1e-13
    )


# ----------------------------------------------------------------- limits and edges


def test_limit_is_infinite_under_eq1_and_the_reference_value_under_eq8(mpref):
    assert deflection_factor_limit("comer") == math.inf
    limit = deflection_factor_limit("seed-eq8")
    # Reference: mpmath h at phi_L = 0 (xi_L = pi). h is bounded there, so no conditioning.
    assert mpref.rel_error(limit, mpref.h_limit("seed-eq8")) <= ACCURACY
    # and it is the limit of the function itself: h(pi - d) = h(pi) - O(sqrt(d))
    approach = float(deflection_factor(PI * (1 - 1e-14), "seed-eq8"))
    assert approach < limit
    assert (limit - approach) / limit < 1e-6


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("function", [deflection_factor, slope_factor, curvature_factor])
def test_edges_of_the_domain(law, function):
    assert function(0.0, law) == 1.0
    assert function(HALF_PI, law) == 1.0
    x = np.array([0.3, 1.7, 2.9, 3.14159])
    np.testing.assert_array_equal(function(-x, law), function(x, law))  # only |xi| matters
    out = function(np.array([PI, 3.5, 1e300, np.inf]), law)
    np.testing.assert_array_equal(out, np.inf)


def test_wrinkle_angle_edges():
    np.testing.assert_array_equal(wrinkle_angle(np.array([0.0, 1.0, HALF_PI])), 0.0)
    np.testing.assert_array_equal(wrinkle_angle(np.array([PI, 4.0, np.inf])), PI)
    x = np.array([1.6, 2.4, 3.1])
    np.testing.assert_array_equal(wrinkle_angle(-x), wrinkle_angle(x))
    theta = wrinkle_angle(np.linspace(HALF_PI, PI, 1001))
    assert np.all(np.diff(theta) >= 0)
    assert np.all((theta >= 0) & (theta <= PI))


def test_shapes_and_dtypes_are_preserved():
    x = np.linspace(0, 3, 12).reshape(3, 4)
    for function in (deflection_factor, slope_factor, curvature_factor, wrinkle_angle):
        out = function(x)
        assert out.shape == (3, 4) and out.dtype == np.float64
        assert np.ndim(function(2.0)) == 0
    assert deflection_factor(np.float32(2.5)).dtype == np.float64
    assert deflection_factor([2.0, 2.5]).shape == (2,)

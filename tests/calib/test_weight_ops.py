"""The weighted tip-deflection Op: values against forward, gradient against differences."""

from __future__ import annotations

import numpy as np
import pytensor
import pytensor.tensor as pt
import pytest
from pytensor.compile.mode import Mode

from evertcal import forward
from evertcal.calib import weight_ops

LAWS = ("comer", "seed-eq8")
LINKERS = {"numba": "NUMBA", "py": Mode(linker="py")}
VALUE_RTOL = 1e-12  # same tables and quadrature nodes as the forward model: rounding only
# central differences of step 1e-6 on a function with curvature O(1 / (pi - xi)^(5/2)):
# truncation ~ step^2 F''' and rounding ~ eps / step, both below 1e-6 away from collapse
FD_RTOL = 1e-6
STEP = 1e-6


def _grid():
    rng = np.random.default_rng(11)
    a = rng.uniform(0.0, 3.1, 400)
    b = rng.uniform(0.0, 2.0, 400)
    keep = (a + b < 3.1) & (b > 2 * STEP)
    a, b = a[keep], b[keep]
    # pieces that exercise each branch: unwrinkled, onset side only, both sides, sag wrinkled
    extra_a = np.array([0.3, 1.0, 1.7, 2.2, 2.9, 0.1, 0.0, 1.0])
    extra_b = np.array([0.2, 0.4, 0.1, 0.5, 0.2, 1.8, 1.2, 1.6])
    return np.concatenate([a, extra_a]), np.concatenate([b, extra_b])


A, B = _grid()


@pytest.fixture(scope="module")
def compiled():
    a, b = pt.dvector("a"), pt.dvector("b")
    out = {}
    for law in LAWS:
        f, fa, fb = weight_ops.WeightedTipOp(law)(a, b)
        ga, gb = pytensor.grad(f.sum(), [a, b])
        for name, mode in LINKERS.items():
            out[law, name] = pytensor.function([a, b], [f, fa, fb, ga, gb], mode=mode)
    return out


def _forward_f(a, b, law):
    # p L^2 / (E t) F(A, B) with p = L = E = t = R = 1: Q = A, w = 2 B
    return forward.tip_deflection(a, 1.0, 1.0, 1.0, 1.0, 1.0, law=law, weight_per_length=2 * b)


@pytest.mark.parametrize("linker", LINKERS)
@pytest.mark.parametrize("law", LAWS)
def test_value_equals_the_forward_models_weighted_deflection(compiled, law, linker):
    f = compiled[law, linker](A, B)[0]
    np.testing.assert_allclose(f, _forward_f(A, B, law), rtol=VALUE_RTOL, atol=0)


@pytest.mark.parametrize("law", LAWS)
def test_value_in_physical_units_equals_forward(law):
    # the seed's everted LDPE tube, 0.07 N/m of wall and tail, loads up to 90 % of collapse
    L, p, R, t, E, w = 0.357, 10.34e3, 0.0127, 50.8e-6, 227e6, 0.07
    q = np.linspace(0.0, 0.9, 10) * (np.pi * p * R**3 - w * L * L / 2) / L
    a, b = q * L / (p * R**3), np.full(q.shape, w * L * L / (2 * p * R**3))
    f = weight_ops.weighted_deflection(a, b, law).eval()
    y = forward.tip_deflection(q, L, p, R, t, E, law=law, weight_per_length=w)
    np.testing.assert_allclose(p * L * L / (E * t) * f, y, rtol=VALUE_RTOL, atol=1e-18)


@pytest.mark.parametrize("law", LAWS)
def test_gradient_equals_central_differences(compiled, law):
    fn = compiled[law, "numba"]
    _, fa, fb, ga, gb = fn(A, B)
    np.testing.assert_array_equal(ga, fa)  # the pullback reads the derivative outputs
    np.testing.assert_array_equal(gb, fb)
    fd_a = (_forward_f(A + STEP, B, law) - _forward_f(np.maximum(A - STEP, 0), B, law)) / (
        A + STEP - np.maximum(A - STEP, 0)
    )
    fd_b = (_forward_f(A, B + STEP, law) - _forward_f(A, B - STEP, law)) / (2 * STEP)
    inner = A > STEP  # one-sided at A = 0: first-order, compared more loosely
    np.testing.assert_allclose(fa[inner], fd_a[inner], rtol=FD_RTOL)
    np.testing.assert_allclose(fa[~inner], fd_a[~inner], rtol=1e-4)
    np.testing.assert_allclose(fb, fd_b, rtol=FD_RTOL, atol=1e-9)


@pytest.mark.parametrize("law", LAWS)
def test_without_weight_it_is_the_weightless_law(compiled, law):
    # F(A, 0) = A h(A) / (3 pi), dF/dA = (3 pi c - 2 h) / (3 pi) = (h + A h'(A)) / (3 pi)
    a = np.linspace(0.0, 3.14, 200)
    f, fa, fb, _, _ = compiled[law, "numba"](a, np.zeros_like(a))
    h = forward.deflection_factor(a, law)
    dh = forward.deflection_factor_derivative(a, law)
    np.testing.assert_allclose(f, a * h / (3 * np.pi), rtol=1e-14, atol=0)
    np.testing.assert_allclose(fa, (h + a * dh) / (3 * np.pi), rtol=1e-11)
    # dF/dB at B = 0 from a one-sided difference of the forward model (first order: its
    # error is 1e-7 F_BB / 2, which grows just above the onset pi/2, where F_BB is large;
    # the absolute tolerance covers that against |dF/dB| up to 0.1)
    fd = (_forward_f(a, np.full(a.shape, 1e-7), law) - _forward_f(a, 0 * a, law)) / 1e-7
    np.testing.assert_allclose(fb[a < 3.0], fd[a < 3.0], rtol=1e-5, atol=1e-8)
    assert np.all(fb[a <= np.pi / 2] == 0.0)  # unwrinkled: the sag's moment cancels


def test_edges_nan_and_collapse(compiled):
    a = np.array([np.nan, 0.5, 2.0, 3.0, 0.0])
    b = np.array([0.1, np.nan, 1.2, 0.5, 0.0])
    f, fa, fb, _, _ = compiled["comer", "numba"](a, b)
    assert np.isnan(f[:2]).all() and np.isnan(fa[:2]).all() and np.isnan(fb[:2]).all()
    assert np.isposinf(f[2:4]).all() and np.isposinf(fb[2:4]).all()  # A + B >= pi
    assert f[4] == 0.0 and fa[4] == pytest.approx(1 / (3 * np.pi), rel=1e-15)


def test_broadcasts_and_rejects_mismatched_ranks():
    f = weight_ops.weighted_deflection(np.array([[1.0], [2.0]]), np.array([0.1, 0.2, 0.3]))
    assert f.eval().shape == (2, 3)
    with pytest.raises(ValueError, match="same ndim"):
        weight_ops.WeightedTipOp()(pt.dvector(), pt.dmatrix())
    with pytest.raises(ValueError, match="law must be"):
        weight_ops.WeightedTipOp("eq9")

"""The self-weight Op's marker deflection: P(A, B, r0) and its gradient.

References:
- the forward model's weighted profile (:func:`evertcal.forward.deflection_profile` with
  ``weight_per_length``), an independent implementation of the same integral (numpy,
  per node);
- an mpmath quadrature written here, in r along the tube (not in the wrinkle angle, as
  tests/forward/test_weight.py integrates): int_r0^1 (r - r0) m c(m) dr with
  m = A r + B r^2 and c(m) from the wrinkle relation (seed eq. 2) solved for the
  angle by bisection and the Illinois method, the interval split at the onset of
  wrinkling;
- the weightless model's profile h_L - r^3 h_x - 3/2 r (g_L - r^2 g_x) (calib/model.py)
  at w = 0, and the tip deflection's Op at r0 = 0.
"""

from __future__ import annotations

import functools

import mpmath as mp
import numpy as np
import pytensor
import pytensor.tensor as pt
import pytest
from pytensor.compile.mode import Mode

from evertcal import forward
from evertcal.calib import ops as weightless_ops
from evertcal.calib.weight_ops import WeightedTipOp, weighted_deflection, weighted_profile

LAWS = ("comer", "seed-eq8")
LINKERS = {"numba": "NUMBA", "py": Mode(linker="py")}
ACCURACY = 1e-10  # issue 11: against mpmath, relative, away from collapse
VALUE_RTOL = 1e-12  # same tables and nodes as the forward model: rounding only
FD_RTOL = 1e-6  # central differences of step STEP (see tests/calib/test_weight_ops.py)
STEP = 1e-6
DPS = 30


def _grid():
    rng = np.random.default_rng(5)
    a = rng.uniform(0.0, 3.1, 300)
    b = rng.uniform(0.0, 2.0, 300)
    r0 = rng.uniform(0.0, 1.0, 300)
    keep = (a + b < 3.1) & (b > 2 * STEP)
    # each branch: unwrinkled span, marker in the wrinkled part (xi_a > pi/2) on the
    # onset side and on the collapse side, the sag itself wrinkled (B > pi/2), the tip
    extra = np.array(
        [
            (0.3, 0.2, 0.5),
            (2.0, 0.3, 0.8),
            (2.6, 0.4, 0.5),
            (2.9, 0.1, 0.95),
            (0.5, 1.8, 0.3),
            (1.0, 1.7, 0.9),
            (2.2, 0.5, 0.0),
            (1.5, 1.2, 1.0),
        ]
    ).T
    return tuple(np.concatenate([v[keep], e]) for v, e in zip((a, b, r0), extra, strict=True))


A, B, R0 = _grid()


@pytest.fixture(scope="module")
def compiled():
    a, b, c = pt.dvector("a"), pt.dvector("b"), pt.dvector("c")
    out = {}
    for law in LAWS:
        f, fa, fb = WeightedTipOp(law, "profile")(a, b, c)
        ga, gb = pytensor.grad(f.sum(), [a, b])
        for name, mode in LINKERS.items():
            out[law, name] = pytensor.function([a, b, c], [f, fa, fb, ga, gb], mode=mode)
    return out


def _forward_p(a, b, r0, law):
    # p L^2 / (E t) P(A, B, r0) with p = L = E = t = R = 1: Q = A, w = 2 B, x0 = r0
    return forward.deflection_profile(
        r0, a, 1.0, 1.0, 1.0, 1.0, 1.0, law=law, weight_per_length=2 * b
    )


# --------------------------------------------------------------------------- mpmath reference


def _xi_of(phi):
    """Seed eq. 2 with phi = pi - theta0: xi decreases from pi (phi -> 0) to pi/2 (phi = pi)."""
    return mp.pi * (2 * phi - mp.sin(2 * phi)) / (4 * (mp.sin(phi) - phi * mp.cos(phi)))


def _c(m, law):
    if m <= mp.pi / 2:
        return 1 / mp.pi
    lo, hi = mp.mpf(10) ** -12, +mp.pi
    for _ in range(30):  # bisection to a bracket of 3e-9, then the Illinois method
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if _xi_of(mid) > m else (lo, mid)
    phi = mp.findroot(lambda v: _xi_of(v) - m, (lo, hi), solver="illinois", verify=False)
    if law == "comer":
        return 2 / (2 * phi - mp.sin(2 * phi))
    return 2 / (2 * phi + mp.sin(phi))


@functools.cache
def _total(a, b, r0, law):
    """Int_r0^1 (r - r0) m c(m) dr, m = A r + B r^2 (the total, from the root's tangent)."""
    with mp.workdps(DPS):
        a, b, r0 = mp.mpf(a), mp.mpf(b), mp.mpf(r0)

        def f(r):
            m = a * r + b * r * r
            return (r - r0) * m * _c(m, law)

        pts = [r0]
        if a + b > mp.pi / 2:  # split at the onset, r_w: A r + B r^2 = pi / 2
            rw = mp.pi / (a + mp.sqrt(a * a + 2 * b * mp.pi))
            if rw > r0:
                pts.append(rw)
        return mp.quad(f, [*pts, mp.mpf(1)])


def _reference(a, b, r0, law):
    """P(A, B, r0): the loaded less the unloaded, sagging tube."""
    with mp.workdps(DPS):
        return _total(a, b, r0, law) - _total(0.0, b, r0, law)


CASES = [
    # (A, B): tip load with the seed's weight share, heavier, the sag wrinkled, near collapse
    (2.0, 0.15),
    (2.6, 0.45),
    (1.2, 1.7),
    (0.4, 2.2),
    (3.0, 0.1),
]


@pytest.mark.parametrize("r0", [0.0, 0.3, 0.6, 0.85, 0.95])
@pytest.mark.parametrize("a, b", CASES)
def test_value_matches_mpmath(a, b, r0):
    p = WeightedTipOp("comer", "profile")(np.array([a]), np.array([b]), np.array([r0]))[0]
    ref = _reference(a, b, r0, "comer")
    with mp.workdps(DPS):
        # where the unloaded tube is itself wrinkled the difference loses
        # log10(sag / difference) digits (forward/weight.py)
        lost = max(1.0, float(abs(_total(0.0, b, r0, "comer") / ref)))
        assert float(abs(mp.mpf(float(p.eval()[0])) - ref) / abs(ref)) <= ACCURACY * lost


def test_the_printed_eq8_law_matches_mpmath():
    a, b = np.array([2.4, 2.4]), np.array([0.5, 0.5])
    r0 = np.array([0.2, 0.7])
    p = WeightedTipOp("seed-eq8", "profile")(a, b, r0)[0].eval()
    for k in range(2):
        ref = _reference(a[k], b[k], r0[k], "seed-eq8")
        with mp.workdps(DPS):
            assert float(abs(mp.mpf(float(p[k])) - ref) / ref) <= ACCURACY


# --------------------------------------------------------------------------- forward model


@pytest.mark.parametrize("linker", LINKERS)
@pytest.mark.parametrize("law", LAWS)
def test_value_equals_the_forward_models_weighted_profile(compiled, law, linker):
    p = compiled[law, linker](A, B, R0)[0]
    want = _forward_p(A, B, R0, law)
    # relative to the tip deflection: near the root a marker is a difference of nearby
    # numbers in both paths, and the relative agreement degrades like eps / (1 - r0)^2
    tip = _forward_p(A, B, 0 * A, law)
    assert np.all(np.abs(p - want) <= VALUE_RTOL * tip)
    away = R0 < 0.9
    np.testing.assert_allclose(p[away], want[away], rtol=VALUE_RTOL, atol=0)


@pytest.mark.parametrize("law", LAWS)
def test_at_the_tip_it_is_the_tip_op_and_at_the_root_zero(compiled, law):
    p, pa, pb, _, _ = compiled[law, "numba"](A, B, 0 * A)
    f, fa, fb = (v.eval() for v in WeightedTipOp(law)(A, B))
    np.testing.assert_allclose(p, f, rtol=1e-12)
    np.testing.assert_allclose(pa, fa, rtol=1e-10)
    np.testing.assert_allclose(pb, fb, rtol=1e-10, atol=1e-12)
    root = compiled[law, "numba"](A, B, 1 + 0 * A)
    assert np.all(np.abs(root[0]) <= 1e-15 * f)


@pytest.mark.parametrize("law", LAWS)
def test_gradient_equals_central_differences(compiled, law):
    fn = compiled[law, "numba"]
    _, pa, pb, ga, gb = fn(A, B, R0)
    np.testing.assert_array_equal(ga, pa)  # the pullback reads the derivative outputs
    np.testing.assert_array_equal(gb, pb)
    lo = np.maximum(A - STEP, 0)
    fd_a = (fn(A + STEP, B, R0)[0] - fn(lo, B, R0)[0]) / (A + STEP - lo)
    fd_b = (fn(A, B + STEP, R0)[0] - fn(A, B - STEP, R0)[0]) / (2 * STEP)
    inner = A > STEP  # one-sided at A = 0: first order
    # an absolute floor of the tip's derivative: markers near the root have values and
    # derivatives of order (1 - r0)^2, whose differences keep only the tip's digits
    tip = fn(A, B, 0 * A)
    err_a = np.abs(pa - fd_a) - FD_RTOL * np.abs(fd_a)
    assert np.all(err_a[inner] <= 1e-9 * np.abs(tip[1][inner]))
    assert np.all(np.abs(pa - fd_a)[~inner] <= 1e-4 * np.abs(fd_a[~inner]))
    np.testing.assert_allclose(pb, fd_b, rtol=FD_RTOL, atol=1e-9)


def test_gradient_wrt_the_position_is_not_implemented():
    a, b, c = pt.dvector("a"), pt.dvector("b"), pt.dvector("c")
    f = weighted_profile(a, b, c)
    ga, gb = pytensor.grad(f.sum(), [a, b])  # A and B are differentiable with r0 present
    assert ga is not None and gb is not None
    with pytest.raises(pytensor.gradient.NullTypeGradError, match="r0"):
        pytensor.grad(f.sum(), c)


# --------------------------------------------------------------------------- without weight


@pytest.mark.parametrize("law", LAWS)
def test_without_weight_it_is_the_models_weightless_profile(compiled, law):
    # the weightless model's marker, as calib/model.py builds it from the universal Ops:
    # A / (3 pi) (h_L - r^3 h_x - 3/2 r (g_L - r^2 g_x))
    a = np.repeat(np.linspace(0.0, 3.14, 60), 5)
    r = np.tile([0.0, 0.2, 0.5, 0.8, 0.97], 60)
    av, rv = pt.dvector("a"), pt.dvector("r")
    hl = weightless_ops.deflection_factor(av, law)
    gl = weightless_ops.slope_factor(av, law)
    hx = weightless_ops.deflection_factor(rv * av, law)
    gx = weightless_ops.slope_factor(rv * av, law)
    shape = hl - rv**3 * hx - 1.5 * rv * (gl - rv * rv * gx)
    model = pytensor.function([av, rv], av / (3 * np.pi) * shape)(a, r)
    p, pa, pb, _, _ = compiled[law, "numba"](a, np.zeros_like(a), r)
    tip = a * forward.deflection_factor(a, law) / (3 * np.pi)
    assert np.all(np.abs(p - model) <= 1e-14 * tip)
    # dP/dA from h + A h'(A) and g + A g'(A) at A and A r0 (forward's derivatives)
    d = forward.deflection_factor_derivative
    s = forward.slope_factor_derivative
    h, g = forward.deflection_factor, forward.slope_factor
    ax = a * r
    want = (h(a, law) + a * d(a, law) - r**3 * (h(ax, law) + ax * d(ax, law))) / (3 * np.pi)
    want -= r * (g(a, law) + a * s(a, law) - r * r * (g(ax, law) + ax * s(ax, law))) / (2 * np.pi)
    np.testing.assert_allclose(pa, want, rtol=1e-10, atol=1e-12)
    assert np.all(pb[a <= np.pi / 2] == 0.0)  # unwrinkled: the sag's moment cancels


def test_edges_nan_collapse_and_no_load(compiled):
    a = np.array([np.nan, 0.5, 0.5, 2.0, 3.0, 0.0])
    b = np.array([0.1, np.nan, 0.1, 1.2, 0.5, 1.8])
    r0 = np.array([0.5, 0.5, np.nan, 0.5, 0.2, 0.3])
    p, pa, pb, _, _ = compiled["comer", "numba"](a, b, r0)
    assert np.isnan(p[:3]).all() and np.isnan(pa[:3]).all() and np.isnan(pb[:3]).all()
    assert np.isposinf(p[3:5]).all() and np.isposinf(pb[3:5]).all()  # A + B >= pi
    assert p[5] == 0.0 and pa[5] > 0  # no load, no deflection from the sagging state


def test_broadcasts_and_checks_its_inputs():
    p = weighted_profile(np.array([[1.0], [2.0]]), np.array([0.1, 0.2, 0.3]), 0.5)
    assert p.eval().shape == (2, 3)
    with pytest.raises(ValueError, match=r"quantity 'profile' takes 3 inputs \(A, B, r0\), got 2"):
        WeightedTipOp("comer", "profile")(pt.dvector(), pt.dvector())
    with pytest.raises(ValueError, match=r"quantity 'tip' takes 2 inputs \(A, B\), got 3"):
        WeightedTipOp("comer", "tip")(pt.dvector(), pt.dvector(), pt.dvector())
    with pytest.raises(ValueError, match="same ndim"):
        WeightedTipOp("comer", "profile")(pt.dvector(), pt.dvector(), pt.dmatrix())
    assert weighted_deflection(1.0, 0.1).eval() > 0  # the tip's two-input form is unchanged

"""Self-weight: the cantilever under a tip load Q and a uniform weight w per length.

Reference values come from
- an mpmath quadrature written here (below), independent of ``evertcal.forward``: the
  curvature kappa = M c(M / p R^3) / (E t R^3) with M = Q x + w x^2 / 2 (seed eq. 1 with
  the local moment) is integrated over the wrinkled part of the tube in the variable
  phi = pi - theta0, in which the wrinkle relation (seed eq. 2) is explicit, by mpmath's
  tanh-sinh quadrature on geometrically split intervals; the unwrinkled part is the exact
  polynomial integral;
- the classical beam (w L^4 / (8 E I), w L^3 / (6 E I) and the uniform-load profile,
  with I = pi R^3 t) below wrinkling;
- the weightless model (w = 0), which must be reproduced bit for bit.
"""

import functools
import math
import os
import subprocess
import sys
import textwrap

import mpmath as mp
import numpy as np
import pytest

from evertcal.forward import (
    collapse_length,
    collapse_load,
    collapse_margin,
    collapse_pressure,
    deflection_profile,
    root_stress,
    tip_deflection,
    tip_pose,
    tip_slope,
)
from evertcal.forward import universal as universal_module
from evertcal.forward.weight import self_weight_tip_deflection

EPS = np.finfo(np.float64).eps
R, T, P, E = 0.0127, 50.8e-6, 10.34e3, 227e6  # the seed's LDPE tube
L = 0.357
W = 0.07  # issue 11: two layers of 50.8 um LDPE, about 0.07 N/m
P3 = P * R**3

ACCURACY = 1e-10
"""Issue 11: agreement with the mpmath quadrature, relative, away from collapse."""
CLASSICAL = 1e-13
"""Below wrinkling the result is the classical beam to rounding."""
COND_K = 8.0
"""Conditioning allowance near collapse, in units of xi_L / (2 (pi - xi_L)) eps: forming
A and B from Q, w, L, p and R rounds about eight times."""

DPS = 30
"""Working digits of the reference: 30 digits agree with a 40-digit run to 2e-20 relative at
the conditioning limit (1 - 1e-6 of collapse), ten orders below the tightest tolerance."""


# --------------------------------------------------------------------------- mpmath reference


def _xi_and_slope(phi):
    """(xi(phi), -dxi/dphi) from seed eq. 2 with phi = pi - theta0."""
    n = 2 * phi - mp.sin(2 * phi)
    d = mp.sin(phi) - phi * mp.cos(phi)
    dn, dd = 4 * mp.sin(phi) ** 2, phi * mp.sin(phi)
    return mp.pi * n / (4 * d), -mp.pi * (dn * d - n * dd) / (4 * d * d)


def _c(phi, law):
    """C (not times pi): eq. 1 (sin 2 theta0) or the printed eq. 8 (sin theta0)."""
    if law == "comer":
        return 2 / (2 * phi - mp.sin(2 * phi))
    return 2 / (2 * phi + mp.sin(phi))


def _phi_of_xi(xi):
    """Phi in (0, pi) with xi(phi) = xi, by bisection then Newton (xi decreases in phi)."""
    lo, hi = mp.mpf(10) ** (-DPS // 2), +mp.pi
    for _ in range(60):
        mid = (lo + hi) / 2
        if _xi_and_slope(mid)[0] > xi:
            lo = mid
        else:
            hi = mid
    phi = (lo + hi) / 2
    for _ in range(8):
        x, s = _xi_and_slope(phi)
        phi += (x - xi) / s
    return phi


@functools.cache
def _reference(A, B, kind, r0=0, law="comer"):
    """Int r m c dr (tip), int m c dr (slope) or int_r0^1 (r - r0) m c dr, m = A r + B r^2.

    Cached for the session: both evaluators (the ``path`` fixture) and the profile tests
    (the tip beside each position) are checked against one computation of each integral.
    """
    with mp.workdps(DPS):
        A, B, r0 = mp.mpf(A), mp.mpf(B), mp.mpf(r0)

        def r_of(xi):
            return 2 * xi / (A + mp.sqrt(A * A + 4 * B * xi))

        def weight(r):  # the kernel K(r): the moment arm of y
            return {"tip": r, "slope": mp.mpf(1), "profile": r - r0}[kind]

        xil = A + B
        rw = r_of(mp.pi / 2) if xil > mp.pi / 2 else mp.mpf(1)
        lo = r0 if kind == "profile" else mp.mpf(0)
        # unwrinkled part, exact: int_lo^min(rw, 1) K(r) (A r + B r^2) / pi dr
        total = mp.mpf(0)
        if lo < rw:
            total += mp.quad(lambda r: weight(r) * (A * r + B * r * r) / mp.pi, [lo, rw])
        xia = max(A * lo + B * lo * lo, mp.pi / 2)
        if xil > xia:
            phil = _phi_of_xi(xil)
            phia = mp.pi if xia == mp.pi / 2 else _phi_of_xi(xia)

            def f(phi):
                xi, s = _xi_and_slope(phi)
                r = r_of(xi)
                return weight(r) * xi * _c(phi, law) * s / mp.sqrt(A * A + 4 * B * xi)

            pts = [phil]
            while pts[-1] * 2 < phia:
                pts.append(pts[-1] * 2)
            pts.append(phia)
            total += mp.quad(f, pts)
        return total


def _dimensionless(Q, w, length=L, p=P, radius=R):
    """(A, B) from the exact double inputs, in mpmath."""
    with mp.workdps(DPS):
        p3 = mp.mpf(p) * mp.mpf(radius) ** 3
        return mp.mpf(Q) * length / p3, mp.mpf(w) * mp.mpf(length) ** 2 / (2 * p3)


def _ref_tip(Q, w, relative, law="comer", length=L, p=P):
    A, B = _dimensionless(Q, w, length, p)
    with mp.workdps(DPS):
        y = _reference(A, B, "tip", law=law)
        if relative:
            y -= _reference(0, B, "tip", law=law)
        return y * p * mp.mpf(length) ** 2 / (mp.mpf(E) * T)


def _ref_slope(Q, w, relative, law="comer", length=L, p=P):
    A, B = _dimensionless(Q, w, length, p)
    with mp.workdps(DPS):
        s = _reference(A, B, "slope", law=law)
        if relative:
            s -= _reference(0, B, "slope", law=law)
        return s * p * mp.mpf(length) / (mp.mpf(E) * T)


def _rel(value, ref) -> float:
    with mp.workdps(DPS):
        return float(abs(mp.mpf(float(value)) - ref) / abs(ref))


def _allowance(Q, w, length=L, p=P) -> float:
    A, B = (float(v) for v in _dimensionless(Q, w, length, p))
    xi = A + B
    return max(ACCURACY, COND_K * xi / (2 * (math.pi - xi)) * EPS)


# Root moment fractions of pi p R^3 and weight fractions of the root moment: pure tip
# load is the weightless model, pure weight the unloaded tube, and the fractions run from
# just past wrinkling (1/2) to within 1e-6 of collapse.
FRACTIONS = [0.55, 0.7, 0.8, 0.9, 0.99, 1 - 1e-4, 1 - 1e-6]
WEIGHT_SHARES = [1e-3, 0.07, 0.3, 0.6, 0.95, 1.0]


def _loads(fraction, share, length=L, p=P):
    """(Q, w) with root moment fraction * pi p R^3 of which ``share`` is the weight's."""
    m = fraction * math.pi * p * R**3
    w = 2 * share * m / length**2
    return (1 - share) * m / length, w


@pytest.fixture(params=["compiled", "numpy"])
def path(request, monkeypatch):
    """Both evaluators: the numba kernel (when present) and the numpy twin."""
    if request.param == "numpy":
        monkeypatch.setattr(universal_module, "_numba", None)
    elif universal_module._numba is None:
        pytest.skip("numba is not installed")
    return request.param


@pytest.mark.parametrize("share", WEIGHT_SHARES)
@pytest.mark.parametrize("fraction", FRACTIONS)
def test_tip_deflection_and_slope_match_mpmath(fraction, share, path):
    # Reference: the mpmath quadrature above, total deflection (from the root's tangent).
    Q, w = _loads(fraction, share)
    tol = _allowance(Q, w)
    y = tip_deflection(Q, L, P, R, T, E, weight_per_length=w, relative_to_unloaded=False)
    s = tip_slope(Q, L, P, R, T, E, weight_per_length=w, relative_to_unloaded=False)
    assert _rel(y, _ref_tip(Q, w, False)) <= tol
    assert _rel(s, _ref_slope(Q, w, False)) <= tol


@pytest.mark.parametrize("share", [0.07, 0.3, 0.6, 0.9])
@pytest.mark.parametrize("fraction", [0.55, 0.8, 0.99, 1 - 1e-4])
def test_measured_from_the_sagging_state_matches_mpmath(fraction, share, path):
    # Reference: the mpmath difference y(Q, w) - y(0, w). Where the unloaded tube is itself
    # wrinkled the difference loses log10(sag / difference) digits (weight.py docstring).
    Q, w = _loads(fraction, share)
    ref_y, ref_s = _ref_tip(Q, w, True), _ref_slope(Q, w, True)
    with mp.workdps(DPS):
        lost = float(_ref_tip(0, w, False) / ref_y) + float(_ref_slope(0, w, False) / ref_s)
    tol = _allowance(Q, w) * max(1.0, lost)
    y = tip_deflection(Q, L, P, R, T, E, weight_per_length=w)
    s = tip_slope(Q, L, P, R, T, E, weight_per_length=w)
    assert _rel(y, ref_y) <= tol
    assert _rel(s, ref_s) <= tol


@pytest.mark.parametrize("law", ["comer", "seed-eq8"])
def test_the_printed_eq8_law_matches_mpmath(law, path):
    Q, w = _loads(0.95, 0.3)
    y = tip_deflection(Q, L, P, R, T, E, law=law, weight_per_length=w, relative_to_unloaded=False)
    assert _rel(y, _ref_tip(Q, w, False, law=law)) <= _allowance(Q, w)


@pytest.mark.parametrize("position", [0.0, 0.05, 0.15, 0.25, 0.33])
@pytest.mark.parametrize("fraction,share", [(0.9, 0.3), (0.99, 0.07), (0.8, 1.0)])
def test_profile_matches_mpmath(position, fraction, share, path):
    # Reference: mpmath, int_x0^L (x - x0) kappa dx. Far from the tip the profile is a
    # difference of nearby quantities, so the tolerance is relative to the tip deflection.
    Q, w = _loads(fraction, share)
    A, B = _dimensionless(Q, w)
    with mp.workdps(DPS):
        scale = P * mp.mpf(L) ** 2 / (mp.mpf(E) * T)
        ref = _reference(A, B, "profile", r0=mp.mpf(position) / L) * scale
        tip = _reference(A, B, "tip") * scale
    y = deflection_profile(
        position, Q, L, P, R, T, E, weight_per_length=w, relative_to_unloaded=False
    )
    with mp.workdps(DPS):
        assert float(abs(mp.mpf(float(y)) - ref) / tip) <= _allowance(Q, w)


def test_profile_at_the_tip_is_the_tip_deflection(path):
    Q, w = _loads(0.9, 0.3)
    for relative in (True, False):
        kw = {"weight_per_length": w, "relative_to_unloaded": relative}
        y0 = deflection_profile(0.0, Q, L, P, R, T, E, **kw)
        assert abs(y0 / tip_deflection(Q, L, P, R, T, E, **kw) - 1) <= 1e-13
        assert deflection_profile(L, Q, L, P, R, T, E, **kw) == 0.0


# --------------------------------------------------------------------------- analytic limits


def _ei():
    return E * math.pi * R**3 * T


@pytest.mark.parametrize("w", [1e-6, 0.07, 0.3, 0.9 * math.pi * P3 / L**2])
def test_uniform_load_below_wrinkling_is_classical(w, path):
    # Reference: w L^4 / (8 E I) and w L^3 / (6 E I), I = pi R^3 t (classical cantilever);
    # the largest w puts the root moment at 0.9 of wrinkling.
    assert w * L**2 / 2 <= math.pi / 2 * P3
    kw = {"weight_per_length": w, "relative_to_unloaded": False}
    y = tip_deflection(0.0, L, P, R, T, E, **kw)
    s = tip_slope(0.0, L, P, R, T, E, **kw)
    assert abs(y / (w * L**4 / (8 * _ei())) - 1) <= CLASSICAL
    assert abs(s / (w * L**3 / (6 * _ei())) - 1) <= CLASSICAL
    sag = self_weight_tip_deflection(w, L, P, R, T, E)
    assert abs(sag / (w * L**4 / (8 * _ei())) - 1) <= CLASSICAL
    # the uniform-load profile, x from the tip: w (x^4 - 4 L^3 x + 3 L^4) / (24 E I)
    x = np.array([0.0, 0.1, 0.2, 0.3])
    yp = deflection_profile(x, 0.0, L, P, R, T, E, **kw)
    ref = w * (x**4 - 4 * L**3 * x + 3 * L**4) / (24 * _ei())
    assert np.all(np.abs(yp - ref) <= CLASSICAL * ref[0])


def test_combined_load_below_wrinkling_is_the_classical_sum(path):
    # Reference: superposition Q L^3 / (3 E I) + w L^4 / (8 E I); measured from the sag,
    # the tip load's Q L^3 / (3 E I) alone.
    Q, w = 0.05, W
    y = tip_deflection(Q, L, P, R, T, E, weight_per_length=w, relative_to_unloaded=False)
    assert abs(y / (Q * L**3 / (3 * _ei()) + w * L**4 / (8 * _ei())) - 1) <= CLASSICAL
    y = tip_deflection(Q, L, P, R, T, E, weight_per_length=w)
    assert abs(y / (Q * L**3 / (3 * _ei())) - 1) <= CLASSICAL


@pytest.mark.parametrize("fraction", [0.7, 0.99, 1 - 1e-6])
def test_vanishing_weight_tends_to_the_weightless_model(fraction, path):
    # Reference: the weightless model (w = 0). The change is about B xi / (2 (pi - xi))
    # relative with B = w L^2 / (2 p R^3), so w = 1e-16 N/m stays below the tolerance.
    Q = fraction * math.pi * P3 / L
    y0 = tip_deflection(Q, L, P, R, T, E)
    for relative in (True, False):
        kw = {"weight_per_length": 1e-16, "relative_to_unloaded": relative}
        y = tip_deflection(Q, L, P, R, T, E, **kw)
        assert abs(y / y0 - 1) <= _allowance(Q, 0.0)


def test_zero_weight_is_todays_model_bit_for_bit():
    # Reference: the weightless functions themselves; w = 0 must run the same code.
    q = np.linspace(0.0, 0.99 * math.pi * P3 / L, 50)
    args = (L, P, R, T, E)
    zero = {"weight_per_length": 0.0}
    for fn in (tip_deflection, tip_slope, tip_pose):
        assert np.array_equal(fn(q, *args), fn(q, *args, **zero))
    assert np.array_equal(
        deflection_profile(0.1, q, *args), deflection_profile(0.1, q, *args, **zero)
    )
    assert np.array_equal(root_stress(q, *args[:4]), root_stress(q, *args[:4], **zero))
    assert np.array_equal(collapse_load(L, P, R), collapse_load(L, P, R, **zero))
    assert np.array_equal(collapse_length(q, P, R), collapse_length(q, P, R, **zero))
    assert np.array_equal(collapse_pressure(q, L, R), collapse_pressure(q, L, R, **zero))
    assert np.array_equal(collapse_margin(q, L, P, R), collapse_margin(q, L, P, R, **zero))
    # elements with w = 0 inside a weighted array are today's values too, sign included
    w = np.where(np.arange(q.size) % 2 == 0, 0.0, W)
    mixed = tip_deflection(q, *args, weight_per_length=w)
    assert np.array_equal(mixed[::2], tip_deflection(q, *args)[::2])
    assert np.array_equal(
        tip_deflection(-0.1, *args, weight_per_length=[0.0]), tip_deflection([-0.1], *args)
    )


# --------------------------------------------------------------------------- collapse


def test_collapse_functions_put_the_root_moment_at_pi_p_r3():
    # Reference: seed eq. 7 with the weight's root moment, Q L + w L^2 / 2 = pi p R^3.
    m = math.pi * P3
    q_max = collapse_load(L, P, R, weight_per_length=W)
    assert abs((q_max * L + W * L**2 / 2) / m - 1) <= 1e-15
    l_max = collapse_length(0.155, P, R, weight_per_length=W)
    assert abs((0.155 * l_max + W * l_max**2 / 2) / m - 1) <= 1e-15
    p_min = collapse_pressure(0.155, L, R, weight_per_length=W)
    assert abs((0.155 * L + W * L**2 / 2) / (math.pi * p_min * R**3) - 1) <= 1e-15
    assert collapse_margin(q_max, L, P, R, weight_per_length=W) == pytest.approx(0, abs=1e-15)
    # under weight alone L_max = sqrt(2 pi p R^3 / w)
    assert collapse_length(0.0, P, R, weight_per_length=W) == pytest.approx(
        math.sqrt(2 * m / W), rel=1e-15
    )
    # and the deflection: finite just below, infinite at and beyond
    kw = {"weight_per_length": W}
    assert np.isfinite(tip_deflection(q_max * (1 - 1e-9), L, P, R, T, E, **kw))
    for q in (q_max * (1 + 1e-12), 1.01 * q_max):  # at q_max itself xi_L may round below pi
        assert tip_deflection(q, L, P, R, T, E, **kw) == np.inf
        assert tip_slope(q, L, P, R, T, E, **kw) == np.inf
        assert root_stress(q, L, P, R, T, **kw) == np.inf


def test_issue_numbers_weight_moment_is_about_7_percent():
    # Issue 11: 0.07 N/m at 0.357 m puts w L^2 / 2 at about 7 % of pi p R^3.
    assert 1 - collapse_margin(0.0, L, P, R, weight_per_length=W) == pytest.approx(0.067, abs=5e-3)


def test_root_stress_uses_the_root_moment():
    # Reference: root_stress at a weightless load with the same root moment Q' = Q + w L / 2.
    Q = 0.12
    s = root_stress(Q, L, P, R, T, weight_per_length=W)
    assert s == pytest.approx(float(root_stress(Q + W * L / 2, L, P, R, T)), rel=1e-14)


# --------------------------------------------------------------------------- API


def test_broadcasting_and_no_nan(path):
    rng = np.random.default_rng(11)
    q = rng.uniform(0.0, 0.3, (4, 1))
    w = rng.uniform(0.0, 2.0, (1, 5))
    w[0, 0] = 0.0
    length = np.array([[[0.1]], [[0.4]], [[1.2]]])
    for relative in (True, False):
        kw = {"weight_per_length": w, "relative_to_unloaded": relative}
        for fn in (tip_deflection, tip_slope):
            out = fn(q, length, P, R, T, E, **kw)
            assert out.shape == (3, 4, 5)
            assert not np.isnan(out).any()
        out = deflection_profile(0.05, q, length, P, R, T, E, **kw)
        assert out.shape == (3, 4, 5)
        assert not np.isnan(out).any()
        assert tip_pose(q, length, P, R, T, E, **kw).shape == (3, 4, 5, 3, 3)


def test_compiled_and_numpy_paths_agree(monkeypatch):
    if universal_module._numba is None:
        pytest.skip("numba is not installed")
    rng = np.random.default_rng(3)
    frac = rng.uniform(0.0, 0.9999, 2000)
    share = rng.uniform(0.0, 1.0, 2000)
    q, w = _loads(frac, share)
    out = {}
    for name in ("compiled", "numpy"):
        if name == "numpy":
            monkeypatch.setattr(universal_module, "_numba", None)
        out[name] = [
            fn(q, L, P, R, T, E, weight_per_length=w, relative_to_unloaded=rel)
            for fn in (tip_deflection, tip_slope)
            for rel in (True, False)
        ]
    for a, b in zip(out["compiled"], out["numpy"], strict=True):
        assert np.allclose(a, b, rtol=1e-12, atol=0)


BAD_WEIGHTS = [(-0.1, "-0.1"), (np.nan, "nan"), (np.inf, "inf"), (-np.inf, "-inf")]


@pytest.mark.parametrize("value,shown", BAD_WEIGHTS)
def test_weight_is_validated(value, shown):
    msg = rf"weight_per_length must be finite and >= 0 N/m, got {shown}"
    args = (0.1, L, P, R, T, E)
    kw = {"weight_per_length": value}
    calls = [
        lambda: tip_deflection(*args, **kw),
        lambda: tip_slope(*args, **kw),
        lambda: tip_pose(*args, **kw),
        lambda: deflection_profile(0.1, *args, **kw),
        lambda: root_stress(*args[:5], **kw),
        lambda: collapse_load(L, P, R, **kw),
        lambda: collapse_length(0.1, P, R, **kw),
        lambda: collapse_pressure(0.1, L, R, **kw),
        lambda: collapse_margin(0.1, L, P, R, **kw),
        lambda: self_weight_tip_deflection(value, L, P, R, T, E),
    ]
    for call in calls:
        with pytest.raises(ValueError, match=msg):
            call()


def test_a_load_against_gravity_is_refused():
    msg = r"load must be >= 0 N where weight_per_length > 0, got -0.1"
    with pytest.raises(ValueError, match=msg):
        tip_deflection(-0.1, L, P, R, T, E, weight_per_length=W)
    with pytest.raises(ValueError, match=msg):
        collapse_length(-0.1, P, R, weight_per_length=W)
    with pytest.raises(ValueError, match=msg):
        root_stress([0.1, -0.1], L, P, R, T, weight_per_length=W)


def test_reference_methods_need_a_weightless_tube():
    with pytest.raises(ValueError, match=r"method must be 'fast' when weight_per_length > 0"):
        tip_deflection(0.1, L, P, R, T, E, method="quad", weight_per_length=W)


def test_weight_needs_numpy_and_scipy_only():
    # The layer contract (tests/forward/test_import_isolation.py) for the weighted path.
    code = textwrap.dedent(
        f"""
        import sys
        for name in ("numba", "pymc", "pytensor", "arviz", "xarray", "pandas"):
            sys.modules[name] = None
        import evertcal.forward as f
        print(repr(float(f.tip_deflection(0.15, {L}, {P}, {R}, {T}, {E},
                                          weight_per_length={W}))))
        """
    )
    env = dict(os.environ, EVERTCAL_NO_NUMBA="")
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
    )
    child = float(out.stdout.strip())
    assert child == pytest.approx(float(tip_deflection(0.15, L, P, R, T, E, weight_per_length=W)),
                                  rel=1e-13)  # fmt: skip

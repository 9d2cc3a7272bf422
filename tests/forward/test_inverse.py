"""The seed's environment-interaction inverse: the load that produces a tip deflection.

Issue 2: the inverse round-trips to 1e-10 relative, near collapse included. Near
collapse the inverse is the well-conditioned direction (y grows like (pi - xi)^(-1/2)
under eq. 1, so xi is insensitive to y), which is why 1e-10 holds to the last margin.
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from evertcal.forward import (
    collapse_load,
    load_from_tip_deflection,
    max_tip_deflection,
    tip_deflection,
)

LAWS = ("comer", "seed-eq8")
EPS = np.finfo(np.float64).eps
R, T, P, E, L = 0.0127, 50.8e-6, 10.34e3, 227e6, 0.357
Q_MAX = math.pi * P * R**3 / L  # seed eq. 7
ARGS = (L, P, R, T, E)

ROUND_TRIP = 1e-10
"""Issue 2: forward then inverse returns the load to 1e-10 relative."""


def _load_grid():
    """Loads from far below wrinkling up to Q / Q_max = 1 - 1e-13."""
    fractions = np.concatenate(
        [np.logspace(-6, 0, 400, endpoint=False), np.linspace(0.4, 1, 600, endpoint=False)]
    )
    fractions = np.concatenate([fractions, 1 - np.logspace(-1, -13, 300)])
    return np.unique(fractions) * Q_MAX


@pytest.mark.parametrize("law", LAWS)
def test_round_trip_load_deflection_load(law):
    q = _load_grid()
    y = tip_deflection(q, *ARGS, law=law)
    back = load_from_tip_deflection(y, *ARGS, law=law)
    rel = np.abs(back / q - 1)
    assert rel.max() <= ROUND_TRIP, f"worst at Q / Q_max = {q[np.argmax(rel)] / Q_MAX!r}"


@pytest.mark.parametrize("law", LAWS)
def test_round_trip_near_collapse(law):
    q = Q_MAX * (1 - 10.0 ** -np.arange(1, 14))
    back = load_from_tip_deflection(tip_deflection(q, *ARGS, law=law), *ARGS, law=law)
    np.testing.assert_allclose(back, q, rtol=ROUND_TRIP, atol=0)
    assert np.all(back < Q_MAX)


@pytest.mark.parametrize("law", LAWS)
def test_round_trip_deflection_load_deflection(law):
    # The other direction carries the forward problem's conditioning, xi / (2 (pi - xi)) eps
    # relative under eq. 1, so it stays a moderate distance from collapse.
    y_top = tip_deflection(0.999 * Q_MAX, *ARGS, law=law)
    y = np.linspace(0.0, y_top, 1001)[1:]
    again = tip_deflection(load_from_tip_deflection(y, *ARGS, law=law), *ARGS, law=law)
    np.testing.assert_allclose(again, y, rtol=ROUND_TRIP, atol=0)


def test_below_wrinkling_the_inverse_is_the_classical_beam():
    # Reference: Q = 3 E I y / L^3 with I = pi R^3 t while Q L <= pi p R^3 / 2.
    y = np.linspace(0, tip_deflection(0.5 * Q_MAX, *ARGS), 50)
    q = load_from_tip_deflection(y, *ARGS)
    np.testing.assert_allclose(q, 3 * math.pi * E * T * R**3 * y / L**3, rtol=1e-14, atol=0)
    assert load_from_tip_deflection(0.0, *ARGS) == 0.0


@pytest.mark.parametrize("law", LAWS)
def test_negative_deflection_gives_negative_load(law):
    y = np.array([1e-4, 0.01, 0.05, 0.08])
    q = load_from_tip_deflection(y, *ARGS, law=law)
    assert np.all(q > 0)
    np.testing.assert_array_equal(load_from_tip_deflection(-y, *ARGS, law=law), -q)


def test_eq8_beyond_its_maximum_deflection_returns_the_collapse_load():
    # Under the printed eqs. 8-9 the deflection is bounded by p L^2 h(pi^-) / (3 E t); a
    # larger imposed deflection means the tube has buckled and carries Q_max as a hinge.
    q_max = collapse_load(L, P, R)
    y_max = max_tip_deflection(L, P, T, E, law="seed-eq8")
    y = y_max * np.array([1.0, 1.0 + 1e-9, 1.5, 10.0, 1e6])
    q = load_from_tip_deflection(np.append(y, np.inf), *ARGS, law="seed-eq8")
    np.testing.assert_allclose(q, q_max, rtol=2 * EPS, atol=0)
    assert load_from_tip_deflection(-np.inf, *ARGS, law="seed-eq8") == pytest.approx(-q_max)
    # and just below the maximum the load is just below Q_max, continuously
    q_near = load_from_tip_deflection(y_max * (1 - 1e-9), *ARGS, law="seed-eq8")
    assert q_near <= q_max and q_near / q_max > 1 - 1e-6


def test_eq1_every_finite_deflection_has_a_load_below_collapse():
    q_max = collapse_load(L, P, R)
    y = np.array([1.0, 10.0, 100.0])  # metres: far beyond anything physical
    q = load_from_tip_deflection(y, *ARGS, law="comer")
    assert np.all(q < q_max) and np.all(np.diff(q) > 0)
    np.testing.assert_allclose(tip_deflection(q, *ARGS, law="comer"), y, rtol=1e-6)
    # an infinite deflection is the collapse itself (no warning, no NaN)
    q_inf = load_from_tip_deflection(np.array([np.inf, -np.inf]), *ARGS, law="comer")
    np.testing.assert_allclose(q_inf, [q_max, -q_max], rtol=2 * EPS)


@pytest.mark.parametrize("law", LAWS)
def test_inverse_is_strictly_increasing(law):
    y = np.linspace(0, tip_deflection(Q_MAX * (1 - 1e-9), *ARGS, law=law), 20_001)
    q = load_from_tip_deflection(y, *ARGS, law=law)
    assert np.all(np.diff(q) > 0)


def test_inverse_broadcasts():
    y = np.array([[0.01], [0.03]])
    length = np.array([0.3, 0.357, 0.4])
    q = load_from_tip_deflection(y, length, P, R, T, E)
    assert q.shape == (2, 3) and q.dtype == np.float64
    for i in range(2):
        for j in range(3):
            assert q[i, j] == load_from_tip_deflection(y[i, 0], length[j], P, R, T, E)


@settings(deadline=None, max_examples=100)
@given(
    st.floats(-2, 2).map(lambda e: 0.357 * 10.0**e),
    st.floats(-2, 2).map(lambda e: 10.34e3 * 10.0**e),
    st.floats(-1, 1).map(lambda e: 0.0127 * 10.0**e),
    st.floats(-2, 2).map(lambda e: 50.8e-6 * 10.0**e),
    st.floats(-2, 2).map(lambda e: 227e6 * 10.0**e),
    st.one_of(st.floats(1e-6, 1 - 1e-9), st.floats(-13, -1).map(lambda e: 1 - 10.0**e)),
    st.sampled_from(LAWS),
)
def test_round_trip_property(length, p, r, t, e, fraction, law):
    q = fraction * math.pi * p * r**3 / length
    y = tip_deflection(q, length, p, r, t, e, law=law)
    back = load_from_tip_deflection(y, length, p, r, t, e, law=law)
    assert abs(back / q - 1) <= ROUND_TRIP


@pytest.mark.parametrize("law", ["comer", "seed-eq8"])
@pytest.mark.parametrize("numba_path", [True, False])
def test_round_trip_dense_across_the_table_split(law, numba_path, monkeypatch):
    # 2e5 random loads over (0, Q_max), plus a dense band around xi = 3 pi / 4, where the
    # inverse switches from its onset table to its collapse table: both paths to 1e-10
    from evertcal import forward
    from evertcal.forward import universal

    if not numba_path:
        monkeypatch.setattr(universal, "_numba", None)
    rng = np.random.default_rng(11)
    frac = np.concatenate(
        [rng.uniform(1e-6, 1 - 1e-9, 200_000), 0.75 + np.linspace(-1e-6, 1e-6, 2001)]
    )
    L, p, R, t, E = 0.357, 10.34e3, 0.0127, 50.8e-6, 227e6
    q = frac * forward.collapse_load(L, p, R)
    y = forward.tip_deflection(q, L, p, R, t, E, law=law)
    back = forward.load_from_tip_deflection(y, L, p, R, t, E, law=law)
    assert np.max(np.abs(back / q - 1)) < 1e-10


W = 0.07  # N/m: an everted LDPE tube with its tail (two layers of 50.8 um)
Q_HINGE_W = (math.pi * P * R**3 - W * L * L / 2) / L  # root moment Q L + w L^2 / 2 at the hinge


@pytest.mark.parametrize("law", LAWS)
def test_weighted_round_trip_load_deflection_load(law):
    # from far below wrinkling (the classical, linear regime) to 1e-10 below the hinge
    q = (
        np.unique(
            np.concatenate([np.logspace(-6, 0, 200, endpoint=False), 1 - np.logspace(-1, -10, 60)])
        )
        * Q_HINGE_W
    )
    y = tip_deflection(q, *ARGS, law=law, weight_per_length=W)
    back = load_from_tip_deflection(y, *ARGS, law=law, weight_per_length=W)
    rel = np.abs(back / q - 1)
    assert rel.max() <= ROUND_TRIP, f"worst at Q / Q_h = {q[np.argmax(rel)] / Q_HINGE_W!r}"
    assert np.all(back < Q_HINGE_W)


@pytest.mark.parametrize("law", LAWS)
def test_weighted_inverse_tends_to_the_weightless_one(law):
    # the analytic limit w -> 0: the tabulated weightless inverse
    y = tip_deflection(_load_grid()[::10][:-20], *ARGS, law=law)
    want = load_from_tip_deflection(y, *ARGS, law=law)
    got = load_from_tip_deflection(y, *ARGS, law=law, weight_per_length=1e-12)
    np.testing.assert_allclose(got, want, rtol=1e-9)


def test_weighted_inverse_at_its_ends():
    w = np.array([W, W, 50.0])  # 50 N/m: the weight alone brings the tube to its hinge
    got = load_from_tip_deflection(np.array([0.0, np.inf, 0.01]), *ARGS, weight_per_length=w)
    assert got[0] == 0.0 and got[2] == 0.0
    assert got[1] == pytest.approx(Q_HINGE_W, rel=1e-14)
    # below wrinkling of the loaded state both states are unwrinkled: Q = 3 pi E t R^3 y / L^3
    y = 1e-3
    assert load_from_tip_deflection(y, *ARGS, weight_per_length=W) == pytest.approx(
        3 * math.pi * E * T * R**3 * y / L**3, rel=1e-14
    )


def test_weighted_inverse_refuses_an_upward_deflection():
    with pytest.raises(ValueError, match=r"deflection must be >= 0 with weight_per_length > 0"):
        load_from_tip_deflection(-0.01, *ARGS, weight_per_length=W)
    with pytest.raises(ValueError, match=r"weight_per_length must be"):
        load_from_tip_deflection(0.01, *ARGS, weight_per_length=-1.0)

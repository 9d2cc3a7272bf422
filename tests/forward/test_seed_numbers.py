"""The seed's model-derived numbers.

Seed conditions: R = 1.27 cm, t = 0.0508 mm (2 mil), p = 10.34 kPa, L = 0.357 m,
Q = 0.155 N (15.8 g), E = 227 MPa (LDPE). The seed reports a "theoretical maximum
displacement" of 0.088 m at Q_max, 0.119 m at L_max and 0.0747 m at p_min.

At collapse the tip deflection is y = xi p L^2 h(xi) / (3 pi E t) with xi = pi, i.e.
p L^2 h(pi^-) / (3 E t), evaluated at the collapse values of L and p. Under eq. 1 as
printed (sin 2 theta0) h(pi^-) is infinite: the curvature at the root grows like
(pi - xi)^(-3/2) and a hinge forms, so no finite maximum exists. Under eqs. 8-9 as printed
(sin theta0) h(pi^-) = 2.2037 and the maxima are finite: that is the law that reproduces
the seed's numbers, to within a few percent.

The seed's load-sweep text gives L = 0.368 m while its figure caption says 0.357 m; both
are checked. The ratio of the L_max and Q_max numbers, which does not depend on h, E or
t, points to 0.368 m for the load sweep.
"""

import math

import mpmath as mp
import pytest

from evertcal.forward import (
    collapse_length,
    collapse_load,
    collapse_pressure,
    max_tip_deflection,
    tip_deflection,
)

EPS = 2.0**-52
R = 0.0127  # 2.54 cm diameter tube
T = 50.8e-6  # 2 mil
P = 10.34e3
L = 0.357
L_LOAD_SWEEP_TEXT = 0.368  # "a 0.368 m beam" in the seed's load-sweep paragraph
Q = 0.155
E = 227e6  # mean LDPE modulus

# The seed's reported "theoretical maximum displacement" values, in m.
SEED_Y_QMAX, SEED_Y_LMAX, SEED_Y_PMIN = 0.088, 0.119, 0.0747


def _mp(x):
    return mp.mpf(x)


def test_collapse_conditions_from_first_principles():
    # Seed eq. 7: Q_max = pi p R^3 / L, and solved for L and for p.
    with mp.workdps(30):
        q_max = mp.pi * _mp(P) * _mp(R) ** 3 / _mp(L)
        l_max = mp.pi * _mp(P) * _mp(R) ** 3 / _mp(Q)
        p_min = _mp(Q) * _mp(L) / (mp.pi * _mp(R) ** 3)
    assert collapse_load(L, P, R) == pytest.approx(float(q_max), rel=4 * EPS)
    assert collapse_length(Q, P, R) == pytest.approx(float(l_max), rel=4 * EPS)
    assert collapse_pressure(Q, L, R) == pytest.approx(float(p_min), rel=4 * EPS)
    # Consistency with the seed's own conditions: the 0.155 N load is below Q_max at
    # 0.357 m and 10.34 kPa, the 0.357 m length below L_max, 10.34 kPa above p_min.
    assert Q < collapse_load(L, P, R) and L < collapse_length(Q, P, R)
    assert collapse_pressure(Q, L, R) < P


def _maxima(length_load_sweep):
    """(y at Q_max, y at L_max, y at p_min) under the printed eqs. 8-9."""
    l_max = collapse_length(Q, P, R)
    p_min = collapse_pressure(Q, L, R)
    return (
        float(max_tip_deflection(length_load_sweep, P, T, E, law="seed-eq8")),
        float(max_tip_deflection(l_max, P, T, E, law="seed-eq8")),
        float(max_tip_deflection(L, p_min, T, E, law="seed-eq8")),
    )


def test_maxima_from_first_principles(mpref):
    # p L^2 h(pi^-) / (3 E t) with h(pi^-) from the mpmath reference.
    h_lim = mpref.h_limit("seed-eq8")
    with mp.workdps(30):
        l_max = mp.pi * _mp(P) * _mp(R) ** 3 / _mp(Q)
        p_min = _mp(Q) * _mp(L) / (mp.pi * _mp(R) ** 3)
        expected = [
            _mp(P) * _mp(L) ** 2 * h_lim / (3 * _mp(E) * _mp(T)),
            _mp(P) * l_max**2 * h_lim / (3 * _mp(E) * _mp(T)),
            p_min * _mp(L) ** 2 * h_lim / (3 * _mp(E) * _mp(T)),
        ]
    for value, ref in zip(_maxima(L), expected, strict=True):
        assert mpref.rel_error(value, ref) <= 1e-13


# Agreement with the seed, as measured (seed-eq8, E = 227 MPa). The seed quotes two or three
# significant figures (<= 0.6 % rounding); the rest of each gap is the seed's own numerics
# (a quintic fit for theta0, which alone moves h(pi^-) by about 2 %: see test_solvers.py)
# and its unstated choices. The three numbers are not consistent with any single h(pi^-):
# they imply h = 2.17 (Q_max at 0.368 m), 2.16 (L_max) and 2.36 (p_min) against 2.204.
# Each tolerance is the measured deviation rounded up, so a regression of the model shows.
SEED_AGREEMENT = {
    "Q_max, L = 0.368 m": (0, SEED_Y_QMAX, 0.02),  # measured +1.4 %
    "L_max": (1, SEED_Y_LMAX, 0.025),  # measured +2.0 %
    "p_min": (2, SEED_Y_PMIN, 0.07),  # measured -6.5 %
}


@pytest.mark.parametrize("case", SEED_AGREEMENT)
def test_eq8_reproduces_the_seed_maximum_displacements(case):
    index, reported, tol = SEED_AGREEMENT[case]
    value = _maxima(L_LOAD_SWEEP_TEXT)[index]
    assert abs(value / reported - 1) <= tol, f"{case}: {value:.4g} m vs the seed's {reported} m"


def test_eq8_at_the_caption_length_is_further_from_the_seed():
    # With the figure caption's 0.357 m the load-sweep maximum is 0.0839 m (-4.6 %).
    value = _maxima(L)[0]
    assert abs(value / SEED_Y_QMAX - 1) <= 0.05
    assert abs(value / SEED_Y_QMAX - 1) > abs(_maxima(L_LOAD_SWEEP_TEXT)[0] / SEED_Y_QMAX - 1)


def test_length_ratio_points_to_the_text_length():
    # y_max is proportional to p L^2 at collapse for any law with a finite limit, so
    # y(L_max) / y(Q_max) = (L_max / L)^2 independently of h, E and t. The seed's 0.119 / 0.088
    # = 1.352 matches (L_max / 0.368)^2 = 1.361 to 0.7 %, and not (L_max / 0.357)^2 = 1.446.
    seed_ratio = SEED_Y_LMAX / SEED_Y_QMAX
    l_max = collapse_length(Q, P, R)
    assert abs((l_max / L_LOAD_SWEEP_TEXT) ** 2 / seed_ratio - 1) < 0.01
    assert abs((l_max / L) ** 2 / seed_ratio - 1) > 0.05


def test_eq8_limit_lies_within_the_seed_implied_values(mpref):
    # h(pi^-) implied by each reported number, h = 3 E t y / (p L^2) at collapse.
    l_max = collapse_length(Q, P, R)
    p_min = collapse_pressure(Q, L, R)
    implied = [
        3 * E * T * SEED_Y_QMAX / (P * L_LOAD_SWEEP_TEXT**2),
        3 * E * T * SEED_Y_LMAX / (P * l_max**2),
        3 * E * T * SEED_Y_PMIN / (p_min * L**2),
    ]
    h_lim = float(mpref.h_limit("seed-eq8"))
    assert min(implied) < h_lim < max(implied)
    assert all(abs(h / h_lim - 1) < 0.075 for h in implied)  # p_min implies +7.0 %


def test_eq1_has_no_finite_maximum():
    # Eq. 1 as printed: the root becomes a hinge, the deflection diverges at collapse.
    for length, p in ((L, P), (L_LOAD_SWEEP_TEXT, P), (collapse_length(Q, P, R), P)):
        assert max_tip_deflection(length, p, T, E, law="comer") == math.inf
    assert max_tip_deflection(L, collapse_pressure(Q, L, R), T, E, law="comer") == math.inf
    # and the sweep itself passes the seed's 0.088 m well before Q_max
    q_max = collapse_load(L_LOAD_SWEEP_TEXT, P, R)
    y = tip_deflection(q_max * (1 - 1e-3), L_LOAD_SWEEP_TEXT, P, R, T, E, law="comer")
    assert y > SEED_Y_QMAX


def test_nominal_seed_deflection_is_below_both_maxima():
    # At the seed's nominal load the tube is wrinkled (xi_L = 2.61) but far from collapse.
    xi = Q * L / (P * R**3)
    assert math.pi / 2 < xi < math.pi
    for law in ("comer", "seed-eq8"):
        y = tip_deflection(Q, L, P, R, T, E, law=law)
        assert 0 < y < max_tip_deflection(L, P, T, E, law=law)

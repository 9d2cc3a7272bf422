"""Stiff and extreme cases, and the numpy path against the numba path.

Each input across many decades; Q -> 0 down to subnormals; xi_L -> pi from below down to
Q / Q_max = 1 - 1e-13; float32 inputs. None gives NaN, nothing below collapse gives inf,
the deflection is strictly increasing in load, and y sqrt(1 - Q / Q_max) tends to
3 Q_max L^3 / (10 sqrt(10) E t R^3).
"""

import math

import mpmath as mp
import numpy as np
import pytest

import evertcal.forward.universal
from evertcal.forward import (
    collapse_load,
    curvature_factor,
    deflection_factor,
    deflection_factor_derivative,
    deflection_profile,
    slope_factor,
    slope_factor_derivative,
    tip_deflection,
    tip_slope,
    wrinkle_angle,
)

LAWS = ("comer", "seed-eq8")
EPS = np.finfo(np.float64).eps
TINY = 2.0**-1074  # smallest subnormal double

# Seed conditions (LDPE): the nominal configuration, wrinkled at xi_L = 2.61.
NOMINAL = {
    "load": 0.155,
    "length": 0.357,
    "pressure": 10.34e3,
    "radius": 0.0127,
    "thickness": 50.8e-6,
    "modulus": 227e6,
}
NAMES = tuple(NOMINAL)
R, T, P, E, L = 0.0127, 50.8e-6, 10.34e3, 227e6, 0.357
Q_MAX = math.pi * P * R**3 / L  # seed eq. 7

COND_K = 4.0
"""Conditioning allowance near collapse in units of xi / (2 (pi - xi)) eps: the relative
error of y from the few roundings of xi_L = Q L / (p R^3) (see test_universal_reference)."""


def _expected_tip(mpref, cfg: dict, law: str):
    """Classical factor times the reference h, in mpmath, at the exact inputs; inf at collapse."""
    with mp.workdps(mpref.dps):
        q, length, p, r, t, e = (mp.mpf(cfg[n]) for n in NAMES)
        xi = q * length / (p * r**3)
        if xi >= mp.pi:
            return mp.inf, xi
        classical = q * length**3 / (3 * mp.pi * e * t * r**3)
        if xi <= mp.pi / 2:
            return classical, xi
        # xi as the code forms it (a double), for the reference h
        xi_float = (cfg["load"] / p) * (length / r) / (r * r)
        return classical * mpref.h(float(xi_float), law), xi


# ----------------------------------------------------------------- each input across decades


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("exponent", range(-6, 7))
def test_each_input_across_decades(mpref, name, exponent):
    cfg = dict(NOMINAL)
    cfg[name] = NOMINAL[name] * 10.0**exponent
    for law in LAWS:
        y = tip_deflection(*cfg.values(), law=law)
        expected, xi = _expected_tip(mpref, cfg, law)
        assert not np.isnan(y)
        if expected == mp.inf:
            assert y == np.inf
            continue
        assert np.isfinite(y) and y > 0
        allowed = 1e-12 + COND_K * float(xi / (2 * (mp.pi - xi))) * EPS
        assert mpref.rel_error(y, expected) <= allowed, (name, exponent, law)


# ----------------------------------------------------------------- Q -> 0


def _linear(q):
    """The small-load limit Q L^3 / (3 pi E t R^3), in mpmath."""
    with mp.workdps(50):
        return mp.mpf(q) * mp.mpf(L) ** 3 / (3 * mp.pi * mp.mpf(E) * mp.mpf(T) * mp.mpf(R) ** 3)


@pytest.mark.parametrize("q", [1e-300, 1e-250, 1e-100, 1e-20, 1e-8])
def test_small_loads_follow_the_linear_law(mpref, q):
    y = tip_deflection(q, L, P, R, T, E)
    assert mpref.rel_error(y, _linear(q)) <= 1e-13
    s = tip_slope(q, L, P, R, T, E)
    assert s > 0 and abs(s / (q * L**2 / (2 * math.pi * E * T * R**3)) - 1) <= 1e-13


@pytest.mark.parametrize("q", [1e-305, 1e-310, 1e-320, TINY])
def test_subnormal_loads_give_finite_non_negative_results(q):
    # The evaluator forms Q / E first; once that is subnormal it carries only
    # log2((Q / E) / 2^-1074) bits, so allow one subnormal step relative to it.
    y = tip_deflection(q, L, P, R, T, E)
    assert np.isfinite(y) and y >= 0
    with mp.workdps(50):
        linear = _linear(q)
        allowed = 1e-13 * linear + linear * TINY / (mp.mpf(q) / E)
        assert abs(mp.mpf(float(y)) - linear) <= allowed
    assert np.isfinite(tip_slope(q, L, P, R, T, E))


def test_loads_towards_zero_are_monotone_and_zero_is_exact():
    q = np.array([0.0, TINY, 1e-320, 1e-310, 1e-305, 1e-300, 1e-200, 1e-10])
    for law in LAWS:
        y = tip_deflection(q, L, P, R, T, E, law=law)
        assert y[0] == 0.0
        assert np.all(np.diff(y) >= 0) and np.all(np.diff(y[3:]) > 0)
        assert not np.any(np.isnan(y))
        assert tip_deflection(0.0, L, P, R, T, E, law=law) == 0.0
        assert tip_slope(0.0, L, P, R, T, E, law=law) == 0.0
        assert deflection_profile(0.1, 0.0, L, P, R, T, E, law=law) == 0.0


# ----------------------------------------------------------------- xi_L -> pi


@pytest.mark.parametrize("law", LAWS)
def test_approach_to_collapse_is_finite_and_accurate(mpref, law):
    margins = 10.0 ** -np.arange(1, 14)  # Q / Q_max = 1 - margin, down to 1 - 1e-13
    q = Q_MAX * (1 - margins)
    y = tip_deflection(q, L, P, R, T, E, law=law)
    assert np.all(np.isfinite(y)) and np.all(np.diff(y) > 0)
    for qi, yi in zip(q, y, strict=True):
        cfg = dict(NOMINAL, load=float(qi))
        expected, xi = _expected_tip(mpref, cfg, law)
        allowed = 1e-12 + COND_K * float(xi / (2 * (mp.pi - xi))) * EPS
        assert mpref.rel_error(yi, expected) <= allowed
    # and the margin is resolved to the last: at 1 - 1e-13 the code still sees xi < pi
    assert tip_deflection(Q_MAX * (1 - 1e-13), L, P, R, T, E, law=law) < np.inf


def test_nothing_below_collapse_is_infinite_and_nothing_is_nan():
    rng = np.random.default_rng(20210712)
    n = 100_000
    cfg = {name: NOMINAL[name] * 10.0 ** rng.uniform(-3, 3, n) for name in NAMES}
    xi = cfg["load"] * cfg["length"] / (cfg["pressure"] * cfg["radius"] ** 3)
    keep = np.abs(xi / math.pi - 1) > 1e-12  # leave out ties with the rounding of xi itself
    for law in LAWS:
        for fn in (tip_deflection, tip_slope):
            out = fn(*cfg.values(), law=law)[keep]
            assert not np.any(np.isnan(out))
            np.testing.assert_array_equal(np.isfinite(out), xi[keep] < math.pi)
            assert np.all(out[np.isfinite(out)] > 0)
            assert np.all(out[~np.isfinite(out)] == np.inf)


@pytest.mark.parametrize("numpy_path", [False, True])
@pytest.mark.parametrize("law", LAWS)
def test_at_and_beyond_collapse_is_inf_never_nan(monkeypatch, law, numpy_path):
    if numpy_path:
        monkeypatch.setattr(evertcal.forward.universal, "_numba", None)
    cases = [
        (Q_MAX, L, P, R, T, E),
        (Q_MAX * (1 + 1e-15), L, P, R, T, E),
        (1e3, L, P, R, T, E),
        (1e300, 1e5, P, R, T, E),
        (0.1, 1e300, 1e-300, 1e-100, T, E),  # xi overflows to inf
        (1e-200, 1.0, 1.0, 1e-70, 1.0, 1e200),  # Q / E underflows to 0 while xi = 1e10
    ]
    for case in cases:
        for fn in (tip_deflection, tip_slope):
            assert fn(*case, law=law) == np.inf, case
            assert fn(-case[0], *case[1:], law=law) == -np.inf, case
        # broadcast and contiguous array paths too
        arrays = [np.full(3, v) for v in case]
        np.testing.assert_array_equal(tip_deflection(*arrays, law=law), np.inf)
        np.testing.assert_array_equal(tip_deflection(arrays[0], *case[1:], law=law), np.inf)


@pytest.mark.parametrize("law", LAWS)
def test_strictly_increasing_in_load(law):
    q = np.concatenate(
        [np.linspace(0.0, 1.0, 20_001)[:-1], 1 - np.logspace(-1, -13, 2_000)]
    )  # a dense grid through wrinkling onset, the table joins, and down to 1 - 1e-13
    q = np.unique(q) * Q_MAX
    for fn in (tip_deflection, tip_slope):
        y = fn(q, L, P, R, T, E, law=law)
        assert np.all(np.isfinite(y))
        assert np.all(np.diff(y) > 0)


@pytest.mark.parametrize("law", LAWS)
def test_universal_function_increases_on_consecutive_doubles_near_collapse(law):
    # h changes by more than an ulp per ulp of xi this close to pi, under both laws.
    start = math.pi * (1 - 1e-13)
    xi = start + np.arange(200) * np.spacing(start)
    assert xi[-1] < math.pi
    assert np.all(np.diff(deflection_factor(xi, law)) > 0)
    assert np.all(np.diff(slope_factor(xi, law)) > 0)


# ----------------------------------------------------------------- the collapse asymptote


@pytest.fixture(scope="module")
def asymptote_coefficients(mpref):
    """c1, c2 of h sqrt(q) / A = 1 + c1 sqrt(q) + c2 q + ..., q = 1 - xi / pi (eq. 1).

    A = 9 pi / (10 sqrt 10) is the analytic limit (conftest.py); c1 and c2 are read off
    the mpmath reference at q = 1e-30 and q = 1e-12.
    """
    with mp.workdps(mpref.dps):
        limit = 9 * mp.pi / (10 * mp.sqrt(10))

        def deviation(q):
            return mpref.h_pmx(q * mp.pi, "comer") * mp.sqrt(q) / limit - 1

        q1 = mp.mpf(10) ** -30
        c1 = deviation(q1) / mp.sqrt(q1)
        q2 = mp.mpf(10) ** -12
        c2 = (deviation(q2) - c1 * mp.sqrt(q2)) / q2
    return float(c1), float(c2)


def test_asymptote_coefficients_are_order_one(asymptote_coefficients):
    c1, c2 = asymptote_coefficients
    assert 0.1 < abs(c1) < 10 and abs(c2) < 100


@pytest.mark.parametrize("k", range(4, 14))
def test_collapse_asymptote_with_exact_xi(asymptote_coefficients, k):
    # With L = p = R = 1 the code forms xi_L = Q exactly, so q = 1 - Q / pi is known exactly
    # and the only error is the evaluator's: the test sees the expansion itself.
    # y = Q / (3 pi E t) h(Q), y sqrt(q) -> 3 Q_max / (10 sqrt(10) E t) with Q_max = pi.
    c1, c2 = asymptote_coefficients
    q_load = math.pi * (1 - 10.0**-k)
    y = tip_deflection(q_load, 1.0, 1.0, 1.0, T, E)
    with mp.workdps(50):
        q = (mp.pi - mp.mpf(q_load)) / mp.pi
        limit = 3 * mp.pi / (10 * mp.sqrt(10) * mp.mpf(E) * mp.mpf(T))
        ratio = mp.mpf(float(y)) * mp.sqrt(q) / limit
        dev, sq = float(ratio - 1), float(mp.sqrt(q))
    # leading correction c1 sqrt(q): the test, with a factor 2 of room
    assert abs(dev) <= 2 * abs(c1) * sq + 1e-13
    # and the next one, c2 q: the fast path follows the two-term expansion
    assert abs(dev - c1 * sq) <= 2 * abs(c2) * sq**2 + 10 * EPS + 1e-13


@pytest.mark.parametrize("k", range(4, 14))
def test_collapse_asymptote_at_seed_conditions(asymptote_coefficients, k):
    # y sqrt(1 - Q / Q_max) -> 3 Q_max L^3 / (10 sqrt(10) E t R^3); here Q, L, p and R are
    # rounded to doubles, so the conditioning allowance (1 / (2 q)) eps adds to c1 sqrt(q).
    c1, _ = asymptote_coefficients
    q = 10.0**-k
    y = tip_deflection(Q_MAX * (1 - q), L, P, R, T, E)
    limit = 3 * Q_MAX * L**3 / (10 * math.sqrt(10) * E * T * R**3)
    dev = y * math.sqrt(q) / limit - 1
    assert abs(dev) <= 2 * abs(c1) * math.sqrt(q) + COND_K / (2 * q) * EPS + 1e-13


# ----------------------------------------------------------------- float32


def test_float32_inputs():
    cfg32 = {n: np.float32(v) for n, v in NOMINAL.items()}
    q32 = np.float32(Q_MAX) * np.array([0.1, 0.5, 0.9, 0.999, 0.9999], dtype=np.float32)
    for law in LAWS:
        for fn in (tip_deflection, tip_slope):
            y = fn(*cfg32.values(), law=law)
            assert y.dtype == np.float64 and np.isfinite(y)
            # the same as float64 inputs of the same (exactly converted) values
            assert y == fn(*(float(v) for v in cfg32.values()), law=law)
            ya = fn(q32, *list(cfg32.values())[1:], law=law)
            assert ya.dtype == np.float64 and not np.any(np.isnan(ya))
            assert np.all(np.isfinite(ya)) and np.all(np.diff(ya) > 0)
    assert deflection_factor(np.float32(3.0)).dtype == np.float64
    assert deflection_profile(np.float32(0.1), *cfg32.values()).dtype == np.float64
    # the float32 value nearest Q_max rounds to one side of it; the result follows that side
    q_edge = np.float32(Q_MAX)
    for q in (q_edge, np.nextafter(q_edge, np.float32(0)), np.nextafter(q_edge, np.float32(1))):
        y = tip_deflection(q, *list(cfg32.values())[1:])
        length, p, r = (float(cfg32[n]) for n in ("length", "pressure", "radius"))
        xi = (float(q) / p) * (length / r) / (r * r)  # as the evaluator forms it
        assert not np.isnan(y)
        assert (y == np.inf) == (xi >= math.pi)


# ----------------------------------------------------------------- numpy path vs numba path


def _xi_grid():
    return np.concatenate(
        [
            np.linspace(0.0, 4.0, 4001),
            math.pi - np.logspace(-13, -1, 300),
            math.pi / 2 + np.logspace(-13, -1, 300),
        ]
    )


def _everything():
    xi = _xi_grid()
    out = {}
    for law in LAWS:
        out["h", law] = deflection_factor(xi, law)
        out["g", law] = slope_factor(xi, law)
        out["pc", law] = curvature_factor(xi, law)
        out["dh", law] = deflection_factor_derivative(xi, law)
        out["dg", law] = slope_factor_derivative(xi, law)
        q = xi * P * R**3 / L
        out["y", law] = tip_deflection(q, L, P, R, T, E, law=law)
        out["s", law] = tip_slope(q, L, P, R, T, E, law=law)
        # a broadcast (strided) call and a full-array (contiguous) call
        out["y2", law] = tip_deflection(q[:, None], np.array([L, 0.9 * L]), P, R, T, E, law=law)
        out["y3", law] = tip_deflection(q, *(np.full_like(q, v) for v in (L, P, R, T, E)), law=law)
        x = np.linspace(0, L, 50)
        out["profile", law] = deflection_profile(x, 0.99 * Q_MAX, L, P, R, T, E, law=law)
    out["theta"] = wrinkle_angle(xi)
    return out


def test_numpy_path_and_numba_path_agree(monkeypatch, all_numba_threads):
    if evertcal.forward.universal._numba is None:
        pytest.skip("numba is not installed: only the numpy path exists")
    xi = _xi_grid()
    compiled = _everything()
    monkeypatch.setattr(evertcal.forward.universal, "_numba", None)
    plain = _everything()
    for key, a in compiled.items():
        b = plain[key]
        np.testing.assert_array_equal(np.isfinite(a), np.isfinite(b), err_msg=str(key))
        np.testing.assert_array_equal(a[~np.isfinite(a)], b[~np.isfinite(b)], err_msg=str(key))
        fin = np.isfinite(a)
        # a few ulp: numba contracts the Horner steps into fused multiply-adds
        if key == "theta":
            # an angle: compare absolutely (near onset theta0 itself is ~1e-7)
            atol = 4 * EPS * math.pi
        elif key[0] in ("dh", "dg"):
            # (k / xi) (pi c - f): ulps of pi c and f, not of their difference near onset
            atol = 8 * EPS * 3 / np.maximum(xi[fin], 1.0) * np.abs(plain["pc", key[1]][fin])
        elif key[0] == "profile":
            # y(x) is a difference of terms the size of the tip deflection y(0)
            atol = 8 * EPS * np.abs(b[0])
        else:
            atol = 0.0
        excess = np.abs(a[fin] - b[fin]) - (8 * EPS * np.abs(b[fin]) + atol)
        assert np.all(excess <= 0), (
            f"{key}: paths differ by up to {excess.max():.3g} beyond a few ulp"
        )


def test_monkeypatch_really_selects_the_numpy_path(monkeypatch):
    if evertcal.forward.universal._numba is None:
        pytest.skip("numba is not installed")

    def refuse(*args, **kwargs):
        raise AssertionError("the compiled kernel was called")

    monkeypatch.setattr(evertcal.forward.universal._numba, "tip", refuse)
    monkeypatch.setattr(evertcal.forward.universal._numba, "universal", refuse)
    with pytest.raises(AssertionError, match="compiled kernel"):
        tip_deflection(0.1, L, P, R, T, E)
    monkeypatch.setattr(evertcal.forward.universal, "_numba", None)
    assert np.isfinite(tip_deflection(0.1, L, P, R, T, E))
    assert np.isfinite(deflection_factor(3.0))


def test_collapse_load_edge_is_consistent_with_the_pole():
    q_max = collapse_load(L, P, R)
    below = np.nextafter(q_max, 0) * (1 - 4 * EPS)
    assert np.isfinite(tip_deflection(below, L, P, R, T, E))
    assert tip_deflection(q_max * (1 + 4 * EPS), L, P, R, T, E) == np.inf

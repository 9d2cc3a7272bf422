"""Collapse conditions (seed eq. 7), root stress (seed eq. 10) and the tip pose."""

import math

import mpmath as mp
import numpy as np
import pytest

from evertcal.forward import (
    collapse_length,
    collapse_load,
    collapse_margin,
    collapse_pressure,
    longitudinal_stress,
    root_stress,
    tip_deflection,
    tip_pose,
    tip_slope,
)

LAWS = ("comer", "seed-eq8")
EPS = np.finfo(np.float64).eps
R, T, P, E, L = 0.0127, 50.8e-6, 10.34e3, 227e6, 0.357
COND_K = 4.0
"""Conditioning allowance in units of xi / (2 |xi - end|) eps (test_universal_reference.py)."""

# ----------------------------------------------------------------- collapse (seed eq. 7)


def test_collapse_conditions_are_one_relation():
    # Seed eq. 7, Q_max = pi p R^3 / L, solved for each of Q, L and p.
    length = np.array([0.2, 0.357, 0.5])
    q_max = collapse_load(length, P, R)
    np.testing.assert_allclose(q_max, math.pi * P * R**3 / length, rtol=2 * EPS)
    np.testing.assert_allclose(collapse_length(q_max, P, R), length, rtol=4 * EPS)
    np.testing.assert_allclose(collapse_pressure(q_max, length, R), P, rtol=4 * EPS)


def test_collapse_length_of_zero_load_is_infinite_and_sign_is_ignored():
    assert collapse_length(0.0, P, R) == np.inf
    assert collapse_length(-0.155, P, R) == collapse_length(0.155, P, R)
    assert collapse_pressure(-0.155, L, R) == collapse_pressure(0.155, L, R)


def test_collapse_margin():
    q_max = collapse_load(L, P, R)
    q = np.array([0.0, 0.5, 1.0, 2.0]) * q_max
    np.testing.assert_allclose(collapse_margin(q, L, P, R), [1.0, 0.5, 0.0, -1.0], atol=4 * EPS)
    np.testing.assert_array_equal(collapse_margin(-q, L, P, R), collapse_margin(q, L, P, R))


@pytest.mark.parametrize("law", LAWS)
def test_each_collapse_condition_is_where_the_deflection_diverges(law):
    q, p = 0.155, P
    for args in (
        (collapse_load(L, p, R), L, p),
        (q, collapse_length(q, p, R), p),
        (q, L, collapse_pressure(q, L, R)),
    ):
        # a hair on the safe side is finite, a hair on the other side is inf
        q0, l0, p0 = args
        assert np.isfinite(tip_deflection(q0 * (1 - 1e-12), l0, p0, R, T, E, law=law))
        assert tip_deflection(q0 * (1 + 1e-12), l0, p0, R, T, E, law=law) == np.inf
        assert np.isfinite(tip_deflection(q0, l0 * (1 - 1e-12), p0, R, T, E, law=law))
        assert np.isfinite(tip_deflection(q0, l0, p0 * (1 + 1e-12), R, T, E, law=law))


# ----------------------------------------------------------------- root stress (seed eq. 10)


def _onset_load(length=L, p=P, r=R):
    """Load at which the root starts to wrinkle, Q L = pi p R^3 / 2 (xi_L = pi / 2)."""
    return math.pi * p * r**3 / (2 * length)


def test_root_stress_is_p_r_over_t_at_wrinkling_onset_from_both_sides():
    # Below onset the root carries p R / (2 t) + Q L / (pi t R^2) (classical bending plus the
    # axial pressure stress); above it, eq. 10. At Q L = pi p R^3 / 2 both equal p R / t.
    # Both branches move linearly away from it, so at 1 +- d the gap is O(d).
    q0 = _onset_load()
    target = P * R / T
    assert root_stress(q0, L, P, R, T) == pytest.approx(target, rel=4 * EPS)
    for d in (1e-4, 1e-6, 1e-8):
        below = root_stress(q0 * (1 - d), L, P, R, T)
        above = root_stress(q0 * (1 + d), L, P, R, T)
        assert below < target < above
        assert abs(below / target - 1) <= 2 * d and abs(above / target - 1) <= 2 * d


def test_root_stress_below_wrinkling_is_pressure_plus_classical_bending():
    q = np.linspace(0, _onset_load(), 50)
    expected = P * R / (2 * T) + q * L / (math.pi * T * R**2)
    np.testing.assert_allclose(root_stress(q, L, P, R, T), expected, rtol=4 * EPS)
    assert root_stress(0.0, L, P, R, T) == longitudinal_stress(P, R, T)


@pytest.mark.parametrize("fraction", [0.6, 0.75, 0.9, 0.99, 1 - 1e-6])
def test_root_stress_matches_eq10_in_mpmath(mpref, fraction):
    # Reference: seed eq. 10 evaluated in mpmath at the reference wrinkle angle,
    # sigma_m = Q L / (t R^2) * 2 (1 + cos theta0) / (2 pi - 2 theta0 + sin 2 theta0),
    # written with phi = pi - theta0: 2 (1 - cos phi) / (2 phi - sin 2 phi).
    q = fraction * collapse_load(L, P, R)
    xi = float((q / P) * (L / R) / (R * R))
    sigma = root_stress(q, L, P, R, T)
    with mp.workdps(mpref.dps):
        phi = mpref.phi(xi)
        factor = 2 * (1 - mp.cos(phi)) / (2 * phi - mp.sin(2 * phi))
        expected = mp.mpf(q) * mp.mpf(L) / (mp.mpf(T) * mp.mpf(R) ** 2) * factor
    # sigma grows like (pi - xi)^(-1/2) near collapse (factor ~ 1.5 / phi)
    allowed = 1e-12 + COND_K * xi / (2 * (math.pi - xi)) * EPS
    assert mpref.rel_error(sigma, expected) <= allowed


def test_root_stress_is_infinite_at_and_beyond_collapse_and_grows_towards_it():
    q_max = collapse_load(L, P, R)
    np.testing.assert_array_equal(
        root_stress(np.array([1 + 4 * EPS, 1.5, 1e6]) * q_max, L, P, R, T), np.inf
    )
    # exactly at collapse: with p R^3 / L = 1 the code forms xi_L = Q exactly
    assert root_stress(math.pi, 1.0, 1.0, 1.0, T) == np.inf
    assert np.isfinite(root_stress(np.nextafter(math.pi, 0), 1.0, 1.0, 1.0, T))
    q = q_max * np.concatenate([np.linspace(0, 0.999, 1000), 1 - np.logspace(-4, -13, 50)])
    sigma = root_stress(q, L, P, R, T)
    assert np.all(np.isfinite(sigma)) and np.all(np.diff(sigma) > 0)
    assert root_stress(-0.155, L, P, R, T) == root_stress(0.155, L, P, R, T)


def test_root_stress_and_deflection_agree_on_which_side_of_collapse_they_are():
    # At Q = collapse_load(...) the rounding of xi_L decides the side; the stress and the
    # deflection must decide it the same way.
    rng = np.random.default_rng(7)
    n = 20_000
    length, p, r = (v * 10.0 ** rng.uniform(-1, 1, n) for v in (L, P, R))
    q = collapse_load(length, p, r)
    q = q * (1 + rng.integers(-2, 3, n) * EPS)
    y = tip_deflection(q, length, p, r, T, E)
    sigma = root_stress(q, length, p, r, T)
    np.testing.assert_array_equal(np.isinf(sigma), np.isinf(y))


def test_longitudinal_stress_is_the_closed_vessel_formula():
    assert longitudinal_stress(P, R, T) == pytest.approx(P * R / (2 * T), rel=2 * EPS)


# ----------------------------------------------------------------- tip pose


@pytest.mark.parametrize("law", LAWS)
def test_tip_pose_shape_rotation_and_translation(law):
    q = np.array([[0.0], [0.05], [0.155], [0.185]])  # (4, 1)
    length = np.array([0.3, 0.357])  # (2,)
    pose = tip_pose(q, length, P, R, T, E, law=law)
    assert pose.shape == (4, 2, 3, 3) and pose.dtype == np.float64
    rot = pose[..., :2, :2]
    eye = np.broadcast_to(np.eye(2), rot.shape)
    np.testing.assert_allclose(rot @ np.swapaxes(rot, -1, -2), eye, atol=4 * EPS)
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=4 * EPS)
    np.testing.assert_array_equal(pose[..., 2, :], np.broadcast_to([0.0, 0.0, 1.0], (4, 2, 3)))
    np.testing.assert_array_equal(pose[..., 0, 2], np.broadcast_to(length, (4, 2)))
    np.testing.assert_array_equal(pose[..., 1, 2], tip_deflection(q, length, P, R, T, E, law=law))
    # the rotation angle is the tip slope's: tan(theta) = slope
    theta = np.arctan2(pose[..., 1, 0], pose[..., 0, 0])
    slope = tip_slope(q, length, P, R, T, E, law=law)
    np.testing.assert_allclose(np.tan(theta), slope, rtol=8 * EPS, atol=8 * EPS)


def test_tip_pose_unloaded_is_a_pure_translation():
    pose = tip_pose(0.0, 0.3, P, R, T, E)
    np.testing.assert_array_equal(pose, [[1, 0, 0.3], [0, 1, 0], [0, 0, 1]])


def test_tip_pose_scalar_shape_and_collapse():
    assert tip_pose(0.1, L, P, R, T, E).shape == (3, 3)
    pose = tip_pose(2 * collapse_load(L, P, R), L, P, R, T, E)
    assert not np.any(np.isnan(pose))
    assert pose[1, 2] == np.inf and pose[0, 2] == L
    # the tip has turned a right angle: theta = arctan(inf) = pi / 2
    assert pose[1, 0] == 1.0 and abs(pose[0, 0]) < 1e-15

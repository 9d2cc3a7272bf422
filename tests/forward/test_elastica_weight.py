"""The elastica with self-weight: an independent ODE, the small-rotation limit, w = 0.

References, each independent of ``forward/elastica_weight.py`` (collocation in the moment
ratio from the root, false position on the root moment):

* a shooting solution of the elastica ODE in arc length from the tip (scipy
  ``solve_ivp``, DOP853, rtol 1e-13), with the moment carried as a state,
  dM/ds = (Q + w s) cos theta, and the wrinkle angle found by a root solve of seed eq. 2
  at every right-hand-side call; brentq on the tip angle for theta(L) = 0;
* the small-rotation model with self-weight (``tip_deflection(...,
  weight_per_length=w)``, forward/weight.py), which the elastica must approach as the
  rotations vanish, with a relative correction O(beta^2);
* today's weightless elastica (``weight_per_length=0``).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from evertcal.forward import tip_deflection, tip_slope
from evertcal.forward.elastica import elastica_profile, elastica_tip

R, T, P, E, L = 0.0127, 50.8e-6, 10.34e3, 227e6, 0.357  # the seed's LDPE tube
Q_MAX = np.pi * P * R**3 / L
W_SEED = 0.07
"""N/m: two layers of 50.8 um LDPE (an everted tube with its tail inside, issue 11)."""

ODE_TOL = 1e-10
"""Agreement with the shooting solution. Its own rtol is 1e-13 (at rtol 1e-12 it was
itself 2e-10 off at the smallest angle); the worst seen over the grid below was 1.2e-11
(the tip angle at 0.007 rad, Q = 0), and 3.8e-11 over a wider grid of 30 cases in the
tip values and profile points (loads 0-3 Q_max, w 0.07-1 N/m, E and E / 5)."""


# --------------------------------------------------------------------------- reference


def _pc_exact(m: float) -> float:
    """Pi c(m) from seed eq. 2 by a root solve in phi = pi - theta0 (eq. 1, sin 2 theta0)."""
    if m <= math.pi / 2:
        return 1.0

    def xi(phi):  # xi(phi) = pi (2 phi - sin 2 phi) / (4 (sin phi - phi cos phi))
        return math.pi * (2 * phi - math.sin(2 * phi)) / (4 * (math.sin(phi) - phi * math.cos(phi)))

    phi = brentq(lambda f: xi(f) - m, 1e-6, math.pi, xtol=1e-15, rtol=1e-15)
    return 2 * math.pi / (2 * phi - math.sin(2 * phi))


def _shoot(q, w, length, p, r, t, e, positions=()):
    """Theta_tip, y_tip, X(L), M(L) / (p R^3) and profile points by shooting on theta_tip.

    State (theta, M, X, Y) from the tip s = 0: dtheta/ds = -M c(M / p R^3) / (E t R^3),
    dM/ds = (Q + w s) cos theta, dX/ds = cos theta, dY/ds = sin theta (Y: rise towards
    the root); the root condition is theta(L) = 0.
    """
    eir3, pr3 = e * t * r**3, p * r**3

    def rhs(s, z):
        th, m = z[0], z[1]
        return [
            -m * _pc_exact(min(m / pr3, math.pi - 1e-14)) / (math.pi * eir3),
            (q + w * s) * math.cos(th),
            math.cos(th),
            math.sin(th),
        ]

    def collapse(_s, z):
        return math.pi * (1 - 1e-10) - z[1] / pr3

    collapse.terminal = True

    def run(theta_tip, dense=False):
        return solve_ivp(
            rhs,
            (0.0, length),
            [theta_tip, 0.0, 0.0, 0.0],
            method="DOP853",
            rtol=1e-13,
            atol=1e-18,
            events=collapse,
            dense_output=dense,
        )

    def residual(theta_tip):
        sol = run(theta_tip)
        if sol.status == 1:  # the root moment reached collapse: theta_tip too small
            return -10.0
        return sol.y[0, -1]

    theta = brentq(residual, 1e-12, math.pi / 2 - 1e-12, xtol=1e-15, rtol=1e-14)
    sol = run(theta, dense=True)
    x_l, y_l = sol.y[2, -1], sol.y[3, -1]
    prof = [(x_l - sol.sol(s)[2], y_l - sol.sol(s)[3]) for s in positions]
    return theta, y_l, x_l, sol.y[1, -1] / pr3, prof


# the grid: (modulus, weight N/m, load / Q_max). w = 1 N/m wrinkles the unloaded root
# (w L^2 / 2 = 0.96 pi p R^3); E / 5 gives tip angles up to 1.45 rad, E / 50 and E / 100
# a tip within 0.03 and 0.01 rad of vertical (1 - sin theta_tip = 4.4e-4 and 4.9e-5).
GRID = [
    (E, W_SEED, 0.0),
    (E, W_SEED, 0.5),
    (E, W_SEED, 1.0),
    (E, W_SEED, 1.5),
    (E, 1.0, 0.0),
    (E, 1.0, 0.3),
    (E, 1.0, 1.0),
    (E / 5, 0.5, 0.3),
    (E / 5, 0.5, 1.5),
    (E / 5, 0.5, 3.0),
    (E / 50, 0.5, 1.0),
    (E / 100, W_SEED, 1.0),
]


@pytest.mark.parametrize(("modulus", "w", "fraction"), GRID)
def test_agrees_with_a_shooting_ode_solution(modulus, w, fraction):
    q = fraction * Q_MAX
    theta, y_ref, x_ref, m_ref, _ = _shoot(q, w, L, P, R, T, modulus)
    e = elastica_tip(q, L, P, R, T, modulus, weight_per_length=w, relative_to_unloaded=False)
    assert float(e.tip_angle) == pytest.approx(theta, rel=ODE_TOL)
    assert float(e.tip_deflection) == pytest.approx(y_ref, rel=ODE_TOL)
    assert float(e.horizontal_shortening) == pytest.approx(L - x_ref, rel=ODE_TOL * 10)
    assert float(e.root_moment_ratio) == pytest.approx(m_ref / math.pi, rel=ODE_TOL)
    # the root moment is at most its small-rotation value Q L + w L^2 / 2 (X(s) <= s)
    assert float(e.root_moment_ratio) * math.pi <= (q * L + w * L * L / 2) / (P * R**3)


def test_the_measured_deflection_is_taken_from_the_sagging_state():
    q, w = 1.0 * Q_MAX, 1.0
    _, y_q, x_q, _, _ = _shoot(q, w, L, P, R, T, E)
    th0, y_0, x_0, _, _ = _shoot(0.0, w, L, P, R, T, E)
    e = elastica_tip(q, L, P, R, T, E, weight_per_length=w)  # relative_to_unloaded default
    diff = y_q - y_0
    assert float(e.tip_deflection) == pytest.approx(diff, rel=ODE_TOL * y_q / diff)
    assert float(e.horizontal_shortening) == pytest.approx(x_0 - x_q, rel=1e-8)
    total = elastica_tip(q, L, P, R, T, E, weight_per_length=w, relative_to_unloaded=False)
    alone = elastica_tip(0.0, L, P, R, T, E, weight_per_length=w, relative_to_unloaded=False)
    assert float(alone.tip_angle) == pytest.approx(th0, rel=ODE_TOL)
    assert float(e.tip_angle) == pytest.approx(float(total.tip_angle - alone.tip_angle), rel=1e-14)
    assert float(e.root_moment_ratio) == float(total.root_moment_ratio)
    # no load: nothing measured
    zero = elastica_tip(0.0, L, P, R, T, E, weight_per_length=w)
    assert float(zero.tip_deflection) == 0.0 and float(zero.tip_angle) == 0.0


def test_profile_agrees_with_the_shooting_ode_solution():
    q, w = 1.2 * Q_MAX, 0.5
    s = np.array([0.0, 0.05, 0.2, 0.3, L])
    _, _, _, _, prof = _shoot(q, w, L, P, R, T, E, positions=s)
    x, y = elastica_profile(s, q, L, P, R, T, E, weight_per_length=w, relative_to_unloaded=False)
    ref = np.array(prof)
    np.testing.assert_allclose(x, ref[:, 0], rtol=ODE_TOL, atol=1e-13)
    np.testing.assert_allclose(y, ref[:, 1], rtol=ODE_TOL, atol=1e-13)
    e = elastica_tip(q, L, P, R, T, E, weight_per_length=w, relative_to_unloaded=False)
    assert x[0] == pytest.approx(L - float(e.horizontal_shortening), rel=1e-12)
    assert y[0] == pytest.approx(float(e.tip_deflection), rel=1e-12)
    assert x[-1] == 0.0 and y[-1] == 0.0
    # relative to the unloaded tube at the same material points
    _, _, _, _, prof0 = _shoot(0.0, w, L, P, R, T, E, positions=s[:-1])
    _, yr = elastica_profile(s[:-1], q, L, P, R, T, E, weight_per_length=w)
    np.testing.assert_allclose(yr, ref[:-1, 1] - np.array(prof0)[:, 1], rtol=1e-8)


# --------------------------------------------------------------------------- limits


@pytest.mark.parametrize(("a", "b"), [(0.5, 0.3), (1.5, 1.0), (0.0, 2.0), (2.0, 0.8)])
def test_small_rotation_limit_is_forward_weight(a, b):
    # fix A = Q L / (p R^3) and B = w L^2 / (2 p R^3) and let beta = p L / (E t) -> 0 (a
    # stiffer wall): the rotations vanish and the elastica tends to the small-rotation
    # model with self-weight, with a relative correction proportional to beta^2
    q = a * P * R**3 / L
    w = 2 * b * P * R**3 / L**2
    scaled = []
    for beta in (1e-2, 3e-3, 1e-3):
        modulus = P * L / (beta * T)
        for relative in (False, True):
            if relative and a == 0.0:
                continue
            kw = {"weight_per_length": w, "relative_to_unloaded": relative}
            small = float(tip_deflection(q, L, P, R, T, modulus, **kw))
            e = elastica_tip(q, L, P, R, T, modulus, **kw)
            ratio = float(e.tip_deflection) / small
            assert 0 < 1 - ratio < 5 * beta**2  # the elastica deflects less
            scaled.append((relative, (1 - ratio) / beta**2))
            if not relative:
                slope = float(tip_slope(q, L, P, R, T, modulus, **kw))
                assert float(e.tip_slope) / slope == pytest.approx(1.0, abs=5 * beta**2)
    for relative in (False, True):
        c = [v for r, v in scaled if r == relative]
        if c:  # (1 - ratio) / beta^2 converges: O(beta^2) relative change per step
            assert c[-1] == pytest.approx(c[-2], rel=1e-4)
            assert c[-2] == pytest.approx(c[-3], rel=1e-3)


def test_vanishing_loads_tend_to_forward_weight():
    # the seed's tube with load and weight both scaled by eps -> 0: the rotations scale
    # with eps, and the elastica's relative correction with eps^2
    q0, w0 = 0.5 * Q_MAX, 0.5
    scaled = []
    for eps in (1e-1, 1e-2, 1e-3):
        kw = {"weight_per_length": eps * w0, "relative_to_unloaded": False}
        small = float(tip_deflection(eps * q0, L, P, R, T, E, **kw))
        ratio = float(elastica_tip(eps * q0, L, P, R, T, E, **kw).tip_deflection) / small
        assert 0 < 1 - ratio
        scaled.append((1 - ratio) / eps**2)
    assert scaled[-1] == pytest.approx(scaled[-2], rel=1e-4)
    assert scaled[-2] == pytest.approx(scaled[-3], rel=1e-3)


def test_tiny_rotations_return_the_small_rotation_values():
    # tip slope below 1e-7: the relative correction is below 1e-14
    q = np.array([0.0, 1e-12, 1e-9])
    w = 1e-9
    kw = {"weight_per_length": w, "relative_to_unloaded": False}
    e = elastica_tip(q, L, P, R, T, E, **kw)
    np.testing.assert_allclose(e.tip_deflection, tip_deflection(q, L, P, R, T, E, **kw), rtol=1e-13)
    np.testing.assert_allclose(e.tip_slope, tip_slope(q, L, P, R, T, E, **kw), rtol=1e-13)
    assert (e.horizontal_shortening == 0.0).all()


def test_no_weight_is_exactly_todays_elastica():
    q = Q_MAX * np.array([-0.5, 0.0, 0.3, 0.99, 1.5, 4.0])
    today = elastica_tip(q, L, P, R, T, E)
    for relative in (True, False):
        e = elastica_tip(q, L, P, R, T, E, weight_per_length=0.0, relative_to_unloaded=relative)
        for got, want in zip(e, today, strict=True):
            np.testing.assert_allclose(got, want, rtol=1e-15, atol=0)
    s = np.array([0.0, 0.1, L])
    np.testing.assert_allclose(
        elastica_profile(s, 0.2, L, P, R, T, E, weight_per_length=0.0),
        elastica_profile(s, 0.2, L, P, R, T, E),
        rtol=1e-15,
    )


def test_a_vanishing_weight_tends_to_todays_elastica():
    # a different solver (collocation, no first integral) on the weightless problem:
    # w = 1e-12 N/m changes the root moment by ~1e-11 relative
    q = Q_MAX * np.array([0.3, 0.99, 1.5, 4.0])
    today = elastica_tip(q, L, P, R, T, E)
    e = elastica_tip(q, L, P, R, T, E, weight_per_length=1e-12, relative_to_unloaded=False)
    for name in ("tip_deflection", "tip_angle", "horizontal_shortening", "root_moment_ratio"):
        np.testing.assert_allclose(getattr(e, name), getattr(today, name), rtol=1e-10)


def test_mixed_weights_broadcast_and_keep_todays_values_where_weightless():
    # elementwise: a negative load is allowed where w = 0 (mirrored, as today)
    q, w = np.array([-0.1, 0.1]), np.array([0.0, W_SEED])
    e = elastica_tip(q, L, P, R, T, E, weight_per_length=w)
    today = elastica_tip(-0.1, L, P, R, T, E)
    for got, want in zip(e, today, strict=True):
        assert got[0] == pytest.approx(float(want), rel=1e-15)
    one = elastica_tip(0.1, L, P, R, T, E, weight_per_length=W_SEED)
    assert e.tip_deflection[1] == pytest.approx(float(one.tip_deflection), rel=1e-14)
    # broadcasting across axes
    grid = elastica_tip(np.array([[0.05], [0.1]]), L, P, R, T, E, weight_per_length=w)
    assert grid.tip_deflection.shape == (2, 2)
    assert grid.tip_deflection[1, 1] == pytest.approx(float(one.tip_deflection), rel=1e-14)
    assert grid.tip_deflection[0, 0] == pytest.approx(
        float(elastica_tip(0.05, L, P, R, T, E).tip_deflection), rel=1e-15
    )
    # a weightless array of w keeps its shape
    assert elastica_tip(0.1, L, P, R, T, E, weight_per_length=np.zeros(3)).tip_angle.shape == (3,)


# --------------------------------------------------------------------------- near Q_max


def test_with_weight_a_finite_steep_rise_through_collapse_without_limit_point():
    # the root moment Q L + w L^2 / 2 passes pi p R^3 at Q = Q_max - w L / 2
    q = Q_MAX * np.concatenate([np.linspace(0.3, 0.9, 13), np.linspace(0.92, 1.2, 29), [2, 5]])
    e = elastica_tip(q, L, P, R, T, E, weight_per_length=W_SEED)
    assert np.isfinite(e.tip_deflection).all() and (e.root_moment_ratio < 1).all()
    assert (np.diff(e.tip_deflection) > 0).all()
    # the printed eqs. 8-9 reach collapse at the root: +inf beyond, never NaN
    e8 = elastica_tip(q, L, P, R, T, E, weight_per_length=W_SEED, law="seed-eq8")
    assert np.isinf(e8.tip_deflection[-1]) and not any(np.isnan(f).any() for f in e8)
    finite = np.isfinite(e8.tip_deflection)
    assert finite[0] and (np.diff(e8.tip_deflection[finite]) > 0).all()


def test_no_nan_over_extreme_inputs():
    q = Q_MAX * np.array([0.0, 1e-9, 0.5, 1.0, 10.0, 1e4, 1e8])[:, None]
    w = np.array([1e-12, W_SEED, 1.0, 10.0, 1e3])[:, None, None]
    modulus = np.array([E, E / 1e3])
    for law in ("comer", "seed-eq8"):
        for relative in (True, False):
            e = elastica_tip(
                q,
                L,
                P,
                R,
                T,
                modulus,
                law=law,
                weight_per_length=w,
                relative_to_unloaded=relative,
            )
            assert not any(np.isnan(f).any() for f in e)
            if law == "comer":  # no collapse of its own: finite everywhere
                assert all(np.isfinite(f).all() for f in e[:3])
                assert (e.tip_deflection <= L * (1 + 1e-12)).all()


# --------------------------------------------------------------------------- interface


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"weight_per_length": -0.1}, r"weight_per_length must be finite and >= 0 N/m, got -0.1"),
        ({"weight_per_length": np.nan}, r"weight_per_length must be finite and >= 0 N/m, got nan"),
        ({"weight_per_length": np.inf}, r"weight_per_length must be finite and >= 0 N/m, got inf"),
        ({"load": -0.1}, r"load must be >= 0 N where weight_per_length > 0, got -0.1"),
        ({"modulus": 0.0}, r"modulus must be finite and > 0 Pa, got 0.0"),
        ({"law": "hinge"}, r"law must be one of"),
    ],
)
def test_invalid_input_names_the_parameter(kwargs, match):
    args = {"load": 0.1, "length": L, "pressure": P, "radius": R, "thickness": T, "modulus": E}
    args["weight_per_length"] = W_SEED
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        elastica_tip(**args)


def test_invalid_profile_input_names_the_parameter():
    with pytest.raises(ValueError, match=r"position must lie in \[0, length\] m, got 0.5"):
        elastica_profile(0.5, 0.1, L, P, R, T, E, weight_per_length=W_SEED)
    with pytest.raises(ValueError, match=r"weight_per_length must be finite and >= 0 N/m"):
        elastica_profile(0.1, 0.1, L, P, R, T, E, weight_per_length=-1.0)
    with pytest.raises(ValueError, match=r"load must be >= 0 N where weight_per_length > 0"):
        elastica_profile(0.1, -0.1, L, P, R, T, E, weight_per_length=W_SEED)


def test_the_plain_python_path_gives_the_same_numbers():
    # forward must compute with numpy and scipy alone: the same solver runs uncompiled
    code = (
        "import json, evertcal.forward.universal as u, evertcal.forward.elastica as el; "
        "assert u._numba is None; "
        f"e = el.elastica_tip(0.19, {L}, {P}, {R}, {T}, {E}, weight_per_length=0.5, "
        "relative_to_unloaded=False); "
        "print(json.dumps([float(e.tip_deflection), float(e.tip_angle)]))"
    )
    env = dict(os.environ, EVERTCAL_NO_NUMBA="1")
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
    )
    y, angle = json.loads(out.stdout)
    e = elastica_tip(0.19, L, P, R, T, E, weight_per_length=0.5, relative_to_unloaded=False)
    assert y == pytest.approx(float(e.tip_deflection), rel=1e-13)
    assert angle == pytest.approx(float(e.tip_angle), rel=1e-13)

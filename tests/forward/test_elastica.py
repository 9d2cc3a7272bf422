"""The large-rotation (elastica) cantilever: limits, an independent ODE, the Euler elastica.

References, each independent of the solver in ``forward/elastica.py`` (a first integral,
Newton on the root moment and Gauss-Legendre quadrature):

* the small-rotation model (``tip_deflection``) and its O(theta^2) correction, derived
  in the module docstring and integrated here by scipy quadrature;
* a shooting solution of the elastica ODE in arc length (scipy ``solve_ivp``, DOP853,
  rtol 1e-12), with the wrinkle angle found by a root solve of seed eq. 2 at every
  right-hand-side call;
* the Euler elastica in closed form (mpmath elliptic integrals) where the wall never
  wrinkles.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import mpmath as mp
import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp
from scipy.optimize import brentq

from evertcal.forward import (
    deflection_profile,
    slope_factor,
    tip_deflection,
    tip_slope,
)
from evertcal.forward.elastica import elastica_dimensionless, elastica_profile, elastica_tip

R, T, P, E, L = 0.0127, 50.8e-6, 10.34e3, 227e6, 0.357  # the seed's LDPE tube
Q_MAX = np.pi * P * R**3 / L
BETA = P * L / (E * T)

ODE_TOL = 1e-10
"""Agreement with the shooting solution: its own rtol is 1e-12, but the shot's residual
theta(L) = 0 is solved to 1e-14 and the wrinkle root solve loses digits near collapse;
the worst seen was 1.2e-11 (shortening at 1.5 Q_max)."""
CLOSED_TOL = 1e-11
"""Agreement with the closed-form Euler elastica (the solver's quadrature is ~1e-13)."""


# --------------------------------------------------------------------------- references


def _pc_exact(m: float) -> float:
    """Pi c(m) from seed eq. 2 by a root solve in phi = pi - theta0 (eq. 1, sin 2 theta0)."""
    if m <= math.pi / 2:
        return 1.0

    def xi(phi):  # xi(phi) = pi (2 phi - sin 2 phi) / (4 (sin phi - phi cos phi))
        return math.pi * (2 * phi - math.sin(2 * phi)) / (4 * (math.sin(phi) - phi * math.cos(phi)))

    phi = brentq(lambda f: xi(f) - m, 1e-6, math.pi, xtol=1e-15, rtol=1e-15)
    return 2 * math.pi / (2 * phi - math.sin(2 * phi))


def _shoot(q, length, p, r, t, e, positions=()):
    """Theta_tip, y_tip, X(L) and profile points by shooting on theta_tip (solve_ivp).

    State (theta, X, Y) from the tip s = 0: dtheta/ds = -M c(M / p R^3) / (E t R^3) with
    M = Q X, dX/ds = cos theta, dY/ds = sin theta (Y: rise towards the root); the root
    condition is theta(L) = 0.
    """
    eir3 = e * t * r**3

    def rhs(_s, z):
        m = q * z[1] / (p * r**3)
        return [
            -q * z[1] * _pc_exact(min(m, math.pi - 1e-14)) / (math.pi * eir3),
            math.cos(z[0]),
            math.sin(z[0]),
        ]

    def collapse(_s, z):
        return math.pi * (1 - 1e-10) - q * z[1] / (p * r**3)

    collapse.terminal = True

    def run(theta_tip, dense=False):
        return solve_ivp(
            rhs,
            (0.0, length),
            [theta_tip, 0.0, 0.0],
            method="DOP853",
            rtol=1e-12,
            atol=1e-15,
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
    x_l, y_l = sol.y[1, -1], sol.y[2, -1]
    prof = [(x_l - sol.sol(s)[1], y_l - sol.sol(s)[2]) for s in positions]
    return theta, y_l, x_l, prof


def _correction(a: float, law: str = "comer") -> float:
    """C(A) of y / y_small = 1 - lambda^2 C(A) (module docstring), by scipy quadrature."""

    def k(m):
        return m * m * float(slope_factor(m, law)) / (2 * math.pi)

    ka = k(a)
    pts = [p for p in (math.pi / 2,) if p < a]
    i2 = quad(lambda m: (ka - k(m)) ** 2, 0, a, points=pts or None, epsrel=1e-13)[0]
    i3 = quad(lambda m: (ka - k(m)) ** 3, 0, a, points=pts or None, epsrel=1e-13)[0]
    j = quad(lambda m: ka - k(m), 0, a, points=pts or None, epsrel=1e-13)[0]
    c = _pc_exact(a) / math.pi
    return (a * a * c * i2 - i3) / (2 * j)


# --------------------------------------------------------------------------- small loads


@pytest.mark.parametrize("fraction", [0.3, 0.8])
def test_small_load_limit_and_its_correction(fraction):
    # fix A = Q L / (p R^3) and let beta -> 0 (a stiffer wall): lambda = beta / A -> 0,
    # the elastica tends to the small-rotation beam with relative correction -lambda^2 C(A)
    a = fraction * math.pi
    c = _correction(a)
    assert c > 0  # the elastica deflects less than the small-rotation beam
    prev = None
    for beta in (1e-1, 3e-2, 1e-2, 3e-3):
        lam = beta / a
        d = elastica_dimensionless(a, beta)
        # the small-rotation tip deflection in the same groups: y / L = beta A h(A) / (3 pi)
        length = 0.3
        pressure = beta * E * T / length
        q = a * pressure * R**3 / length
        small = float(tip_deflection(q, length, pressure, R, T, E)) / length
        ratio = float(d["deflection"]) / small
        assert ratio < 1
        assert abs((1 - ratio) - lam**2 * c) <= 5 * (lam**2 * c) ** 2 + 1e-13
        if prev is not None:
            assert abs(1 - ratio) < abs(1 - prev)
        prev = ratio


def test_unwrinkled_correction_is_16_35_theta_squared():
    # c = 1/pi: C = (4/35) A^4 / pi^2 and theta_tip = lambda A^2 / (2 pi), so
    # y / y_small = 1 - (16/35) theta_tip^2 + O(theta^4)
    a, beta = 1.0, 1e-3
    assert _correction(a) == pytest.approx(4 / 35 * a**4 / math.pi**2, rel=1e-10)
    d = elastica_dimensionless(a, beta)
    theta = math.asin(float(d["sin_tip_angle"]))
    small = beta * a / (3 * math.pi)
    assert 1 - float(d["deflection"]) / small == pytest.approx(16 / 35 * theta**2, rel=1e-4)


def test_tiny_loads_return_the_small_rotation_values():
    q = np.array([0.0, 1e-300, 1e-12, 1e-9])
    e = elastica_tip(q, L, P, R, T, E)
    np.testing.assert_allclose(e.tip_deflection, tip_deflection(q, L, P, R, T, E), rtol=1e-13)
    np.testing.assert_allclose(e.tip_slope, tip_slope(q, L, P, R, T, E), rtol=1e-13)
    assert e.tip_deflection[0] == 0.0 and e.horizontal_shortening[0] == 0.0


# --------------------------------------------------------------------------- the ODE


@pytest.mark.parametrize("fraction", [0.4, 0.9, 0.99, 1.0, 1.07, 1.5])
def test_agrees_with_a_shooting_ode_solution(fraction):
    q = fraction * Q_MAX
    theta, y_ref, x_ref, _ = _shoot(q, L, P, R, T, E)
    e = elastica_tip(q, L, P, R, T, E)
    assert float(e.tip_angle) == pytest.approx(theta, rel=ODE_TOL)
    assert float(e.tip_deflection) == pytest.approx(y_ref, rel=ODE_TOL)
    assert float(e.horizontal_shortening) == pytest.approx(L - x_ref, rel=ODE_TOL * 10)
    assert float(e.root_moment_ratio) == pytest.approx(q * x_ref / (np.pi * P * R**3), rel=ODE_TOL)


def test_profile_agrees_with_the_shooting_ode_solution():
    q = 1.05 * Q_MAX
    s = np.array([0.0, 0.05, 0.2, 0.3, L])
    _, _, _, prof = _shoot(q, L, P, R, T, E, positions=s)
    x, y = elastica_profile(s, q, L, P, R, T, E)
    ref = np.array(prof)
    np.testing.assert_allclose(x, ref[:, 0], rtol=ODE_TOL, atol=1e-13)
    np.testing.assert_allclose(y, ref[:, 1], rtol=ODE_TOL, atol=1e-13)
    e = elastica_tip(q, L, P, R, T, E)
    assert x[0] == pytest.approx(L - float(e.horizontal_shortening), rel=1e-12)
    assert y[0] == pytest.approx(float(e.tip_deflection), rel=1e-12)
    assert x[-1] == 0.0 and y[-1] == 0.0


def test_profile_small_load_is_the_small_rotation_profile():
    s = np.array([0.0, 0.1, 0.2])
    _, y = elastica_profile(s, 1e-9, L, P, R, T, E)
    np.testing.assert_allclose(y, deflection_profile(s, 1e-9, L, P, R, T, E), rtol=1e-12)


# --------------------------------------------------------------------------- Euler elastica


@pytest.mark.parametrize("alpha", [0.3, 0.8, 1.2])
def test_unwrinkled_is_the_euler_elastica(alpha):
    # Linear elastic (c = 1/pi everywhere: root moment <= pi p R^3 / 2): with
    # k^2 = (1 + sin alpha) / 2 and sin phi1 = 1 / (sqrt(2) k), sqrt(Q L^2 / EI) =
    # K(k) - F(phi1, k), y / L = 1 - 2 (E(k) - E(phi1, k)) / (K(k) - F(phi1, k)) and
    # X(L) = sqrt(2 EI sin alpha / Q) (Bisshopp and Drucker 1945)
    with mp.workdps(30):
        k2 = (1 + mp.sin(alpha)) / 2
        phi1 = mp.asin(1 / mp.sqrt(2 * k2))
        root = mp.ellipk(k2) - mp.ellipf(phi1, k2)
        y_ref = 1 - 2 * (mp.ellipe(k2) - mp.ellipe(phi1, k2)) / root
        eps = root**2  # Q L^2 / (E I), I = pi R^3 t
        x_ref = mp.sqrt(2 * mp.sin(alpha) / eps)
    # in the solver's groups Q L^2 / EI = A beta / pi; choose beta so m_L = A X / L = pi / 4
    beta = float(4 * eps * x_ref)
    a = float(eps * mp.pi / beta)
    d = elastica_dimensionless(a, beta)
    assert float(d["root_moment"]) <= math.pi / 2
    assert math.asin(float(d["sin_tip_angle"])) == pytest.approx(alpha, rel=CLOSED_TOL)
    assert float(d["deflection"]) == pytest.approx(float(y_ref), rel=CLOSED_TOL)
    assert float(d["shortening"]) == pytest.approx(float(1 - x_ref), rel=CLOSED_TOL)


# --------------------------------------------------------------------------- near Q_max


def test_near_and_beyond_q_max_a_finite_steep_rise_without_limit_point():
    q = Q_MAX * np.concatenate([np.linspace(0.5, 0.98, 25), np.linspace(0.99, 1.2, 43), [2, 5]])
    e = elastica_tip(q, L, P, R, T, E)
    assert np.isfinite(e.tip_deflection).all()
    # no limit point: the deflection rises with the load everywhere, through Q_max
    assert (np.diff(e.tip_deflection) > 0).all()
    # the root moment stays below collapse: sin theta_tip = lambda K(m_L) < 1
    m_l = e.root_moment_ratio * np.pi
    assert (m_l < np.pi).all()
    lam = P**2 * R**3 / (q * E * T)
    k_l = m_l**2 * slope_factor(m_l) / (2 * np.pi)
    np.testing.assert_allclose(np.sin(e.tip_angle), lam * k_l, rtol=1e-10)
    assert (e.tip_angle < np.pi / 2).all() and (e.tip_deflection < L).all()
    # the slope dy/dQ at Q_max is finite (central differences converge), where the
    # small-rotation slope is infinite
    slopes = []
    for h in (1e-3, 1e-4):
        y2 = elastica_tip(Q_MAX * np.array([1 - h, 1 + h]), L, P, R, T, E).tip_deflection
        slopes.append((y2[1] - y2[0]) / (2 * h * Q_MAX))
    assert slopes[1] == pytest.approx(slopes[0], rel=1e-3)
    assert tip_deflection(Q_MAX, L, P, R, T, E) == np.inf


@pytest.mark.parametrize("modulus", [E / 10, E, 10 * E])
def test_large_loads_hang_from_the_root(modulus):
    # y_tip < L, the tip angle < pi/2 and both increase with the load; as Q grows
    # without bound the tube hangs from its root (y -> L, X(L) -> 0)
    q = Q_MAX * np.array([3.0, 10.0, 30.0, 100.0, 1e3, 1e4])
    e = elastica_tip(q, L, P, R, T, modulus)
    assert (np.diff(e.tip_deflection) > 0).all() and (np.diff(e.tip_angle) >= 0).all()
    assert (e.tip_deflection < L).all() and (e.horizontal_shortening < L).all()
    assert e.tip_deflection[-1] / L > 0.999
    assert np.pi / 2 - e.tip_angle[-1] < 0.01
    # the length equation A = m_L + integral (sec - 1) dm holds at the returned root
    a = q * L / (P * R**3)
    d = elastica_dimensionless(a, P * L / (modulus * T))
    residual = d["root_moment"] / a + d["shortening"] - 1
    assert np.abs(residual).max() < 1e-12


def test_a_stiffer_wall_recovers_the_small_rotation_hinge():
    # beta -> 0 at a fixed load just below Q_max: the elastica tends to eq. 1's result
    q = 0.999 * Q_MAX
    ratios = []
    for modulus in (E, 10 * E, 100 * E, 1000 * E):
        ratios.append(
            float(elastica_tip(q, L, P, R, T, modulus).tip_deflection)
            / float(tip_deflection(q, L, P, R, T, modulus))
        )
    assert all(r < 1 for r in ratios)
    assert np.all(np.diff(ratios) > 0) and ratios[-1] > 0.95


def test_seed_eq8_collapses_at_a_finite_deflection():
    # under the printed eqs. 8-9 K(pi) is finite: the root reaches pi p R^3 at a finite
    # load and deflection, and beyond it the tube has collapsed (+inf)
    q = Q_MAX * np.linspace(0.9, 1.6, 71)
    e = elastica_tip(q, L, P, R, T, E, law="seed-eq8")
    finite = np.isfinite(e.tip_deflection)
    assert finite[0] and not finite[-1]
    last = np.flatnonzero(finite)[-1]
    assert (finite[: last + 1]).all() and not finite[last + 1 :].any()
    assert e.root_moment_ratio[last] < 1 and e.root_moment_ratio[last] > 0.99
    assert e.tip_deflection[last] < L
    assert (e.root_moment_ratio[last + 1 :] == 1).all()


# --------------------------------------------------------------------------- interface


def test_broadcasts_and_mirrors_a_negative_load():
    q = np.array([[0.1], [0.15]])
    lengths = np.array([0.3, 0.357, 0.4])
    e = elastica_tip(q, lengths, P, R, T, E)
    assert e.tip_deflection.shape == (2, 3)
    for i in range(2):
        for j in range(3):
            one = elastica_tip(float(q[i, 0]), float(lengths[j]), P, R, T, E)
            assert e.tip_deflection[i, j] == pytest.approx(float(one.tip_deflection), rel=1e-14)
    neg = elastica_tip(-q, lengths, P, R, T, E)
    np.testing.assert_allclose(neg.tip_deflection, -e.tip_deflection, rtol=1e-15)
    np.testing.assert_allclose(neg.horizontal_shortening, e.horizontal_shortening, rtol=1e-15)


@pytest.mark.parametrize(
    ("name", "value", "match"),
    [
        ("load", np.nan, r"load must be finite"),
        ("length", -0.3, r"length must be finite and > 0 m, got -0.3"),
        ("pressure", 0.0, r"pressure must be finite and > 0 Pa, got 0.0"),
        ("radius", np.inf, r"radius must be finite and > 0 m, got inf"),
        ("thickness", -1e-5, r"thickness must be finite and > 0 m"),
        ("modulus", 0.0, r"modulus must be finite and > 0 Pa"),
    ],
)
def test_invalid_input_names_the_parameter(name, value, match):
    args = {"load": 0.1, "length": L, "pressure": P, "radius": R, "thickness": T, "modulus": E}
    args[name] = value
    with pytest.raises(ValueError, match=match):
        elastica_tip(**args)


def test_invalid_law_position_and_groups():
    with pytest.raises(ValueError, match=r"law must be one of"):
        elastica_tip(0.1, L, P, R, T, E, law="hinge")
    with pytest.raises(ValueError, match=r"position must lie in \[0, length\] m, got 0.5"):
        elastica_profile(0.5, 0.1, L, P, R, T, E)
    with pytest.raises(ValueError, match=r"load_ratio must be finite and > 0"):
        elastica_dimensionless(0.0, 0.3)
    with pytest.raises(ValueError, match=r"beta must be finite and > 0"):
        elastica_dimensionless(1.0, -0.3)


def test_the_plain_python_path_gives_the_same_numbers():
    # forward must compute with numpy and scipy alone: the same solver runs uncompiled
    code = (
        "import json, evertcal.forward.universal as u, evertcal.forward.elastica as el; "
        "assert u._numba is None; "
        f"e = el.elastica_tip([0.05, 0.19, 0.3], {L}, {P}, {R}, {T}, {E}); "
        "print(json.dumps([e.tip_deflection.tolist(), e.tip_angle.tolist()]))"
    )
    env = dict(os.environ, EVERTCAL_NO_NUMBA="1")
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
    )
    y, angle = json.loads(out.stdout)
    e = elastica_tip([0.05, 0.19, 0.3], L, P, R, T, E)
    np.testing.assert_allclose(y, e.tip_deflection, rtol=1e-13)
    np.testing.assert_allclose(angle, e.tip_angle, rtol=1e-13)


def test_docstring_examples_run():
    import doctest

    import evertcal.forward.elastica as module

    assert doctest.testmod(module).failed == 0


@pytest.mark.parametrize(("fraction", "beta"), [(0.3, 0.3), (0.8, 0.05), (1.0, 0.3), (1.3, 1.0)])
def test_derivatives_agree_with_central_differences(fraction, beta):
    # d(y/L)/dA and d(y/L)/dbeta by implicit differentiation, against central differences
    # of the solver itself (step 1e-5 relative: truncation ~1e-10, rounding ~1e-11)
    a = fraction * math.pi
    d = elastica_dimensionless(a, beta)
    for key, arg in (("deflection_d_load_ratio", 0), ("deflection_d_beta", 1)):
        x = [a, beta]
        h = 1e-5 * x[arg]
        up, down = list(x), list(x)
        up[arg] += h
        down[arg] -= h
        fd = (
            float(elastica_dimensionless(*up)["deflection"])
            - float(elastica_dimensionless(*down)["deflection"])
        ) / (2 * h)
        assert float(d[key]) == pytest.approx(fd, rel=1e-7), key
        assert float(d[key]) > 0  # a larger load or a softer wall deflects more

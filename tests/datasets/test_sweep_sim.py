"""The shared sweep simulator: where a tube collapses, what it records, and its noise.

Reference values: the collapse condition is eq. 7 of the seed (Q L = f pi p R^3),
recomputed here from its symbols; below wrinkling the deflection is the classical
cantilever Q L^3 / (3 E I) with I = pi R^3 t (the analytic limit of eq. 1).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from evertcal.datasets import collapse_intervals, load
from evertcal.datasets.sweep_sim import Tube, moment_fraction, simulate_sweep
from evertcal.forward import tip_deflection

G = 9.80665e-3  # N per gram of weight (standard gravity)
L, P, R, T, E = 0.357, 10.34e3, 0.0127, 50.8e-6, 227e6  # the seed's load sweep, LDPE
LOADS = np.arange(4.0, 41.0) * G  # 4..40 g: past Q_max = 19.0 g


def _sweep(rng=None, noise_sd=2e-3, loads=LOADS, **law):
    tube = Tube(R, T, E, **law)
    return simulate_sweep(tube, loads, L, P, noise_sd=noise_sd, rng=rng or np.random.default_rng(0))


def test_moment_fraction_is_eq_7():
    # Q L / (pi p R^3), written out from the symbols
    want = LOADS * L / (np.pi * P * R**3)
    np.testing.assert_allclose(moment_fraction(LOADS, L, P, R), want, rtol=1e-14)


@pytest.mark.parametrize("factor", [0.5, 0.87, 1.0, 1.05, 1.8])
def test_load_law_collapses_at_the_first_step_past_its_factor(factor):
    rec = _sweep(collapse_factor=factor, wrinkle_scale=max(1.0, factor))
    frac = LOADS * L / (np.pi * P * R**3)
    k = int(np.flatnonzero(frac >= factor)[0])
    assert rec.collapsed and rec.held == k
    # the factor lies in its bracket (last held, collapsed]
    assert (frac[k - 1] if k else 0.0) < factor <= frac[k]
    assert rec.deflection.shape == rec.measured.shape == (k,)


def test_held_deflections_are_eq_1_at_the_scaled_pressure():
    scale = 1.05
    rec = _sweep(collapse_factor=1.05, wrinkle_scale=scale)
    want = tip_deflection(LOADS[: rec.held], L, scale * P, R, T, E)
    np.testing.assert_allclose(rec.deflection, want, rtol=1e-14)
    # every held step is below its own hinge (xi_L < pi s), so every deflection is finite
    assert np.isfinite(rec.deflection).all()
    # below wrinkling (xi_L < pi / 2) the classical cantilever, I = pi R^3 t
    xi = LOADS[: rec.held] * L / (P * R**3)
    low = xi < np.pi / 2
    assert low.sum() >= 3
    classical = LOADS[: rec.held][low] * L**3 / (3 * E * np.pi * R**3 * T)
    np.testing.assert_allclose(rec.deflection[low], classical, rtol=1e-12)


def test_displacement_law_collapses_where_the_deflection_reaches_the_threshold():
    threshold = 0.04
    rec = _sweep(threshold=threshold)
    y = tip_deflection(LOADS, L, P, R, T, E)
    k = int(np.flatnonzero(y >= threshold)[0])
    assert rec.collapsed and rec.held == k
    assert y[k - 1] < threshold <= y[k]
    # collapse depends on the noise-free deflection, never on the noise
    loud = _sweep(threshold=threshold, noise_sd=0.05)
    assert loud.held == k


def test_a_sweep_that_never_collapses_is_recorded_whole():
    rec = _sweep(collapse_factor=3.0, wrinkle_scale=3.0)  # 40 g is 2.1 Q_max
    assert not rec.collapsed and rec.held == LOADS.size
    # a threshold of 10 m over steps up to 18 g, short of the hinge at Q_max = 19.0 g
    short = LOADS[:15]
    rec = _sweep(loads=short, threshold=10.0)
    assert not rec.collapsed and rec.held == short.size
    # past the hinge eq. 1 has no finite deflection: any threshold is reached there
    rec = _sweep(threshold=10.0)
    assert rec.collapsed and LOADS[rec.held] * L >= np.pi * P * R**3


def test_noise_is_one_normal_draw_per_held_step():
    sd = 1.5e-3
    rng, twin = np.random.default_rng(5), np.random.default_rng(5)
    rec = _sweep(rng, collapse_factor=0.9, noise_sd=sd)
    noise = twin.normal(0.0, 1.0, size=rec.held) * sd
    np.testing.assert_allclose(rec.measured - rec.deflection, noise, rtol=0, atol=1e-15)
    # and exactly those: the two generators are in the same state afterwards
    assert rng.random() == twin.random()
    quiet = _sweep(collapse_factor=0.9, noise_sd=0.0)
    np.testing.assert_array_equal(quiet.measured, quiet.deflection)


def test_pressure_and_length_sweeps_broadcast():
    q, rng = 15.8 * G, np.random.default_rng(1)
    pressures = 27.58e3 - 1.724e3 * np.arange(15)  # down, as the seed's pressure sweep
    rec = simulate_sweep(Tube(R, T, E, collapse_factor=0.87), q, L, pressures, noise_sd=0, rng=rng)
    frac = q * L / (np.pi * pressures * R**3)
    k = int(np.flatnonzero(frac >= 0.87)[0])
    assert rec.held == k and rec.collapsed
    lengths = 0.0254 * np.arange(6.0, 25.0)
    rec = simulate_sweep(Tube(R, T, E, threshold=0.03), q, lengths, P, noise_sd=0, rng=rng)
    y = tip_deflection(q, lengths, P, R, T, E)
    assert y[rec.held - 1] < 0.03 <= y[rec.held]


def test_the_loaded_brackets_contain_the_factor():
    # the recorded table, through the real loader: its collapse bracket holds f exactly
    rng = np.random.default_rng(2)
    for factor in rng.uniform(0.5, 1.9, size=50):
        rec = _sweep(rng, collapse_factor=factor, wrinkle_scale=max(1.0, factor))
        n = rec.held + 1
        tip = np.append(rec.measured, np.nan)
        frame = {
            "material": ["LDPE"] * n,
            "construction": ["everted"] * n,
            "specimen": ["s"] * n,
            "scene": ["load_sweep"] * n,
            "load_N": LOADS[:n],
            "length_m": [L] * n,
            "pressure_Pa": [P] * n,
            "radius_m": [R] * n,
            "thickness_m": [T] * n,
            "tip_deflection_m": tip,
            "collapsed": [0] * rec.held + [1],
        }
        ci = collapse_intervals(load(pd.DataFrame(frame)))
        held = ci["moment_fraction_held"].values[0]
        assert (held if rec.held else 0.0) < factor <= ci["moment_fraction_collapsed"].values[0]


def test_tube_laws_are_elementwise():
    frac = np.array([0.5, 0.9, 1.1])
    q = frac * np.pi * P * R**3 / L
    load_law = Tube(R, T, E, collapse_factor=0.9)
    np.testing.assert_array_equal(load_law.collapses(q, L, P), [False, True, True])
    y = np.array([0.01, 0.04, 0.05])
    thr = Tube(R, T, E, threshold=0.04)
    np.testing.assert_array_equal(thr.collapses(q, L, P, y), [False, True, True])
    # without a deflection the displacement law uses its own noise-free one
    np.testing.assert_array_equal(thr.collapses(q, L, P), thr.tip(q, L, P) >= 0.04)
    assert (load_law.law, thr.law) == ("load", "displacement")
    # the wrinkle scale is the pressure's factor, in the tip and in the profile
    s = Tube(R, T, E, collapse_factor=1.05, wrinkle_scale=1.05)
    np.testing.assert_allclose(s.tip(q, L, P), tip_deflection(q, L, 1.05 * P, R, T, E), rtol=0)
    x = np.linspace(0.0, L, 5)
    np.testing.assert_allclose(s.profile(x, q[1], L, P)[0], s.tip(q[1], L, P), rtol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({}, "give exactly one of collapse_factor"),
        ({"collapse_factor": 1.0, "threshold": 0.04}, "give exactly one of collapse_factor"),
        ({"collapse_factor": 0.0}, r"collapse_factor must be finite and > 0, got 0.0"),
        ({"collapse_factor": np.inf}, "collapse_factor must be finite"),
        ({"threshold": -0.01}, r"threshold must be finite and > 0 m, got -0.01"),
        ({"collapse_factor": 1.0, "wrinkle_scale": 0.0}, "wrinkle_scale must be finite and > 0"),
        ({"collapse_factor": 1.0, "modulus": -1.0}, r"modulus must be finite and > 0 Pa"),
        ({"collapse_factor": 1.0, "radius": 0.0}, r"radius must be finite and > 0 m"),
        ({"collapse_factor": 1.0, "thickness": np.nan}, r"thickness must be finite and > 0 m"),
    ],
)
def test_tube_rejects_bad_input(kwargs, match):
    geometry = {"radius": R, "thickness": T, "modulus": E}
    with pytest.raises(ValueError, match=match):
        Tube(**{**geometry, **kwargs})


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"noise_sd": -1e-3}, r"noise_sd must be finite and >= 0 m, got -0.001"),
        ({"noise_sd": np.nan}, "noise_sd must be finite"),
        ({"loads": np.zeros((2, 3)) + 0.1}, r"got shape \(2, 3\)"),
        ({"loads": np.array([])}, r"got shape \(0,\)"),
    ],
)
def test_simulate_sweep_rejects_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        _sweep(collapse_factor=1.0, **kwargs)


def test_simulate_sweep_needs_a_tube():
    with pytest.raises(TypeError, match="tube must be a Tube, got dict"):
        simulate_sweep({}, LOADS, L, P, noise_sd=0.0, rng=np.random.default_rng(0))
